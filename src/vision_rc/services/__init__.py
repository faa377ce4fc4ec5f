"""The cell's services (docs/architecture.md §2): one module per process, each with
``main(argv) -> int`` (arguments and config) and ``run(launch, transport, stop, ...) -> int``
(the logic, driven by any :class:`vision_rc.wire.transport.Transport`).

- :mod:`~vision_rc.services.sim`: the simulated robot and camera, scoring truth;
- :mod:`~vision_rc.services.tracker`: RGB-D frames -> marker poses and via-point errors;
- :mod:`~vision_rc.services.rc`: the workspace repetitive controller (generator, IK);
- :mod:`~vision_rc.services.recorder`: everything into one MCAP file.

``vision-rc service NAME ...`` runs one (:mod:`~vision_rc.apps.service`);
``vision-rc launch services/cell.toml`` runs the set (:mod:`vision_rc.apps.launch`).
Nothing heavy is imported here.
"""

__all__ = ["SERVICES"]

#: service name -> module
SERVICES = {
    "recorder": "vision_rc.services.recorder",
    "sim": "vision_rc.services.sim",
    "tracker": "vision_rc.services.tracker",
    "rc": "vision_rc.services.rc",
    "camera": "vision_rc.services.camera",
}
