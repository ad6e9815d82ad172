"""Background work for the window: each long task runs off the UI thread with progress and cancel.

A `Job` wraps a core function `fn(task) -> result`; it runs on a `QThreadPool` and reports
through Qt signals, which Qt delivers on the UI thread. Progress is throttled so that a chatty
core function cannot flood the event loop. Work that holds the GIL for long (the filter, slicing)
goes through `acetadesk.base.processes.run_in_process` inside the job, so the UI thread is never
starved. A job's `fn` must not touch widgets. `JobHost` is how a window starts jobs (a serial
queue, user-facing progress/failure/cancel signals, a scratch folder); a finished job drops its
closures (`Job.release`) so that it leaves no reference cycle holding Qt objects behind.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import tempfile
import time
import traceback
import warnings
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, QRunnable, QThreadPool, Signal

from acetadesk.base.errors import AcetaDeskError, Cancelled
from acetadesk.base.progress import Task

log = logging.getLogger(__name__)

PROGRESS_INTERVAL_S = 0.05


class JobSignals(QObject):
    """What a job tells the window (delivered on the UI thread)."""

    progress = Signal(str, float)
    done = Signal(object)
    failed = Signal(str, str)  # message, details (a traceback for a bug, "" for a user error)
    cancelled = Signal()
    finished = Signal()  # after done/failed/cancelled


class Job(QRunnable):
    """One long task: `fn(task)` on a pool thread, its result or error as a signal."""

    def __init__(self, name: str, fn: Callable[[Task], Any]) -> None:
        super().__init__()
        self.setAutoDelete(False)  # the window keeps a reference while it runs
        self.name = name
        self.fn = fn
        self.signals = JobSignals()
        self.task = Task(progress=self._progress)
        self._last = (0.0, "")
        self.started_at: float | None = None
        self.running = False

    def _progress(self, stage: str, fraction: float) -> None:
        now = time.monotonic()
        if stage != self._last[1] or now - self._last[0] >= PROGRESS_INTERVAL_S or fraction >= 1.0:
            self._last = (now, stage)
            self.signals.progress.emit(stage, float(fraction))

    def release(self) -> None:
        """Drop the work and every slot once the job is over (on the UI thread).

        The slots and `fn` are closures over the window's objects, which keep the job: without
        this each finished job would leave a reference cycle holding Qt objects for the collector.
        """
        self.fn = _finished_job
        for signal in (
            self.signals.progress,
            self.signals.done,
            self.signals.failed,
            self.signals.cancelled,
            self.signals.finished,
        ):
            with warnings.catch_warnings():  # PySide warns when nothing was connected
                warnings.simplefilter("ignore", RuntimeWarning)
                with contextlib.suppress(RuntimeError, TypeError):
                    signal.disconnect()

    def cancel(self) -> None:
        """Ask the task to stop at its next progress check."""
        self.task.cancel.cancel()

    @property
    def cancelled(self) -> bool:
        """True once cancel() was called."""
        return self.task.cancel.cancelled

    def run(self) -> None:
        self.running = True
        self.started_at = time.time()
        try:
            result = self.fn(self.task)
        except Cancelled:
            self.signals.cancelled.emit()
        except AcetaDeskError as exc:
            details = getattr(exc, "details", "")
            self.signals.failed.emit(str(exc), details)
        except MemoryError:
            self.signals.failed.emit(
                "Not enough memory for this step; close other programs, or crop the CT to the "
                "pelvis, and try again. Nothing was changed.",
                traceback.format_exc(),
            )
        except Exception as exc:  # a bug: a readable message for the user, the traceback for the log
            log.exception("job %s failed", self.name)
            self.signals.failed.emit(
                f"An internal error stopped '{self.name}' ({type(exc).__name__}); nothing you made "
                "was lost. Please report it with the log file.",
                traceback.format_exc(),
            )
        else:
            self.signals.done.emit(result)
        finally:
            self.running = False
            self.signals.finished.emit()


def _finished_job(task: Task) -> None:
    raise RuntimeError("a job runs once")


class JobRunner(QObject):
    """A queue of jobs on one pool; `serial=True` runs them one after another (edits, saves).

    `changed` is emitted after a job was queued and after one was forgotten, so that `busy` is
    already up to date for its listeners (a job's own `finished` comes before it is forgotten).
    """

    changed = Signal()

    def __init__(self, serial: bool, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.pool = QThreadPool(self)
        self.pool.setMaxThreadCount(1 if serial else 2)
        self.active: list[Job] = []

    def start(self, job: Job) -> Job:
        """Queue a job; it is forgotten when it finishes."""
        self.active.append(job)
        job.signals.finished.connect(self._finished)  # a bound slot: no closure holding the job
        self.pool.start(job)
        self.changed.emit()
        return job

    def _finished(self) -> None:
        sender = self.sender()
        for job in list(self.active):
            if job.signals is sender:
                self.active.remove(job)
                job.release()
        self.changed.emit()

    @property
    def busy(self) -> bool:
        """True while any job is queued or running."""
        return bool(self.active)

    def cancel_all(self) -> None:
        """Ask every queued or running job to stop."""
        for job in list(self.active):
            job.cancel()

    def wait(self, timeout_ms: int = 30000) -> bool:
        """Block until every job finished (shutdown and tests)."""
        return self.pool.waitForDone(timeout_ms)


class JobHost(QObject):
    """How a window runs its long tasks: a serial queue, progress, failure and cancel as signals,
    and a private scratch folder (removed at shutdown, or when the program exits: it holds meshes
    made from the patient's CT). The session controller, the print controller and the Validate
    tab all run their jobs through one of these.
    """

    progress = Signal(str, str, float)  # job, stage, fraction
    failed = Signal(str, str, str)  # title, message, details
    status = Signal(str)
    busyChanged = Signal(bool)

    def __init__(self, prefix: str, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.runner = JobRunner(serial=True, parent=self)
        self.runner.changed.connect(self._changed)
        self.current: Job | None = None
        self._loud: set[Job] = set()
        self.folder = Path(tempfile.mkdtemp(prefix=prefix))
        self._cleanup = weakref.finalize(self, shutil.rmtree, str(self.folder), True)

    def _changed(self) -> None:
        self.busyChanged.emit(self.busy)

    def forward_to(self, owner: QObject) -> None:
        """Re-emit progress, failed, status and busyChanged as `owner`'s signals of the same names."""
        for name in ("progress", "failed", "status", "busyChanged"):
            getattr(self, name).connect(getattr(owner, name).emit)

    @property
    def busy(self) -> bool:
        """True while a job of the serial queue is queued or runs."""
        return self.runner.busy

    @property
    def working(self) -> bool:
        """True while a job the user asked for runs (what a progress bar shows; not autosaves)."""
        return bool(self._loud)

    def scratch(self, stem: str, suffix: str = "") -> Path:
        """A new path in the scratch folder (`stem-<ms>suffix`, not created)."""
        return self.folder / f"{stem}-{int(time.time() * 1000)}{suffix}"

    def run(
        self,
        name: str,
        fn: Callable[[Task], Any],
        on_done: Callable[[Any], None] | None = None,
        runner: JobRunner | None = None,
        quiet: bool = False,
        on_fail: Callable[[], None] | None = None,
    ) -> Job:
        """Run `fn(task)` off the UI thread; `on_done(result)`, or `on_fail()`, on the UI thread."""
        job = Job(name, fn)
        if not quiet:
            self.current = job
            self._loud.add(job)
            job.signals.progress.connect(lambda stage, f: self.progress.emit(name, stage, f))
            job.signals.finished.connect(lambda: self._loud.discard(job))
        if on_done is not None:
            job.signals.done.connect(lambda result: self._guarded(on_done, result, name))

        def failed(message: str, details: str) -> None:
            if details:
                log.error("%s failed: %s\n%s", name, message, details)
            self.failed.emit(name, message, details)
            if on_fail is not None:
                on_fail()

        def cancelled() -> None:
            self.status.emit(f"{name}: cancelled; nothing was changed")
            if on_fail is not None:
                on_fail()

        job.signals.failed.connect(failed)
        job.signals.cancelled.connect(cancelled)
        (runner or self.runner).start(job)
        return job

    def _guarded(self, fn: Callable[[Any], None], result: Any, name: str) -> None:
        try:
            fn(result)
        except AcetaDeskError as exc:
            self.failed.emit(name, str(exc), "")

    def cancel(self) -> None:
        """Cancel the running job the user asked for (a Cancel button, Esc)."""
        if self.current is not None and self.current.running:
            self.current.cancel()
            self.status.emit(f"Cancelling {self.current.name}...")

    def shutdown(self, timeout_ms: int = 30000) -> None:
        """Stop the jobs, wait for them, remove the scratch folder."""
        self.runner.cancel_all()
        self.runner.wait(timeout_ms)
        self._cleanup()  # once: the finalizer then has nothing left to do


def weak_callback(method: Callable[..., Any]) -> Callable[..., None]:
    """A callback for a core object's listeners that does not keep the method's owner alive.

    A label map that calls back a Qt object which holds the label map is a reference cycle with a
    QObject in it; this breaks it (the call does nothing once the owner is gone).
    """
    ref = weakref.WeakMethod(method)

    def call(*args: Any) -> None:
        bound = ref()
        if bound is not None:
            bound(*args)

    return call
