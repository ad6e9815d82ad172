"""Core helpers of the desktop app (no Qt): slice geometry, previews, mesh sections, child processes."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import pyvista as pv

from acetadesk.errors import Cancelled, SegmentationError
from acetadesk.imaging.slices import SliceGeometry, axis_assignment, window_to_uint8
from acetadesk.imaging.volume import Volume
from acetadesk.processes import BackgroundCrash, run_in_process
from acetadesk.progress import Task
from acetadesk.segmentation.preview import (
    block_reduce_any,
    outline,
    preview_factor,
    preview_surface,
    threshold_slice,
)
from acetadesk.segmentation.threshold import threshold_mask
from acetadesk.surface.mesh import extract_surface
from acetadesk.surface.sections import MeshSections

TARGETS = "tests.ui._proc_targets"


def _marked_volume(direction: np.ndarray) -> Volume:
    arr = np.zeros((10, 12, 14), dtype=np.int16)
    vol = Volume(arr, (0.5, 0.7, 2.0), (100.0, 50.0, -20.0), direction)
    return vol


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


def test_sphere_section_is_a_circle():
    sphere = pv.Sphere(radius=10.0, center=(1, 2, 3), theta_resolution=120, phi_resolution=120)
    sec = MeshSections(sphere)
    seg = sec.segments((1, 2, 3), (0, 0, 1))
    assert len(seg) > 100
    r = np.linalg.norm(seg.reshape(-1, 3) - (1, 2, 3), axis=1)
    assert np.allclose(seg[..., 2], 3.0) and r.min() > 9.9 and r.max() <= 10.0 + 1e-6
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).sum()
    assert length == pytest.approx(2 * np.pi * 10, rel=0.01)
    off = sec.segments((1, 2, 6), (0, 0, 1))  # a smaller circle, radius sqrt(100 - 9)
    r6 = np.linalg.norm(off.reshape(-1, 3)[:, :2] - (1, 2), axis=1)
    assert np.allclose(r6, np.sqrt(91), atol=0.05)
    assert len(sec.segments((1, 2, 14), (0, 0, 1))) == 0


def test_process_runs_with_progress():
    seen = []
    out = run_in_process(f"{TARGETS}:count", Task(lambda s, f: seen.append((s, f))), n=5)
    assert out["n"] == 5 and out["pid"] != os.getpid()
    assert seen[-1] == ("counting", 1.0)


def test_process_cancel_stops_the_child():
    task = Task()
    task.progress = lambda s, f: task.cancel.cancel()
    t0 = time.monotonic()
    with pytest.raises(Cancelled):
        run_in_process(f"{TARGETS}:loop_until_cancelled", task)
    assert time.monotonic() - t0 < 20


def test_process_that_ignores_cancel_is_killed():
    task = Task()
    task.progress = lambda s, f: task.cancel.cancel()
    t0 = time.monotonic()
    with pytest.raises(Cancelled):
        run_in_process(f"{TARGETS}:ignore_cancel", task, grace_s=0.5)
    assert time.monotonic() - t0 < 20


def test_process_errors_come_back_readable():
    with pytest.raises(SegmentationError, match="threshold the CT first"):
        run_in_process(f"{TARGETS}:user_error")
    with pytest.raises(BackgroundCrash, match="ZeroDivisionError") as info:
        run_in_process(f"{TARGETS}:crash")
    assert "Traceback" in info.value.details


def test_display_copy_reduces_a_large_mesh_in_place():
    from acetadesk.surface.filter_job import display_copy

    sphere = pv.Sphere(radius=20, theta_resolution=300, phi_resolution=300)
    small = display_copy(sphere, max_faces=20_000)
    assert small.n_cells < 30_000 and small.n_cells > 5_000
    assert np.allclose(small.bounds, sphere.bounds, atol=1.5)
    assert display_copy(small, max_faces=10**6) is small


def test_display_copy_keeps_the_two_sides_of_a_thin_shell_apart():
    """Reducing a 0.8 mm shell for display must not fuse its outer and inner side (a pitted look)."""
    from acetadesk.surface.filter_job import display_copy

    outer = pv.Sphere(radius=20.0, theta_resolution=200, phi_resolution=200)
    inner = pv.Sphere(radius=19.2, theta_resolution=200, phi_resolution=200).flip_faces()
    shell = outer.append_polydata(inner).triangulate()
    small = display_copy(shell, max_faces=8_000)  # a grid cell of this budget is twice the wall
    assert small.n_cells <= 8_500
    r = np.linalg.norm(np.asarray(small.points), axis=1)
    assert np.all((np.abs(r - 20.0) < 0.25) | (np.abs(r - 19.2) < 0.25)), np.sort(r)[[0, -1]]
    assert np.count_nonzero(np.abs(r - 19.2) < 0.25) > 1000  # the inner side is still there


def test_staged_progress_is_a_fraction_of_the_whole_that_never_goes_back():
    from acetadesk.progress import staged

    seen = []
    task = staged(Task(lambda stage, f: seen.append((stage, round(f, 3)))), {"a": 1.0, "b": 3.0})
    task.report("a", 0.0)
    task.report("a", 1.0)  # the first quarter of the work done: 25%, not 100%
    task.report("b", 0.5)
    task.report("elsewhere", 0.9)  # a stage the weights do not know keeps the fraction reached
    task.report("a", 0.5)  # a late report of an earlier stage does not move the bar back
    task.report("b", 1.0)
    assert seen == [("a", 0.0), ("a", 0.25), ("b", 0.625), ("elsewhere", 0.625), ("a", 0.625), ("b", 1.0)]
