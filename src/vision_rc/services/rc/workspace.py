"""The workspace rc: the layers of the package in one object the service loop drives.

:class:`WorkspaceRC` is :class:`~vision_rc.services.rc.intake.ErrorIntake` (errors in)
over :class:`~vision_rc.services.rc.reentry.Reentry` (after an underrun), over
:class:`~vision_rc.services.rc.stream.SetpointStream` (setpoints out), over
:class:`~vision_rc.services.rc.safety.SafetyLayer`, over
:class:`~vision_rc.services.rc.state.RcState`. No transport in here: the loop
(:class:`~vision_rc.services.rc.loop.RcLoop`) moves the bytes.
"""

from __future__ import annotations

from typing import Any

from vision_rc.config.launch import LaunchFile
from vision_rc.services.rc.intake import ErrorIntake
from vision_rc.services.rc.reentry import Reentry

__all__ = ["WorkspaceRC"]


class WorkspaceRC(ErrorIntake, Reentry):
    """The rc's state and arithmetic; :class:`~vision_rc.services.rc.loop.RcLoop` drives it."""

    def __init__(self, launch: LaunchFile) -> None:
        super().__init__(launch)
        if self.safety.learned is not None:
            self.load(self.safety.learned)

    def status_messages(self) -> list[str]:
        """What went into the update since the last status, as JSON texts (then cleared).

        One text normally; more when the lists would not fit the 2000 characters of the
        status message (nothing is dropped: each goes out in its own ``rc/status``).
        """
        head: dict[str, Any] = {}
        if self.fault is not None:
            head["fault"] = self.fault
        if self.guard.frozen:
            head["frozen"] = self.frozen_reason or "divergence guard"
        if not self.safety.learning:
            head["learning"] = "off (learned control points applied as they are)"
        return self.report.texts(head)
