"""What the views draw of a segmentation: the threshold preview, outlines, the coarse 3D surface."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.slices import SliceGeometry
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.preview import block_reduce_any, outline, threshold_slice
from acetadesk.segmentation.threshold import threshold_mask
from acetadesk.surface.mesh import extract_surface
from acetadesk.surface.preview import preview_factor, preview_surface


def test_slice_threshold_matches_the_volume_threshold():
    rng = np.random.default_rng(1)
    vol = Volume(rng.integers(-1000, 2000, (8, 9, 10)).astype(np.int16), (1, 1, 1))
    full = threshold_mask(vol, 250, 1200)
    g = SliceGeometry.of(vol, "sagittal")
    for idx in range(g.n_slices):
        assert np.array_equal(threshold_slice(g.extract(vol.array, idx), 250, 1200), g.extract(full, idx))
    with pytest.raises(SegmentationError):
        threshold_mask(vol, 300, 200)


def test_outline_of_a_square():
    m = np.zeros((7, 7), bool)
    m[1:6, 1:6] = True
    o = outline(m)
    assert o.sum() == 16 and not o[3, 3] and o[1, 3]


def test_block_reduce_keeps_thin_pieces():
    m = np.zeros((9, 9, 9), bool)
    m[4, 4, 4] = True
    small = block_reduce_any(m, 4)
    assert small.shape == (3, 3, 3) and small.sum() == 1 and small[1, 1, 1]
    assert preview_factor((400, 512, 512), 6_000_000) == 3


def test_preview_surface_is_coarse_but_in_place():
    arr = np.zeros((60, 60, 60), np.int16)
    arr[10:50, 15:45, 20:40] = 1
    vol = Volume(arr, (0.5, 0.5, 0.5), (10, 20, 30))
    fine = extract_surface(arr > 0, vol)
    coarse = preview_surface(arr > 0, vol, max_voxels=30_000)
    assert coarse.n_points < fine.n_points / 3  # factor 2: a quarter of the vertices
    assert np.allclose(coarse.bounds, fine.bounds, atol=1.5)
    assert preview_surface(np.zeros_like(arr, bool), vol) is None
