"""What ``vision-rc launch`` shows while the cell runs: liveliness, progress, the table.

:class:`Monitor` is the launcher's view of the run (liveliness changes, the measured and
true via-point errors, scored by :class:`~vision_rc.apps.report.Scorer`);
:class:`Liveliness` says on stderr when a service's token goes and comes back;
:class:`CycleTable` prints one table row per finished cycle and, on a terminal only, a
progress bar (in a log file: the table, one line per cycle); :func:`follow` drives it.

A cycle in which the tracker accepted fewer than :data:`LOW_ACCEPTED_SHARE` of the
via-point frames (refused with a reason, or never sent) gets a warning line after its
row (:func:`cycle_warning`: the counts per refusal reason and what to check); at the end
:func:`nothing_learned` says whether the run gave the rc any usable measurement at all.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Protocol, TextIO, TypeVar

from vision_rc.apps.report import Scorer, row, table
from vision_rc.errors import DecodeError
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import ZenohTransport

__all__ = ["LOW_ACCEPTED_SHARE", "CycleTable", "Liveliness", "Monitor", "cycle_warning", "follow",
           "nothing_learned", "refusals"]

T = TypeVar("T")

#: a cycle with fewer accepted via-point frames than this share is warned about
LOW_ACCEPTED_SHARE = 0.5
#: the refusal reported when the tracker sent nothing for a via-point
MISSING = "no_message"
#: what to check, per refusal reason (vision_rc.vision.tracker.RejectReason)
_HINTS = {
    "no_marker": "the marker faces the camera and is in view at every via-point "
                 "(vision-rc cell check), the lighting, the calibration",
    "partial": "the whole marker is inside the image (move the task toward the image "
               "centre; vision-rc cell check)",
    "high_reprojection": "the camera intrinsics (camera_info) and the marker side "
                         "(marker.yaml), blur",
    "ambiguous_flip": "the view angle (a marker seen nearly face-on flips; tilt it a "
                      "little) and the marker side",
    "depth_disagrees": "the depth alignment and the camera intrinsics",
    "implausible_jump": "the calibration (base_T_camera, flange_T_marker) and the marker "
                        "mount",
    MISSING: "that the tracker runs and receives the via-point frames (its log)",
}
_GENERIC_HINT = ("check the marker faces the camera and is in view, the lighting, the "
                 "calibration (vision-rc cell check)")


def refusals(scorer: Scorer, cycles: Iterable[int]) -> tuple[int, int, Counter[str]]:
    """(accepted, via-points, refusal counts by reason) over ``cycles``; a via-point the
    tracker sent nothing for counts as :data:`MISSING`."""
    accepted, total = 0, 0
    reasons: Counter[str] = Counter()
    for c in cycles:
        meas = scorer.measured.get(c, {})
        for i in range(scorer.n):
            total += 1
            e = meas.get(i)
            if e is None:
                reasons[MISSING] += 1
            elif e.accepted:
                accepted += 1
            else:
                reasons[e.reason or "unknown"] += 1
    return accepted, total, reasons


def _what_to_check(reasons: Counter[str]) -> str:
    hints = [_HINTS[r] for r, _ in reasons.most_common() if r in _HINTS]
    return ("check " + "; ".join(dict.fromkeys(hints))) if hints else _GENERIC_HINT


def _counts(reasons: Counter[str]) -> str:
    return ", ".join(f"{r} {k}" for r, k in reasons.most_common())


def cycle_warning(scorer: Scorer, cycle: int) -> str | None:
    """A warning line when the tracker accepted too few of ``cycle``'s via-point frames."""
    accepted, total, reasons = refusals(scorer, [cycle])
    if total == 0 or accepted >= LOW_ACCEPTED_SHARE * total:
        return None
    what = ("no usable measurement: the rc learns nothing from it" if accepted == 0
            else f"the rc learns from {accepted} via-point(s) only")
    return (f"warning: cycle {cycle}: the tracker accepted {accepted} of {total} via-point "
            f"frames ({what}); refused: {_counts(reasons)}; {_what_to_check(reasons)}")


