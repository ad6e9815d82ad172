"""Work in a child process (progress, cancel, a child that ignores cancel, errors); staged progress."""

from __future__ import annotations

import os
import time

import pytest

from acetadesk.base.errors import Cancelled, SegmentationError
from acetadesk.base.processes import BackgroundCrash, run_in_process
from acetadesk.base.progress import Task
from tests import _proc_targets


def test_process_runs_with_progress():
    seen = []
    out = run_in_process(_proc_targets.count, Task(lambda s, f: seen.append((s, f))), n=5)
    assert out["n"] == 5 and out["pid"] != os.getpid()
    assert seen[-1] == ("counting", 1.0)


@pytest.mark.timeout(60)  # the child loops for ever unless the cancel reaches it
def test_process_cancel_stops_the_child():
    task = Task()
    task.progress = lambda s, f: task.cancel.cancel()
    with pytest.raises(Cancelled):
        run_in_process(_proc_targets.loop_until_cancelled, task)


@pytest.mark.timeout(45)  # the child sleeps 60 s unless it is killed
def test_process_that_ignores_cancel_is_killed():
    task = Task()
    task.progress = lambda s, f: task.cancel.cancel()
    with pytest.raises(Cancelled):
        run_in_process(_proc_targets.ignore_cancel, task, grace_s=0.5)


def test_process_errors_come_back_readable():
    with pytest.raises(SegmentationError, match="threshold the CT first"):
        run_in_process(_proc_targets.user_error)
    with pytest.raises(BackgroundCrash, match="ZeroDivisionError") as info:
        run_in_process(_proc_targets.crash)
    assert "Traceback" in info.value.details


def test_staged_progress_is_a_fraction_of_the_whole_that_never_goes_back():
    from acetadesk.base.progress import staged

    seen = []
    task = staged(Task(lambda stage, f: seen.append((stage, round(f, 3)))), {"a": 1.0, "b": 3.0})
    task.report("a", 0.0)
    task.report("a", 1.0)  # the first quarter of the work done: 25%, not 100%
    task.report("b", 0.5)
    task.report("elsewhere", 0.9)  # a stage the weights do not know keeps the fraction reached
    task.report("a", 0.5)  # a late report of an earlier stage does not move the bar back
    task.report("b", 1.0)
    assert seen == [("a", 0.0), ("a", 0.25), ("b", 0.625), ("elsewhere", 0.625), ("a", 0.625), ("b", 1.0)]


PARENT_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[2])
from acetadesk.base.processes import run_in_process
from tests._proc_targets import sleep_with_pid_file
run_in_process(sleep_with_pid_file, pid_file=sys.argv[1])
"""


def test_a_child_ends_when_its_parent_is_killed_outright(tmp_path):
    """kill -9 of the window: its background job must not work on for nobody."""
    import signal
    import subprocess
    import sys
    from pathlib import Path

    import psutil

    pid_file = tmp_path / "child.pid"
    repo = str(Path(__file__).resolve().parent.parent)
    parent = subprocess.Popen([sys.executable, "-c", PARENT_SCRIPT, str(pid_file), repo], cwd=repo)
    try:
        deadline = time.monotonic() + 60
        while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        child = psutil.Process(int(pid_file.read_text()))
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        try:
            child.wait(timeout=10)
        except psutil.TimeoutExpired:
            child.kill()
            pytest.fail("the child outlived its parent")
    finally:
        if parent.poll() is None:
            parent.kill()
