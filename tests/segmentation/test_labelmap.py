"""The label map's undo history: what it stores and what it costs."""

from __future__ import annotations

import numpy as np

from acetadesk.imaging.volume import Volume
from acetadesk.segmentation import brush, threshold
from acetadesk.segmentation.labelmap import LabelMap


def test_undo_redo_round_trip_and_redo_cleared_by_new_edit():
    v = Volume(np.zeros((8, 8, 8), np.int16), (1.0, 1.0, 1.0))
    v.array[2:5, 2:5, 2:5] = 500
    lm = LabelMap(v)
    threshold.apply_threshold(lm, 250)
    first = lm.mask.copy()
    brush.brush_stroke(lm, [[6.0, 6.0, 6.0]], 1.0, paint=True)
    second = lm.mask.copy()
    assert lm.undo() == "Paint 1 mm" and np.array_equal(lm.mask, first)
    assert lm.undo() == "Threshold 250 HU" and lm.voxel_count == 0
    assert lm.undo() is None
    assert lm.redo() and lm.redo() and np.array_equal(lm.mask, second)
    lm.undo()
    brush.brush_stroke(lm, [[0.0, 0.0, 0.0]], 1.0, paint=True)
    assert not lm.can_redo


def test_edit_that_changes_nothing_is_not_recorded():
    v = Volume(np.zeros((4, 4, 4), np.int16), (1.0, 1.0, 1.0))
    lm = LabelMap(v)
    assert lm.set_mask(np.zeros((4, 4, 4), bool), "nothing") is None
    assert lm.history() == []


def test_fifty_edits_on_a_512x512x300_volume_keep_history_under_200_mb():
    shape = (300, 512, 512)
    rng = np.random.default_rng(1)
    ct = np.full(shape, -1000, np.int16)
    ct[50:250, 100:400, 100:420] = 300  # a big "bone" block: the threshold flips 19 M voxels
    v = Volume(ct, (0.8, 0.8, 1.0))
    lm = LabelMap(v)
    threshold.apply_threshold(lm, 250)
    for n in range(49):
        paint = bool(n % 2)  # erase inside the block, paint in the empty margin below it
        k = rng.integers(10, 40) if paint else rng.integers(60, 240)
        c = v.index_to_physical(np.array([rng.integers(110, 410), rng.integers(110, 390), k], float))
        brush.brush_stroke(lm, [c], 6.0, paint=paint)
    assert len(lm.history()) == 50
    assert lm.history_bytes < 200 * 2**20
    # and each change really is small: the whole history is far below one copy of the mask
    assert lm.history_bytes < lm.mask.nbytes / 10
    for _ in range(50):
        lm.undo()
    assert lm.voxel_count == 0
