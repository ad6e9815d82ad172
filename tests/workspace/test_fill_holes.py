"""The fill-holes tool (the one-file example): exact voxel counts on a tiny synthetic volume."""

from __future__ import annotations

import time

import numpy as np
import pytest

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.workspace import TOOLS, Workspace


def _hollow_cube() -> Volume:
    """A 12^3 bone cube at 1 mm with a closed 2^3 pore, a closed 4^3 cavity and a notch to outside."""
    a = np.full((20, 20, 20), -1000, np.int16)
    a[4:16, 4:16, 4:16] = 1000
    a[6:8, 6:8, 6:8] = -1000  # pore: 8 voxels
    a[9:13, 9:13, 9:13] = -1000  # cavity: 64 voxels
    a[4:6, 12:14, 12:14] = -1000  # a notch open to the outside: never a hole
    return Volume(a, (1.0, 1.0, 1.0))


@pytest.fixture
def ws(tmp_path) -> Workspace:
    w = Workspace()
    w.new_case(_hollow_cube(), tmp_path / "ct.nrrd", None, time.time())
    w.edit("threshold", lower_hu=500, upper_hu=3000)
    return w


def test_it_is_found_by_the_tool_table_and_fills_only_closed_holes_up_to_the_size(ws):
    assert "fill_holes" in TOOLS and TOOLS["fill_holes"].button == "Fill holes"
    before = ws.labelmap.voxel_count
    assert ws.edit("fill_holes", max_mm3=10).value == 8  # the pore, not the cavity
    assert ws.labelmap.voxel_count == before + 8
    assert ws.edit("fill_holes", max_mm3=0).value == 64  # then every hole: the cavity
    assert not ws.labelmap.mask[4:6, 12:14, 12:14].any()  # the notch stays open
    ws.undo()
    assert ws.labelmap.voxel_count == before + 8  # one undo step per use
    assert ws.tool_parameters["fill_holes"] == {"max_mm3": 0}  # the user's setting is kept
    assert ws.case.record[-1].parameters == {"edit": "Fill holes", "max_mm3": 0}


def test_an_empty_segmentation_is_said(ws):
    ws.edit("threshold", lower_hu=5000, upper_hu=6000)
    with pytest.raises(SegmentationError, match="empty"):
        ws.edit("fill_holes")
