"""The window's estimate in two phases: the shell's best-ranked pose first, then in the background its
other poses (a faster one moves it on the bed) and the unfiltered segmentation.

The real `PrintController` and `tasks.print_tasks` run; the child process is run inline and CuraEngine is
replaced by a fake (`tests/printing/fake_engine.py`) whose times make the third pose the fastest.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest

from acetadesk.base.progress import Task
from acetadesk.printing.slicing import slicer
from tests.printing.fake_engine import FakeEngine

pytestmark = [pytest.mark.gui]


def _inline(target, task: Task | None = None, **kwargs):
    return target(task=task or Task(), **kwargs)


def _wait(qtbot, condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        qtbot.wait(20)
        if condition():
            return
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.timeout(120)
def test_the_shell_is_shown_first_then_a_faster_pose_then_the_comparison(qtbot, monkeypatch, tmp_path):
    import pyvista as pv

    import acetadesk.base.processes as processes
    from acetadesk.ui.print_controller import PrintController

    monkeypatch.setenv("ACETADESK_ESTIMATE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(processes, "run_in_process", _inline)
    # a block 80 x 40 x 20 mm: poses tried 20, 20 and 40 mm high; the 40 mm one prints fastest
    fake = FakeEngine(lambda h: 1000.0 + 10.0 * abs(h - 40.0))
    monkeypatch.setattr(slicer, "slice_placed", fake)
    from acetadesk.workspace import Workspace

    ws = Workspace()
    ws.models.update(
        {
            "shell": pv.Box((-40, 40, -20, 20, 0, 20)).triangulate(),
            "segmentation": pv.Box((-40, 40, -20, 20, 0, 30)).triangulate(),
        }
    )
    session = SimpleNamespace(models=ws.models, case=None, ws=ws)
    pr = PrintController(session)
    seen: list[tuple] = []
    statuses: list[str] = []
    failures: list[str] = []
    pr.estimatesChanged.connect(
        lambda: seen.append(
            (len(fake.runs), pr.estimates["shell"]["print_time_s"], "segmentation" in pr.estimates)
        )
    )
    pr.status.connect(statuses.append)
    pr.failed.connect(lambda *a: failures.append(" ".join(a)))
    try:
        pr.estimate()
        _wait(qtbot, lambda: "segmentation" in pr.estimates or failures, 60, "the comparison")
        assert not failures
        # shown after one engine run; the faster pose before the unfiltered model; 1 + 2 + 1 runs
        assert seen == [(1, 1200.0, False), (3, 1000.0, False), (4, 1000.0, True)]
        assert [r["height"] for r in fake.runs] == [20.0, 20.0, 40.0, 30.0]
        assert "Faster pose found: 0:20 h -> 0:17 h" in " ".join(statuses)
        assert pr.placement["size_mm"][2] == pytest.approx(40.0)
        _wait(qtbot, lambda: not pr.comparison_jobs.busy, 10, "the background jobs to end")

        pr.slice()  # the print's slice takes the pose the refinement chose, on the whole shell
        _wait(qtbot, lambda: pr.sliced is not None or failures, 30, "the slice")
        assert not failures and fake.runs[-1] == {"triangles": 12, "height": 40.0}
    finally:
        pr.shutdown()