def nothing_learned(scorer: Scorer, cycles: Sequence[int]) -> str | None:
    """Why the run learned nothing (no via-point error of ``cycles`` was accepted), or
    None when the rc had measurements to learn from."""
    if not cycles:
        return None
    accepted, total, reasons = refusals(scorer, cycles)
    if accepted:
        return None
    return (f"nothing was learned: the tracker accepted none of the {total} via-point frames "
            f"of {len(cycles)} cycle(s) (refused: {_counts(reasons)}); "
            f"{_what_to_check(reasons)}")


class Process(Protocol):
    """What :class:`Liveliness` asks of a service process (``launch.Child``)."""

    exit_code: int | None

    def poll(self) -> int | None: ...


class Liveliness:
    """What launch says about liveliness tokens that come and go during the run."""

    def __init__(self, children: Mapping[str, Process], remote: set[str]) -> None:
        self.children = dict(children)
        self.remote = remote
        self.lost_at: dict[str, float] = {}

    def report(self, events: Sequence[tuple[str, bool, float]]) -> None:
        for service, alive, at in events:
            child = self.children.get(service)
            if child is None and service not in self.remote:
                continue
            if not alive:
                if service in self.lost_at:
                    continue
                self.lost_at[service] = at
                if child is None:
                    state = "it runs on another host: stopped, or its link is cut"
                elif child.poll() is None:
                    state = "its process is still running: stopped, or unreachable"
                else:
                    state = f"its process exited with {child.exit_code}"
                print(f"vision-rc launch: {service} lost (liveliness token gone; {state})",
                      file=sys.stderr, flush=True)
            elif service in self.lost_at:
                gone = at - self.lost_at.pop(service)
                print(f"vision-rc launch: {service} back after {gone:.1f} s",
                      file=sys.stderr, flush=True)


class Monitor:
    """The launcher's view of the run: liveliness and the per-cycle errors."""

    def __init__(self, n: int, transport: ZenohTransport) -> None:
        self.n = n
        self.scorer = Scorer(self.n)
        self.lock = threading.Lock()
        self.changed = threading.Event()
        #: (service, alive, monotonic time) of every liveliness change, oldest first
        self.events: list[tuple[str, bool, float]] = []
        self.lost_reported: set[int] = set()
        self.alive = transport.watch_alive()
        self.alive.listeners.append(self._on_alive)
        transport.subscribe(msg.TRACKER_ERROR, callback=self._on_measured)
        transport.subscribe(msg.TRUTH_ERROR, callback=self._on_true)

    def _on_alive(self, service: str, alive: bool) -> None:
        with self.lock:
            self.events.append((service, alive, time.monotonic()))
        self.changed.set()

    def take_events(self) -> list[tuple[str, bool, float]]:
        with self.lock:
            events, self.events = self.events, []
        return events

    def _on_measured(self, payload: bytes) -> None:
        try:
            e = msg.PoseError.decode(payload)
        except DecodeError:
            return
        with self.lock:
            self.scorer.add_measured(e)
        self.changed.set()

    def _on_true(self, payload: bytes) -> None:
        try:
            e = msg.TruthError.decode(payload)
        except DecodeError:
            return
        with self.lock:
            self.scorer.add_true(e)
        self.changed.set()

    def progress(self) -> tuple[list[int], int]:
        """(finished cycles, via-points scored so far).

        A cycle is finished when it is complete (:meth:`Scorer.complete`) or when the
        truth of the cycle after next is all in: a message of it that has not come by
        then was lost on the way (seen during a cut link) and never will, and launch must
        not wait for it forever. Such a cycle is reported once on stderr.
        """
        with self.lock:
            sc = self.scorer
            done: list[int] = []
            c = 0
            while sc.complete(c) or len(sc.true.get(c + 2, {})) == self.n:
                if not sc.complete(c) and c not in self.lost_reported:
                    self.lost_reported.add(c)
                    lost = self.n - len(sc.true.get(c, {}))
                    print(f"vision-rc launch: cycle {c}: {lost} true via-point error(s) "
                          "never arrived (lost in transport); the cycle is scored without "
                          "them", file=sys.stderr, flush=True)
                done.append(c)
                c += 1
            scored = sum(len(v) for v in sc.true.values())
        return done, scored

    def cycle_row(self, c: int) -> dict[str, Any]:
        with self.lock:
            return self.scorer.cycle(c)

    def cycle_warning(self, c: int) -> str | None:
        with self.lock:
            return cycle_warning(self.scorer, c)


