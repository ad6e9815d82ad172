"""Segmentation tools on tiny synthetic volumes, with exact expected voxel counts."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation import brush, crop, islands, scissors, sides, threshold
from acetadesk.segmentation.labelmap import LabelMap


def make_volume(shape=(10, 12, 14), spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)) -> Volume:
    return Volume(np.full(shape, -1000, dtype=np.int16), spacing, origin)


def test_threshold_counts_and_upper_limit():
    v = make_volume()
    v.array[2:4, 3:6, 4:8] = 400  # 2*3*4 = 24 voxels
    v.array[6, 6, 6] = 3000
    lm = LabelMap(v)
    assert threshold.apply_threshold(lm, 250) == 25
    assert threshold.apply_threshold(lm, 250, 1000) == 24
    with pytest.raises(SegmentationError, match="upper threshold"):
        threshold.threshold_mask(v, 300, 200)


def test_islands_keep_remove_small_and_largest():
    v = make_volume()
    m = np.zeros(v.array.shape, bool)
    m[1:3, 1:3, 1:3] = True  # 8 voxels
    m[5:8, 5:8, 5:8] = True  # 27 voxels
    m[0, 11, 13] = True  # 1 voxel
    m[3, 3, 3] = True  # touches the first cube only at a corner: separate piece
    lm = LabelMap(v, m)
    assert islands.keep_island_at(lm, v.index_to_physical(np.array([6, 6, 6]))) == 27
    assert lm.voxel_count == 27
    lm.undo()
    assert islands.remove_small_islands(lm, 2.0) == 2  # the two single voxels
    assert lm.voxel_count == 35
    assert islands.keep_largest_islands(lm, 1) == 1 and lm.voxel_count == 27
    lm.undo()
    assert islands.remove_island_at(lm, v.index_to_physical(np.array([1, 1, 1]))) == 8
    assert lm.voxel_count == 27


def test_seed_just_off_the_bone_finds_the_piece_and_empty_seed_is_refused():
    v = make_volume()
    m = np.zeros(v.array.shape, bool)
    m[4:6, 4:6, 4:6] = True
    lm = LabelMap(v, m)
    # one voxel beside the cube (i=6): the nearest piece is kept
    assert islands.keep_island_at(lm, v.index_to_physical(np.array([6, 5, 5]))) == 8
    with pytest.raises(SegmentationError, match="no segmented piece"):
        islands.keep_island_at(lm, v.index_to_physical(np.array([13, 0, 0])))
    with pytest.raises(SegmentationError, match="outside the CT"):
        islands.keep_island_at(lm, np.array([100.0, 0, 0]))


def test_crop_box_in_patient_mm_with_offset_origin_and_spacing():
    v = make_volume(spacing=(0.5, 0.5, 2.0), origin=(-10.0, 20.0, 5.0))
    lm = LabelMap(v, np.ones(v.array.shape, bool))
    # x in [-9, -8]: i = 2..4 (3 columns); y all; z in [5, 9]: k = 0..2 (3 slices)
    removed = crop.crop_to_box(lm, crop.parse_box("-9:-8,0:100,5:9"))
    assert lm.voxel_count == 3 * 12 * 3
    assert removed == 10 * 12 * 14 - 108
    with pytest.raises(SegmentationError):
        crop.parse_box("1:2,3")


def test_brush_stroke_is_one_undo_step_and_erase_restores():
    v = make_volume(shape=(20, 20, 20))
    lm = LabelMap(v)
    centres = [v.index_to_physical(np.array([5, 10, 10])), v.index_to_physical(np.array([14, 10, 10]))]
    painted = brush.brush_stroke(lm, centres, 2.0, paint=True)
    # each ball of radius 2 voxels holds 33 voxel centres; the two do not overlap
    assert painted == 66 and lm.voxel_count == 66
    assert len(lm.history()) == 1
    assert brush.brush_stroke(lm, centres[:1], 2.0, paint=False) == 33
    lm.undo()
    assert lm.voxel_count == 66


def test_scissors_prism_along_view_and_outside_mode():
    v = make_volume(shape=(10, 10, 10))
    lm = LabelMap(v, np.ones(v.array.shape, bool))
    # a square around columns i 2..4, rows j 2..4, drawn in an axial view (looking along z)
    square = [[1.5, 1.5, 0], [4.5, 1.5, 0], [4.5, 4.5, 0], [1.5, 4.5, 0]]
    removed = scissors.scissors_cut(lm, square, [0, 0, 1])
    assert removed == 3 * 3 * 10
    lm.undo()
    kept_inside = scissors.scissors_cut(lm, square, [0, 0, 1], erase_inside=False)
    assert kept_inside == 1000 - 90 and lm.voxel_count == 90
    with pytest.raises(SegmentationError, match="three corners"):
        scissors.scissors_cut(lm, square[:2], [0, 0, 1])


def test_scissors_perspective_pyramid_cuts_more_far_away():
    v = make_volume(shape=(10, 10, 10))
    lm = LabelMap(v, np.ones(v.array.shape, bool))
    square = [[3.5, 3.5, 0], [5.5, 3.5, 0], [5.5, 5.5, 0], [3.5, 5.5, 0]]
    removed = scissors.scissors_cut(lm, square, [0, 0, 1], eye_mm=[4.5, 4.5, -5.0])
    # the pyramid widens with depth: more voxels than the 2x2 prism (40)
    assert removed > 40
    # at z = 0 (the drawing plane) only i, j in 4..5 are cut; at z = 9 the pyramid is 2.8x wider
    assert not lm.mask[0, 4:6, 4:6].any() and lm.mask[0, 3, 3] and lm.mask[0, 6, 6]
    assert not lm.mask[9, 2:8, 2:8].any() and lm.mask[9, 1, 1] and lm.mask[9, 8, 8]


def test_keep_side_at_the_midsagittal_plane():
    v = make_volume(shape=(4, 4, 20), origin=(-10.0, 0.0, 0.0))  # x from -10 to 9
    m = np.zeros(v.array.shape, bool)
    m[:, :, 2:5] = True  # x -8..-6: patient's right (LPS x < 0)
    m[:, :, 15:18] = True  # x 5..7: patient's left
    lm = LabelMap(v, m)
    x0 = sides.keep_side(lm, "right")
    assert -6 < x0 < 5
    assert lm.voxel_count == 4 * 4 * 3 and lm.mask[:, :, 2:5].all()
    lm.undo()
    sides.keep_side(lm, "left", plane_x_mm=0.0)
    assert lm.mask[:, :, 15:18].all() and not lm.mask[:, :, :10].any()
    with pytest.raises(SegmentationError):
        sides.keep_side(lm, "up")


def test_first_segmented_point_along_a_line_of_sight():
    from acetadesk.segmentation.islands import first_segmented_along

    ct = np.full((40, 40, 40), -1000, np.int16)
    ct[10:30, 10:30, 20:30] = 400  # a block: i (x) from 20 to 29 voxels
    v = Volume(ct, (1.0, 1.0, 1.0))
    lm = LabelMap(v)
    threshold.apply_threshold(lm, 250)
    start = v.index_to_physical(np.array([15.0, 20.0, 20.0]))  # 5 voxels before the block along +i
    along_i = v.index_to_physical(np.array([1.0, 0, 0])) - v.index_to_physical(np.zeros(3))
    hit = first_segmented_along(lm, start, along_i)
    assert hit is not None
    assert np.rint(v.physical_to_index(hit))[0] == 20  # the block's first voxel on the line
    away = -along_i
    assert first_segmented_along(lm, start, away) is None  # nothing behind the start
    assert first_segmented_along(lm, start, away * 0) is None  # no direction: no answer
    assert first_segmented_along(lm, start, -away, max_mm=3.0) is None  # too far for a click
