"""The paper's section III-C comparison of repetitive controllers on one servo drive.

``vision-rc bench servo`` runs the B-spline RC of :mod:`vision_rc.core` (Kp = 0.5 and 1),
a plug-in RC at the sampling rate and the particle-swarm repetitive spline compensator
on one simulated servo drive, and prints/plots the error decay and the compute time.
"""

from vision_rc.compare.comparison import (
    CONTROLLERS,
    BenchResult,
    BSplineRCAdapter,
    ControllerRun,
    PluginRCAdapter,
    PSOAdapter,
    run_controller,
    run_servo_bench,
)
from vision_rc.compare.paper_setup import ServoScenario, paper_scenario
from vision_rc.compare.plugin_rc import PluginRC, PluginRCDesign, design_plugin_rc, plugin_stability
from vision_rc.compare.pso_rc import PSOParameters, PSORepetitiveSplineCompensator
from vision_rc.plants.servo import DCMotor, DriveTuning, LiftedServo, ServoDrive, maxon_re25_118743

__all__ = [
    "CONTROLLERS",
    "BSplineRCAdapter",
    "BenchResult",
    "ControllerRun",
    "DCMotor",
    "DriveTuning",
    "LiftedServo",
    "PSOAdapter",
    "PSOParameters",
    "PSORepetitiveSplineCompensator",
    "PluginRC",
    "PluginRCAdapter",
    "PluginRCDesign",
    "ServoDrive",
    "ServoScenario",
    "design_plugin_rc",
    "maxon_re25_118743",
    "paper_scenario",
    "plugin_stability",
    "run_controller",
    "run_servo_bench",
]
