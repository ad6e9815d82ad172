"""Run a long core function in a child process, with progress and cancellation through a `Task`.

Why a process and not a thread: the surface filter and the slicer's geometry spend seconds at a
time inside C code that holds Python's GIL (VTK, libigl, qhull); in a thread that freezes the
window for as long. A child process keeps the caller's event loop free, and a cancelled child that
does not stop at its next progress check is killed after a grace period.

The function is passed itself (a module-level function: the child imports its module to find it,
so the import contracts, mypy and the bundle's import scan all see it); it is called as
``fn(task=Task, **kwargs)`` in the child and must return something small and picklable (paths,
dicts, dataclasses).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from typing import Any

from acetadesk.base.errors import AcetaDeskError, Cancelled
from acetadesk.base.progress import CancelToken, Task

CANCEL_GRACE_S = 3.0
"""After asking a child to cancel, wait this long for it to stop by itself before killing it."""

PROGRESS_INTERVAL_S = 0.05
"""The child sends at most one progress message per this interval (plus every stage change)."""


_START_LOCK = threading.Lock()


@contextlib.contextmanager
def _main_not_reimported() -> Iterator[None]:
    """Keep a spawned child from re-running the parent's main script.

    Spawn re-imports a script's ``__main__`` in the child (to find pickled functions), which
    re-runs a script without an ``if __name__ == "__main__"`` guard. Our targets live in modules
    (`_check_target`), so the child never needs the script: hide its path while the child starts.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    hidden = main if path is not None and getattr(main, "__spec__", None) is None else None
    with _START_LOCK:
        if hidden is not None:
            del hidden.__file__
        try:
            yield
        finally:
            if hidden is not None:
                hidden.__file__ = path


CHILD_NICENESS = 10
"""How much lower the child's scheduling priority is (POSIX nice increment)."""


class BackgroundCrash(AcetaDeskError):
    """The child process failed with an unexpected error or died."""


def _lower_priority() -> None:
    """Background work yields the processor to the window (2 cores shared on a ward laptop)."""
    try:
        if sys.platform == "win32":
            import psutil

            psutil.Process().nice(psutil.BELOW_NORMAL_PRIORITY_CLASS)
        else:
            os.nice(CHILD_NICENESS)  # an increment: a child of a niced program is niced further
    except Exception:  # priority is a courtesy; never fail the task for it
        pass


PARENT_GONE_EXIT = 3
"""A child's exit status when it stopped because the process that started it was gone."""


def _exit_with_parent() -> None:
    """End this child at once when the process that started it is gone (killed, crashed).

    A window killed outright runs no clean-up: its filter or slicing child would otherwise work
    on for seconds to minutes (and a CuraEngine under it) for nobody. The parent's sentinel
    becomes ready when the parent ends, so this waits without polling.
    """
    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        parent.join()
        os._exit(PARENT_GONE_EXIT)

    threading.Thread(target=watch, daemon=True, name="acetadesk-parent-watch").start()


def _check_target(target: Callable[..., Any]) -> None:
    """A child finds its function by module and name: refuse what it could not find."""
    module = getattr(target, "__module__", None)
    qualname = getattr(target, "__qualname__", "")
    if not callable(target) or module in (None, "__main__") or "<" in qualname or "." in qualname:
        raise TypeError(
            f"run_in_process needs a module-level function of an importable module, not {target!r}"
        )


def _child(target: Callable[..., Any], kwargs: dict, out: Any, cancel_event: Any) -> None:
    _exit_with_parent()
    _lower_priority()
    last_at, last_stage = 0.0, ""

    def progress(stage: str, fraction: float) -> None:
        nonlocal last_at, last_stage
        now = time.monotonic()
        if stage != last_stage or now - last_at >= PROGRESS_INTERVAL_S or fraction >= 1.0:
            last_at, last_stage = now, stage
            out.put(("progress", (stage, float(fraction))))

    task = Task(progress, CancelToken(_event=cancel_event))
    try:
        out.put(("result", target(task=task, **kwargs)))
    except AcetaDeskError as exc:
        try:
            out.put(("error", exc))
        except Exception:  # an unpicklable exception: keep its message
            out.put(("error", AcetaDeskError(str(exc))))
    except BaseException as exc:
        out.put(("crash", (f"{type(exc).__name__}: {exc}", traceback.format_exc())))


def run_in_process(
    target: Callable[..., Any], task: Task | None = None, grace_s: float = CANCEL_GRACE_S, **kwargs: Any
) -> Any:
    """Call ``target(task=..., **kwargs)`` in a fresh child process and return its result.

    Progress from the child is passed to ``task.progress``; ``task.cancel`` is forwarded to the
    child. Raises what the child raised (AcetaDeskError subclasses), `Cancelled`, or
    `BackgroundCrash` when the child failed unexpectedly (its traceback goes to ``.details``).
    """
    _check_target(target)
    task = task or Task()
    ctx = mp.get_context("spawn")
    messages = ctx.Queue()
    cancel_event = ctx.Event()
    proc = ctx.Process(
        target=_child,
        args=(target, kwargs, messages, cancel_event),
        daemon=True,
        name=f"acetadesk:{target.__name__}",
    )
    with _main_not_reimported():
        proc.start()
    cancel_at: float | None = None
    try:
        while True:
            try:
                kind, payload = messages.get(timeout=0.05)
            except queue.Empty:
                kind, payload = None, None
            if kind == "progress":
                task.progress(*payload)
            elif kind == "result":
                return payload
            elif kind == "error":
                raise payload
            elif kind == "crash":
                err = BackgroundCrash(
                    f"an internal error stopped the task ({payload[0]}); "
                    "nothing was changed. Please report it with the log."
                )
                err.details = payload[1]  # type: ignore[attr-defined]
                raise err
            if task.cancel.cancelled and cancel_at is None:
                cancel_event.set()
                cancel_at = time.monotonic()
            if cancel_at is not None and time.monotonic() - cancel_at > grace_s:
                raise Cancelled("Cancelled by the user; nothing was changed.")
            if kind is None and not proc.is_alive():
                try:  # the last message may still be in the pipe
                    kind, payload = messages.get(timeout=0.5)
                    messages.put((kind, payload))
                    continue
                except queue.Empty:
                    pass
                raise BackgroundCrash(
                    f"the background task stopped unexpectedly (exit code "
                    f"{proc.exitcode}); nothing was changed. If memory is short, "
                    "close other programs and try again."
                )
    finally:
        if proc.is_alive():
            proc.join(timeout=0.5 if cancel_at is None else 0.0)
        if proc.is_alive():
            proc.kill()
            proc.join(timeout=2.0)
        messages.close()
        messages.cancel_join_thread()