def _is_tty(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


class CycleTable:
    """The per-cycle table on ``out`` and, on a terminal, a progress bar on ``err``.

    In a log file (``out`` or ``err`` not a terminal) it prints the table only: the
    header, then one line per cycle, no carriage returns. On a terminal the bar is
    tqdm's, advanced with ``update`` (so it redraws at most every ``mininterval``), and
    the rows are written with ``tqdm.write`` so they never share a line with it; tqdm's
    own rules apply (``TQDM_DISABLE=1`` turns the bar off). ``show=False`` (launch
    --quiet) prints neither, only the warnings, on ``err``.
    """

    def __init__(self, n: int, cycles: int, show: bool, out: TextIO | None = None,
                 err: TextIO | None = None) -> None:
        from tqdm import tqdm

        self.out = sys.stdout if out is None else out
        self.err = sys.stderr if err is None else err
        self.show = show
        self.total = cycles * n
        self.drawn = 0
        # disable only when we must: passing disable=False/None would override tqdm's
        # TQDM_DISABLE (an explicit argument wins over the environment)
        off: dict[str, Any] = {}
        if not show or not _is_tty(self.out) or not _is_tty(self.err):
            off["disable"] = True
        self.bar = tqdm(total=self.total, unit="via", desc="via-points", file=self.err,
                        dynamic_ncols=True, mininterval=0.5, **off)

    @property
    def drawing(self) -> bool:
        """Whether the progress bar is drawn (a terminal, not disabled)."""
        return not self.bar.disable

    def _write(self, text: str, file: TextIO) -> None:
        if self.drawing:
            self.bar.write(text, file=file)
            file.flush()
        else:
            print(text, file=file, flush=True)

    def header(self) -> None:
        """The table's header line."""
        if self.show:
            self._write(table({"cycles": []}), self.out)

    def progress(self, scored: int) -> None:
        """``scored`` via-points are in: advance the bar to it (never backwards)."""
        k = min(scored, self.total) - self.drawn
        if k > 0:
            self.drawn += k
            self.bar.update(k)

    def cycle(self, cycle_row: Mapping[str, Any], warning: str | None = None) -> None:
        """One finished cycle: its row and, when there is one, its warning line."""
        if self.show:
            self._write(row(dict(cycle_row)), self.out)
        if warning is not None:
            self._write(warning, self.out if self.show else self.err)

    def close(self) -> None:
        self.bar.close()


def follow(n: int, monitor: Monitor, dead: Callable[[], T | None], cycles: int,
           stop: threading.Event, show: bool, liveliness: Liveliness) -> T | None:
    """Progress bar and table (:class:`CycleTable`) until ``cycles`` complete cycles of
    ``n`` via-points; what ``dead()`` returns (a required service that died) ends it and
    is returned."""
    printed = 0
    shown = CycleTable(n, cycles, show)
    try:
        shown.header()
        while not stop.is_set():
            liveliness.report(monitor.take_events())
            failed = dead()
            if failed is not None:
                return failed
            done, scored = monitor.progress()
            shown.progress(scored)
            while printed < len(done) and printed < cycles:
                c = done[printed]
                shown.cycle(monitor.cycle_row(c), monitor.cycle_warning(c))
                printed += 1
            if printed >= cycles:
                return None
            monitor.changed.wait(0.5)
            monitor.changed.clear()
    finally:
        shown.close()
    return None
