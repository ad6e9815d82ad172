"""Functions the process-runner tests run in a child process."""

from __future__ import annotations

import os
import time

from acetadesk.base.errors import SegmentationError
from acetadesk.base.progress import Task


def count(task: Task, n: int) -> dict:
    """Report n steps, then return the child's pid."""
    for i in range(n):
        task.report("counting", (i + 1) / n)
    return {"pid": os.getpid(), "n": n}


def loop_until_cancelled(task: Task) -> None:
    """Report forever (stops at the first progress check after a cancel)."""
    while True:
        task.report("looping", 0.5)
        time.sleep(0.01)


def ignore_cancel(task: Task) -> None:
    """Report once, then sleep without ever checking (must be killed)."""
    task.progress("sleeping", 0.0)
    time.sleep(60)


def user_error(task: Task) -> None:
    """Fail the way a user-caused error does."""
    raise SegmentationError("the segmentation is empty; threshold the CT first")


def crash(task: Task) -> None:
    """Fail with a bug."""
    raise ZeroDivisionError("division by zero")


def sleep_with_pid_file(task: Task, pid_file: str) -> None:
    """Write the child's pid, then sleep long (its parent is killed meanwhile)."""
    from pathlib import Path

    Path(pid_file).write_text(str(os.getpid()))
    time.sleep(120)
