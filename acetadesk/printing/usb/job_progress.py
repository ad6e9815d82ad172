"""Where a print job stands: lines, layer, time without pauses, and the time left.

The time left starts as the slicer's (its ``;TIME_ELAPSED:`` marks) and, from layer 0 on, is
scaled by the pace the printer actually keeps (within 0.25 x to 4 x), so that a slower printer or
a slow first layer does not leave the ETA hours wrong. Pure: the caller passes the clock.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from acetadesk.printing.gcode import JobLine


@dataclass
class JobProgress:
    """Where a job stands."""

    lines_total: int = 0
    lines_acked: int = 0
    lines_sent: int = 0
    layer: int | None = None
    layer_count: int | None = None
    slicer_elapsed_s: float | None = None
    slicer_total_s: float | None = None
    elapsed_s: float = 0.0
    eta_s: float | None = None
    resends: int = 0
    resends_per_1000: float = 0.0

    @property
    def fraction(self) -> float:
        """Share of the lines acknowledged."""
        return self.lines_acked / self.lines_total if self.lines_total else 0.0

    def copy(self) -> JobProgress:
        """A snapshot to hand to another thread."""
        return replace(self)


PACE_LIMITS = (0.25, 4.0)
"""How far the printer's measured pace may scale the slicer's time left."""


class JobClock:
    """Keeps a `JobProgress` up to date as lines are done, pauses come and go, and time passes."""

    def __init__(self, progress: JobProgress, now: float) -> None:
        self.progress = progress
        self._started = now
        self._paused_total = 0.0
        self._paused_at: float | None = None
        self._layer0_wall: float | None = None
        self._layer0_slicer: float | None = None

    def line_done(self, line: JobLine, now: float) -> None:
        """A job line was acknowledged."""
        p = self.progress
        p.lines_acked = line.index + 1
        if line.layer is not None and line.layer != p.layer:
            p.layer = line.layer
            if line.layer == 0 and self._layer0_wall is None:
                self._layer0_wall = now
                self._layer0_slicer = line.elapsed_s or 0.0
        p.slicer_elapsed_s = line.elapsed_s

    def pause(self, now: float) -> None:
        """The job stopped feeding (paused): this time does not count."""
        if self._paused_at is None:
            self._paused_at = now

    def resume(self, now: float) -> None:
        """The job goes on."""
        if self._paused_at is not None:
            self._paused_total += now - self._paused_at
            self._paused_at = None

    def update(self, now: float, lines_resent: int) -> JobProgress:
        """Elapsed time, resend figures and the time left as of ``now``."""
        p = self.progress
        paused = self._paused_total + ((now - self._paused_at) if self._paused_at is not None else 0.0)
        p.elapsed_s = now - self._started - paused
        p.resends = lines_resent
        p.resends_per_1000 = 1000.0 * lines_resent / p.lines_sent if p.lines_sent else 0.0
        total = p.slicer_total_s
        if total is None:
            p.eta_s = None
            return p
        done = p.slicer_elapsed_s
        base = self._layer0_slicer or 0.0
        if done is None or self._layer0_wall is None or done <= base:
            p.eta_s = total - (done or 0.0)
            return p
        ratio = (now - self._layer0_wall - paused) / (done - base)
        low, high = PACE_LIMITS
        p.eta_s = max(0.0, (total - done) * min(max(ratio, low), high))
        return p
