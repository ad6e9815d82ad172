"""The Fragments session: seeds by the tool, merge, delete, its own undo, saved with the case."""

from __future__ import annotations

import numpy as np

from acetadesk.workspace import Workspace
from acetadesk.workspace.tools import TOOLS
from tests.segmentation.test_fragments import LEFT, RIGHT, blocks


def workspace_on_blocks(tmp_path) -> Workspace:
    vol, _ = blocks()
    ws = Workspace()
    ws.new_case(vol, tmp_path / "ct.nii.gz", None, 0.0)
    ws.edit("threshold", lower_hu=250.0, upper_hu=3071.0)
    return ws


def test_seed_tool_splits_and_undo_is_its_own(tmp_path):
    ws = workspace_on_blocks(tmp_path)
    assert TOOLS["fragment_seed"].in_3d
    revision = ws.labelmap.revision
    ws.edit("fragment_seed", point_mm=LEFT)
    assert ws.fragments.fragments.count == 1
    result = ws.edit("fragment_seed", point_mm=RIGHT)
    assert "2 fragments" in result.message
    assert ws.labelmap.revision == revision, "the segmentation itself is unchanged"
    labels = ws.fragments.fragments.labels.copy()
    assert set(np.unique(labels)) == {0, 1, 2}
    ws.fragments.merge(1, 2)
    assert ws.fragments.fragments.count == 1
    assert ws.fragments.undo() == "Undid: Merge fragment 2 into 1"
    assert (ws.fragments.fragments.labels == labels).all()
    ws.fragments.delete_seed(ws.labelmap, 2)
    assert ws.fragments.fragments.count == 1 and len(ws.fragments.seeds) == 1
    ws.fragments.undo()
    ws.fragments.undo()
    ws.fragments.undo()
    assert ws.fragments.fragments is None and not ws.fragments.can_undo
    ws.fragments.redo()
    ws.fragments.redo()
    assert (ws.fragments.fragments.labels == labels).all()
    assert ws.undo().message.startswith("Undid: Threshold"), "Ctrl+Z undoes the segmentation"
    assert ws.fragments.stale(ws.labelmap)


def test_fragments_are_saved_with_the_case_and_reopened(tmp_path):
    from acetadesk import case as case_mod
    from acetadesk.segmentation.labelmap import LabelMap

    ws = workspace_on_blocks(tmp_path)
    ws.edit("fragment_seed", point_mm=LEFT)
    ws.edit("fragment_seed", point_mm=RIGHT)
    ws.case_folder = tmp_path / "case.acetacase"
    payload = ws.save_payload()
    payload.write()
    ws.saved(payload)
    assert ws.save_payload().fragments is None, "unchanged fragments are not written again"
    opened = case_mod.open_case(tmp_path / "case.acetacase")
    again = Workspace()
    saved = opened.segmentation()
    labelmap = LabelMap(ws.volume, saved.mask)
    again.restore(opened, ws.volume, labelmap, {})
    back = again.fragments.fragments
    assert back is not None and back.count == 2
    assert (back.labels == ws.fragments.fragments.labels).all()
    assert again.fragments.seeds == [LEFT, RIGHT]
    assert [f.name for f in back.fragments] == ["main fragment", "fragment 2"]
    assert not again.fragments.stale(labelmap)
