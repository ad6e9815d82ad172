"""Slice geometry of the views: the radiological convention, screen <-> mm, windowing."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.imaging.slices import SliceGeometry, axis_assignment, window_to_uint8
from acetadesk.imaging.volume import Volume


def _marked_volume(direction: np.ndarray) -> Volume:
    arr = np.zeros((10, 12, 14), dtype=np.int16)
    return Volume(arr, (0.5, 0.7, 2.0), (100.0, 50.0, -20.0), direction)


def _voxel_at_extreme(vol: Volume, axis: int, sign: float) -> tuple[int, int, int]:
    """(k, j, i) of the corner voxel furthest along LPS axis `axis` in direction `sign`."""
    k, j, i = vol.array.shape
    corners = [(a, b, c) for a in (0, k - 1) for b in (0, j - 1) for c in (0, i - 1)]
    mm = [vol.index_to_physical(np.array(kji[::-1], float)) for kji in corners]
    return corners[int(np.argmax([sign * p[axis] for p in mm]))]


@pytest.mark.parametrize(
    "direction", [np.eye(3), np.diag([-1.0, -1.0, 1.0]), np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]])]
)
def test_views_follow_the_radiological_convention(direction):
    vol = _marked_volume(direction)
    for view, (axis, sign, where) in {
        "axial": (0, -1, "left"),  # patient's right (-x) on the screen's left
        "coronal": (2, +1, "top"),  # superior (+z) at the top
        "sagittal": (1, -1, "left"),  # anterior (-y) on the left
    }.items():
        g = SliceGeometry.of(vol, view)
        kji = _voxel_at_extreme(vol, axis, sign)
        idx, col, row = g.screen_of(np.array(kji, float))
        if where == "left":
            assert col == 0, view
        else:
            assert row == 0, view
        img = vol.array.copy()
        img[kji] = 99
        assert g.extract(img, int(idx))[int(row), int(col)] == 99
        assert g.voxel(idx, col, row) == kji
        assert g.extract(img, int(idx)).shape == (g.height, g.width)


def test_screen_and_mm_round_trip():
    vol = _marked_volume(np.diag([-1.0, -1.0, 1.0]))
    g = SliceGeometry.of(vol, "coronal")
    pts = np.array([[3.2, 1.5, 7.75], [0, 0, 0], [9, 11, 13]], float)  # (index, col, row)
    mm = np.array([g.mm(vol, *p) for p in pts])
    back = g.screen_of_mm(vol, mm)
    assert np.allclose(back, pts)
    _origin, normal = g.plane(vol, 4)
    assert abs(normal @ np.array([0, 1.0, 0])) == pytest.approx(1.0)
    assert np.allclose(g.view_direction(vol), [0, 1, 0])  # coronal: looking at the patient's front
    assert np.allclose(SliceGeometry.of(vol, "axial").view_direction(vol), [0, 0, 1])
    assert g.pixel_mm == (0.5, 2.0)  # across: x (i), down: z (k)


def test_axis_assignment_of_a_permuted_grid():
    d = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]])  # i along y, j along z, k along x
    assert axis_assignment(d) == (0, 2, 1)  # x <- k (axis 0), y <- i (axis 2), z <- j (axis 1)


def test_window_maps_level_to_mid_grey():
    img = np.array([[-1000, 400, 1300, 3000]], dtype=np.int16)
    out = window_to_uint8(img, 1800, 400)
    assert out.dtype == np.uint8 and out.flags.c_contiguous
    assert out[0, 0] == 0 and abs(int(out[0, 1]) - 127) <= 1 and out[0, 3] == 255
