"""The open case without Qt: its rules, the table of tools, the save payload and the restore."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from acetadesk.base.errors import AcetaDeskError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import PatientInfo, Volume
from acetadesk.segmentation.threshold import BONE_LOWER_HU, BONE_UPPER_HU
from acetadesk.workspace import TOOLS, EditResult, Tool, ValidationState, Workspace
from acetadesk.workspace.work import read_case


def _two_cubes() -> Volume:
    """A 20^3 CT at 1 mm: a 4^3 cube (64 voxels) and a 2^3 cube (8 voxels) of bone in air."""
    a = np.full((20, 20, 20), -1000, np.int16)
    a[2:6, 2:6, 2:6] = 1000
    a[12:14, 12:14, 12:14] = 1000
    return Volume(a, (1.0, 1.0, 1.0))


@pytest.fixture
def ws(tmp_path) -> Workspace:
    w = Workspace()
    w.new_case(_two_cubes(), tmp_path / "ct.nrrd", None, time.time())
    w.case.ct.embedded, w.case.ct.path = "ct.nrrd", None  # saved inside the case (no CT file here)
    return w


def test_a_new_ct_resets_what_belonged_to_the_old_one(ws):
    ws.models = {"shell": object()}
    ws.filter_revision = 3
    ws.set_crop_box((0, 1, 0, 1, 0, 1))
    ws.new_case(_two_cubes(), ws.ct_path, None, time.time())
    assert ws.models == {} and ws.filter_revision is None and not ws.shell_stale
    assert ws.crop_box == tuple(ws.volume.physical_bounds())
    assert np.allclose(ws.cursor_mm, ws.volume.index_to_physical(np.array([10.0, 10.0, 10.0])))
    assert ws.labelmap.voxel_count == 0 and ws.case.record[-1].step == "load"


def test_the_cursor_is_clamped_to_the_ct_and_the_crop_box_is_normalised(ws):
    ws.set_cursor((-50.0, 7.2, 500.0))
    assert np.allclose(ws.cursor_mm, (0.0, 7.2, 19.0))  # clamped, not rounded
    ws.step_slice("axial", -100)
    assert ws.slice_index("axial") == 0
    ws.set_crop_box((5, 1, 9, 2, 3, 3))
    assert ws.crop_box == (1.0, 5.0, 2.0, 9.0, 3.0, 3.0)


def test_edits_through_the_table_count_exact_voxels_and_are_one_undo_step_each(ws):
    assert ws.edit("threshold", lower_hu=500, upper_hu=BONE_UPPER_HU).value == 72
    assert ws.display.lower_hu == 500 and ws.display.preview is False  # the sliders show it
    r = ws.edit("small_islands", min_mm3=10)
    assert r.value == 1 and ws.labelmap.voxel_count == 64
    assert ws.tool_parameters["small_islands"]["min_mm3"] == 10  # the user's value is kept
    ws.set_crop_box((0, 3.5, 0, 19, 0, 19))
    assert ws.edit("crop").value == 32  # the box from the workspace: x 4 and 5 go
    assert len(ws.labelmap.history()) == 3
    assert ws.undo().message.startswith("Undid") and ws.labelmap.voxel_count == 64
    steps = [r.parameters for r in ws.case.record if r.step == "segment"]
    assert [s["edit"] for s in steps] == ["Threshold", "Remove small islands", "Crop"]  # no undo
    assert steps[0]["lower_hu"] == 500 and steps[2]["box_mm"] == [0.0, 3.5, 0.0, 19.0, 0.0, 19.0]


def test_tool_settings_come_from_the_workspace_and_unknown_ones_are_refused(ws):
    ws.edit("threshold")  # the display's thresholds
    assert ws.labelmap.voxel_count == 72 and ws.display.lower_hu == BONE_LOWER_HU
    ws.set_tool_parameters("brush", radius_mm=1.0)
    painted = ws.edit("paint", centres_mm=[(10.0, 10.0, 10.0)])
    assert painted.value == 7  # a 1 mm ball at 1 mm spacing: the centre and its 6 neighbours
    assert ws.case.record[-1].parameters == {"edit": "Paint", "radius_mm": 1.0, "dabs": 1}
    with pytest.raises(ValueError, match="no setting"):
        ws.set_tool_parameters("brush", size=2)
    with pytest.raises(ValueError, match="no segmentation tool 'blur'"):
        ws.edit("blur")
    empty = Workspace()
    with pytest.raises(AcetaDeskError, match="Load a CT first"):
        empty.edit("threshold", lower_hu=1, upper_hu=2)


def test_a_tool_can_return_named_removed_parts_as_one_undo_step(ws, monkeypatch):
    """The shape a one-click separation tool will use: a label map change plus what it took out."""

    def split(labelmap, keep: str) -> EditResult:
        mask = labelmap.mask.copy()
        parts = {"small cube": mask & (np.arange(20)[None, None, :] >= 10)}
        mask[parts["small cube"]] = False
        labelmap.set_mask(mask, f"Separate: keep the {keep}")
        return EditResult("separate", 64, "Kept the large cube", removed=parts)

    tool = Tool("split", "Split", "Split the pieces.", split, lambda p, v: "")
    monkeypatch.setitem(TOOLS, "split", tool)  # not "separate": that one is real
    ws.edit("threshold", lower_hu=500, upper_hu=BONE_UPPER_HU)
    r = ws.edit("split", keep="large cube")
    assert r.removed["small cube"].sum() == 8 and ws.labelmap.voxel_count == 64
    ws.undo()
    assert ws.labelmap.voxel_count == 72  # the separation was one step


def test_the_save_payload_and_the_restore_keep_the_workspace(ws, tmp_path):
    ws.edit("threshold", lower_hu=500, upper_hu=BONE_UPPER_HU)
    ws.set_window(400, 40)
    ws.set_cursor((3, 4, 5))
    ws.set_tool_parameters("scissors", erase_inside=False)
    ws.validation.landmarks.add("planned", (1.0, 2.0, 3.0))
    ws.validation.tolerance_mm = 0.5
    ws.retarget(tmp_path / "mine")
    payload = ws.save_payload()
    assert payload.folder.name == "mine.acetacase" and payload.labelmap is ws.labelmap
    folder = payload.write()
    ws.saved(payload)
    assert ws.save_payload().labelmap is None  # unchanged since: not written again
    saved = json.loads((folder / "case.json").read_text())
    assert saved["ui_state"]["tool_parameters"]["scissors"] == {"erase_inside": False}

    other = Workspace()
    r = read_case(folder, Task())
    other.restore(r.opened, r.volume, r.labelmap, r.models, r.sections, r.surface)
    assert (other.display.window, other.display.level) == (400.0, 40.0)
    assert np.allclose(other.cursor_mm, (3, 4, 5)) and other.display.lower_hu == 500
    assert other.tool_parameters["scissors"]["erase_inside"] is False
    assert other.tool_parameters["brush"]["radius_mm"] == TOOLS["paint"].parameters["radius_mm"]
    assert other.validation.tolerance_mm == 0.5
    assert other.validation.landmarks.counts() == {"planned": 1, "printed": 0, "complete": 0}
    assert other.labelmap.voxel_count == 72 and other.warnings == []


def test_save_as_after_an_autosave_takes_an_embedded_ct_along(tmp_path):
    """A CT embedded by the autosave (its path named the patient) goes with the case to its new folder."""
    ws = Workspace()
    ws.new_case(_two_cubes(), tmp_path / "ct.nrrd", None, time.time())
    ws.case.ct.embedded, ws.case.ct.path = "ct.nrrd", None  # as an autosave leaves it
    first = ws.save_payload()
    first.write()
    ws.saved(first)
    ws.retarget(tmp_path / "elsewhere")
    folder = ws.save_payload().write()
    r = read_case(folder, Task())
    assert r.volume.shape_ijk == (20, 20, 20)


def test_validation_state_round_trips_through_json_and_leaves_out_a_path_naming_the_patient():
    st = ValidationState(printed_path="/scans/print.stl", tolerance_mm=0.75, refine=False)
    st.landmarks.add("printed", (4.0, 5.0, 6.0))
    st.last_result = {"passed": True, "mad_mm": 0.2}
    back = ValidationState.from_json(json.loads(json.dumps(st.to_json())))
    assert back.to_json() == st.to_json() and back.refine is False

    st.printed_path = "/scans/ACETA-0001/print.stl"
    assert st.to_json(PatientInfo(name="Doe^Jane", patient_id="ACETA-0001"))["printed_path"] is None
    assert ValidationState.from_json(None).tolerance_mm == 1.0
