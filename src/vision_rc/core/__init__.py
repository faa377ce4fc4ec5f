"""The pure-numpy numeric core of the paper (sections II-III and the Appendix).

No I/O and no imports of zenoh, pybullet, cv2 or mcap: B-spline filters, periodic
interpolation, the learning law (20) and the stability analysis (16)-(22).
"""

from vision_rc.core.bspline import (
    BSplineGenerator,
    GeneratorState,
    cardinal_bspline,
    fir_coefficients,
    generate,
    interpolation_fir,
    interpolation_poles,
    knot_delay,
    moving_average_chain,
    periodic_control_points,
    sample_periodic,
    via_point_weights,
)
from vision_rc.core.guard import (
    DeviationLimit,
    DivergenceGuard,
    GuardDecision,
    StepDetector,
    StepEvent,
)
from vision_rc.core.rc import BSplineRC
from vision_rc.core.stability import StabilityReport, interpolation_response, stability_report

__all__ = [
    "BSplineGenerator",
    "BSplineRC",
    "DeviationLimit",
    "DivergenceGuard",
    "GeneratorState",
    "GuardDecision",
    "StabilityReport",
    "StepDetector",
    "StepEvent",
    "cardinal_bspline",
    "fir_coefficients",
    "generate",
    "interpolation_fir",
    "interpolation_poles",
    "interpolation_response",
    "knot_delay",
    "moving_average_chain",
    "periodic_control_points",
    "sample_periodic",
    "stability_report",
    "via_point_weights",
]
