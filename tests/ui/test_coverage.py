"""Issue 19 in the window: a coarse CT is said so, the Filter step shows how much of the bone the shell
covers and draws what it does not; the budget asks before a long run and its advice works."""

from __future__ import annotations

import re

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel

from tests.ui.conftest import fast_filter_parameters


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_coarse_ct_is_said_and_the_uncovered_bone_is_shown(window, shared_data, monkeypatch):
    import acetadesk.surface.budget as budget
    from acetadesk.segmentation.threshold import BONE_UPPER_HU

    d, w, c = window, window.w, window.c
    c.open_path(shared_data / "totalseg-example" / "example_ct.nii.gz")  # 3 mm voxels
    d.wait(lambda: c.volume is not None and not c.busy, 90, "the CT to load")
    note = w.panels["load"].findChild(QLabel, "ct_coarse_note")
    assert not note.isHidden() and "1.25 mm" in note.text() and "3.0 mm" in note.text()
    c.edit("threshold", lower_hu=250.0, upper_hu=BONE_UPPER_HU)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 60, "the threshold")
    c.separate("right")
    d.wait(lambda: not c.busy and c.ws.separation is not None, 120, "the separation")
    w.go_to("filter")
    d.wait_3d(60)
    fp = w.panels["filter"]

    # a long run is asked first ("about ... : make the shell now?"); No starts nothing
    monkeypatch.setattr(budget, "ASK_ABOVE_S", 0.0)
    d.idle()
    d.answers = [False]
    d.qtbot.mouseClick(fp.run, Qt.MouseButton.LeftButton)
    d.settle()
    assert d.questions and "Make the shell now?" in d.questions[-1] and "about " in d.questions[-1]
    job = c.current_job
    assert (job is None or job.name != "Surface filter") and "shell" not in c.models
    d.answers = [True]
    d.qtbot.mouseClick(fp.run, Qt.MouseButton.LeftButton)
    d.wait(lambda: c.current_job is not None and c.current_job.name == "Surface filter", 10, "the filter")
    d.wait(lambda: not c.busy and "shell" in c.models, 480, "the filter")

    rep = c.case.filter_report["coverage"]
    text = fp.coverage.text()
    assert text.startswith("Coverage: ") and f"{100 * (1 - rep['uncovered_share']):.1f}%" in text
    if rep["poor"]:  # then "printable" is not the verdict alone: what is missing and what to do
        assert (
            "does not cover the whole bone" in fp.result.text()
            and "Closed and printable" not in fp.result.text()
        )
        assert "does not cover" in text and "thinner reconstruction" in text
    voxels = c.models["uncovered_voxels"]
    assert voxels.n_points == rep["uncovered_voxels"]
    if c.models["uncovered"].n_points:
        assert "uncovered" in w.view3d.plotter.actors
    # the slices through the largest uncovered piece show it, voxel by voxel
    c.set_display(show_outline=True, show_section=True)
    c.set_cursor(np.asarray(rep["regions"][0]["centroid_mm"]))
    d.settle()
    shown = [len(v.uncovered_on_slice(c.slice_index(v.view))[0]) for v in w.slices.values()]
    assert max(shown) > 0, shown
    d.shot("filter_coverage_coarse_ct")


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_following_the_windows_memory_advice_makes_the_shell(loaded, monkeypatch):
    """A run that cannot fit is refused before the job, with a coarser shell that fits; set it and
    the shell is made (the child process checks with the same budget: ACETADESK_MEMORY_BUDGET_MB)."""
    from acetadesk.base.memory_budget import BUDGET_ENV
    from acetadesk.surface.budget import estimate_for_segmentation

    d, w, c = loaded, loaded.w, loaded.c
    w.go_to("filter")
    d.wait_3d(60)
    fp = w.panels["filter"]
    fp.set_parameters(fast_filter_parameters())
    p = fp.parameters()
    preview = c.surface_preview
    args = (np.asarray(preview.bounds), float(preview.area), c.volume.spacing)
    full = estimate_for_segmentation(*args, p).memory_bytes
    coarse = estimate_for_segmentation(
        *args, p.__class__(**{**p.as_dict(), "resolution_mm": 1.0, "shell_voxel_mm": 1.0})
    ).memory_bytes
    assert coarse < full
    monkeypatch.setenv(BUDGET_ENV, f"{(full + coarse) / 2 / 2**20:.1f}")
    d.idle()
    d.qtbot.mouseClick(fp.run, Qt.MouseButton.LeftButton)
    d.settle()
    job = c.current_job
    assert (job is None or job.name != "Surface filter") and "shell" not in c.models  # refused first
    title, message = d.errors()[-1]
    advised = re.search(r"\u201cFinal remesh voxel\u201d and \u201cShell voxel\u201d ([\d.]+)", message)
    assert title == "Filter" and advised and "free now" in message, message
    fp.spins["resolution_mm"].setValue(float(advised.group(1)))
    fp.spins["shell_voxel_mm"].setValue(float(advised.group(1)))
    d.qtbot.mouseClick(fp.run, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and "shell" in c.models, 300, "the filter")
    assert c.case.filter_report["parameters"]["shell_voxel_mm"] == float(advised.group(1))
