"""Progress reporting and cancellation shared by every long task (core, printing, UI workers)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from acetadesk.base.errors import Cancelled

ProgressCallback = Callable[[str, float], None]
"""Called with a stage name and the fraction (0..1) of that stage done."""


@dataclass
class CancelToken:
    """A flag a UI or a signal handler sets; long work calls `check()` between and inside stages."""

    _event: threading.Event = field(default_factory=threading.Event)

    def cancel(self) -> None:
        """Ask the task to stop at its next check."""
        self._event.set()

    @property
    def cancelled(self) -> bool:
        """True once `cancel()` was called."""
        return self._event.is_set()

    def check(self) -> None:
        """Raise `Cancelled` if cancellation was requested."""
        if self._event.is_set():
            raise Cancelled("Cancelled by the user; nothing was changed.")


def no_progress(stage: str, fraction: float) -> None:
    """A progress callback that ignores everything."""


@dataclass
class Task:
    """Progress and cancellation handed to one long operation."""

    progress: ProgressCallback = no_progress
    cancel: CancelToken = field(default_factory=CancelToken)

    def report(self, stage: str, fraction: float) -> None:
        """Report progress, then honour a pending cancellation."""
        self.progress(stage, max(0.0, min(1.0, fraction)))
        self.cancel.check()


def staged(task: Task, weights: dict[str, float]) -> Task:
    """A Task for work made of named stages: its reports of (stage, fraction of that stage) reach
    `task` as (stage, fraction of the whole), weighted by `weights` (in order; the whole is their
    sum), and never going back. A stage not in `weights` keeps the fraction reached so far.
    """
    total = float(sum(weights.values())) or 1.0
    starts: dict[str, float] = {}
    acc = 0.0
    for name, w in weights.items():
        starts[name] = acc
        acc += w
    reached = [0.0]

    def progress(stage: str, fraction: float) -> None:
        if stage in weights:
            whole = (starts[stage] + weights[stage] * max(0.0, min(1.0, fraction))) / total
            reached[0] = max(reached[0], whole)
        task.report(stage, reached[0])

    return Task(progress, task.cancel)
