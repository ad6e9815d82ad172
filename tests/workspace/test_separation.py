"""The one-click separation as a workspace tool (Qt-free): one undo step, parts to take back, refusals.

A coarse phantom (1.5 mm, the hip and sacrum region) with a 3 mm cartilage gap, so that the joint
still shows at that voxel size; its analytic truth says which voxel belongs to which bone.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.sample.phantom import PhantomGeometry, PhantomSpec, phantom_with_truth
from acetadesk.workspace import Workspace

LOWER_HU = 250.0
HEMIPELVIS, FEMUR, SACRUM = 1, 2, 3  # the phantom's truth labels


@pytest.fixture(scope="module")
def phantom():
    spec = PhantomSpec(
        spacing=(1.5, 1.5, 1.5), z_range=(-70.0, 112.0), geometry=PhantomGeometry(head_radius=25.0)
    )
    vol, parts, _ = phantom_with_truth(spec)
    return vol, parts


@pytest.fixture
def ws(phantom, tmp_path) -> Workspace:
    vol, _truth = phantom
    w = Workspace()
    w.new_case(vol, tmp_path / "ct.nrrd", None, time.time())
    w.edit("threshold", lower_hu=LOWER_HU, upper_hu=3071.0)
    return w


def test_separate_removes_the_femoral_head_and_sacrum_as_one_undo_step(ws, phantom):
    _vol, truth = phantom
    before = np.array(ws.labelmap.mask)
    steps = len(ws.labelmap.history())
    result = ws.edit("separate", side="right")
    mask = np.asarray(ws.labelmap.mask)
    for label in (HEMIPELVIS, FEMUR, SACRUM):
        assert (truth == label)[before].sum() > 5000  # each bone is really in the thresholded CT
    assert (mask & (truth == HEMIPELVIS)).sum() == (before & (truth == HEMIPELVIS)).sum()  # all kept
    assert (mask & (truth == FEMUR)).sum() == 0 and (mask & (truth == SACRUM)).sum() == 0
    assert len(ws.labelmap.history()) == steps + 1
    names = [p.name for p, taken in ws.removed_parts()]
    assert {"femoral head", "sacrum/spine"} <= set(names)
    head = ws.separation.parts["femoral head"]
    femur = before & (truth == FEMUR)
    assert (head.mask & femur).sum() == femur.sum()  # every femur voxel is in the removed part
    assert head.voxels == int(head.mask.sum())
    assert head.volume_cm3 == pytest.approx(head.voxels * 1.5**3 / 1000)
    assert "femoral head" in result.message and "removed" in result.message
    assert ws.tool_parameters["separate"]["side"] == "right"  # the choice is kept with the case
    assert ws.case.record[-1].parameters["side"] == "right"
    assert ws.case.record[-1].result["removed_cm3"]["femoral head"] == pytest.approx(head.volume_cm3, abs=0.1)

    ws.undo()
    assert np.array_equal(ws.labelmap.mask, before)
    assert ws.removed_parts() == []  # the list goes with the separation
    ws.redo()
    assert [p.name for p, _ in ws.removed_parts()] == names


def test_taking_a_part_back_adds_its_voxels_as_one_undo_step(ws, phantom):
    _vol, truth = phantom
    ws.edit("separate", side="right")
    separated = np.array(ws.labelmap.mask)
    added = ws.edit("take_back", part="femoral head").value
    mask = np.asarray(ws.labelmap.mask)
    head = ws.separation.parts["femoral head"].mask
    assert added == int(head.sum()) > 5000
    assert (mask & (truth == FEMUR)).sum() > 5000
    assert np.array_equal(mask & ~head, separated)  # nothing else changed
    assert {p.name: taken for p, taken in ws.removed_parts()} == {
        "femoral head": True,
        "sacrum/spine": False,
    }
    ws.undo()
    assert np.array_equal(ws.labelmap.mask, separated)
    assert not any(taken for _p, taken in ws.removed_parts())


def test_a_refusal_changes_nothing(ws, phantom, tmp_path):
    vol, _truth = phantom
    before = np.array(ws.labelmap.mask)
    steps = len(ws.labelmap.history())
    with pytest.raises(SegmentationError, match=r"hemipelvis|side"):
        ws.edit("separate", side="left")  # a right hemipelvis only: nothing on the left
    assert np.array_equal(ws.labelmap.mask, before) and len(ws.labelmap.history()) == steps
    assert ws.separation is None

    empty = Workspace()
    empty.new_case(vol, tmp_path / "ct.nrrd", None, time.time())
    with pytest.raises(SegmentationError, match="empty"):
        empty.edit("separate", side="right")
    assert empty.labelmap.voxel_count == 0 and not empty.labelmap.can_undo

    with pytest.raises(SegmentationError, match="no removed part"):
        ws.edit("take_back", part="femoral head")


def test_the_side_preset_is_the_last_choice_else_the_crosshairs_side():
    vol = Volume(np.zeros((4, 4, 10), np.int16), (1.0, 1.0, 1.0))  # x from 0 to 9 mm
    ws = Workspace()
    ws.new_case(vol, "ct.nrrd", None, time.time())
    ws.set_cursor((8.0, 1.0, 1.0))
    assert ws.separation_side() == "left"  # LPS: +x is the patient's left
    ws.set_cursor((1.0, 1.0, 1.0))
    assert ws.separation_side() == "right"
    ws.set_tool_parameters("separate", side="left")
    assert ws.separation_side() == "left"
    payload = ws.save_payload()  # saved with the case like the other tools' settings
    assert payload.case.ui_state["tool_parameters"]["separate"] == {"side": "left"}


def test_a_cancelled_separation_changes_nothing(ws):
    from acetadesk.base.errors import Cancelled
    from acetadesk.base.progress import Task

    stages: list[str] = []
    task = Task(progress=lambda stage, f: stages.append(stage))
    task.cancel.cancel()  # the user pressed Esc: the core stops at its first report
    before = np.array(ws.labelmap.mask)
    steps = len(ws.labelmap.history())
    with pytest.raises(Cancelled):
        ws.plan_edit("separate", side="right").run(task)
    assert stages and np.array_equal(ws.labelmap.mask, before) and len(ws.labelmap.history()) == steps
