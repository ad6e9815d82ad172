"""Scan conversion of closed surfaces (exact parity, any number of crossings) and the cost check."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
import pyvista as pv

from acetadesk.base.errors import FilterError
from acetadesk.surface import budget
from acetadesk.surface.budget import check_budget, filter_cost
from acetadesk.surface.mesh import make_mesh, points_inside
from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter
from acetadesk.surface.queries import ClosestPoints
from acetadesk.surface.remesh import grid_of, row_crossings, voxelize
from acetadesk.surface.topology import faces_of


def _centres(mesh: pv.PolyData, h: float, mask: np.ndarray) -> np.ndarray:
    origin, _ = grid_of(np.asarray(mesh.bounds), h)
    kji = np.indices(mask.shape).reshape(3, -1).T
    return origin + kji[:, ::-1] * h


def test_voxelize_matches_the_winding_number_of_a_sphere():
    mesh = pv.Sphere(radius=10.0, center=(1.1, -2.3, 0.7), theta_resolution=40, phi_resolution=40)
    h = 0.7
    mask, _ = voxelize(mesh, h)
    inside = points_inside(mesh, _centres(mesh, h, mask))
    assert mask.sum() > 1000
    assert np.array_equal(mask.ravel().astype(bool), inside)


def test_rows_through_edges_and_vertices_cross_an_even_number_of_times():
    # a box on the grid: every row at its faces' height runs exactly along an edge or a vertex
    h = 0.5
    box = pv.Box(bounds=(0.0, 4.0, 0.0, 3.0, 0.0, 2.0), level=3).triangulate()
    pts, faces = np.asarray(box.points, dtype=float), faces_of(box)
    origin, dims = grid_of(np.asarray(box.bounds), h)
    row, _ = row_crossings(pts, faces, origin, h, dims)
    counts = np.bincount(row, minlength=int(dims[1] * dims[2]))
    assert counts.max() == 2 and np.all(counts % 2 == 0)
    mask, _ = voxelize(box, h)
    # rows on the box's faces are decided one way, consistently: a whole number of rows per layer
    inside = points_inside(box, _centres(box, h, mask) + np.array([1e-3, 1e-4, 1e-5]))
    assert abs(int(mask.sum()) - int(inside.sum())) <= mask.shape[2] * (mask.shape[0] + mask.shape[1])


def test_many_crossings_per_row_cost_no_rounds():
    # 30 thin plates one behind another along x: 60 crossings on every row through them
    plates = [pv.Box(bounds=(2.0 * i, 2.0 * i + 0.8, -20, 20, -20, 20)).triangulate() for i in range(30)]
    mesh = pv.merge(plates)
    h = 0.4
    start = time.perf_counter()
    mask, _ = voxelize(mesh, h)
    elapsed = time.perf_counter() - start
    assert mask.sum() > 0
    row_through = mask[mask.shape[0] // 2, mask.shape[1] // 2]
    assert int(np.count_nonzero(np.diff(row_through.astype(np.int8)) == 1)) == 30
    sample = _centres(mesh, h, mask)[::11]
    off_surface = ClosestPoints(mesh).distance(sample) > 1e-6  # grid points on a plate's face are moot
    inside = points_inside(mesh, sample[off_surface])
    assert np.array_equal(mask.ravel()[::11][off_surface].astype(bool), inside)
    print(f"voxelized {mask.size / 1e6:.1f} M voxels with 60 crossings a row in {elapsed:.2f} s")


def test_an_open_surface_toggles_nothing_on_the_rows_through_its_hole():
    sphere = pv.Sphere(radius=5.0, theta_resolution=30, phi_resolution=30)
    pts, faces = np.asarray(sphere.points), faces_of(sphere)
    keep = pts[faces].mean(axis=1)[:, 0] > -4.0  # the cap facing -x removed
    mask, _ = voxelize(make_mesh(pts, faces[keep]), 0.5)
    closed, _ = voxelize(sphere, 0.5)
    assert 0 < mask.sum() < closed.sum()


GIB = 2**30
HEMIPELVIS = (np.array([0, 155, 0, 127, 0, 201]), 425_000, 108_554.0)  # 001_RI's segmented model
CHEST = (np.array([0, 330, 0, 240, 0, 300]), 900_000, 260_000.0)


def test_the_memory_budget_is_what_the_machine_has_free_not_a_fixed_ceiling(monkeypatch):
    """Issue 19: a 3 GB job was refused on a 24 GB machine by a fixed 2 GB ceiling."""
    p = FilterParameters()
    chest = filter_cost(*CHEST[:2], p, CHEST[2])
    assert chest.memory_bytes > 2 * GIB  # what the old ceiling refused
    monkeypatch.setattr(budget, "budget_bytes", lambda: int(0.8 * 20 * GIB))  # 24 GB, 20 GB free
    assert check_budget(*CHEST[:2], p, CHEST[2]).memory_bytes == chest.memory_bytes
    monkeypatch.setattr(budget, "budget_bytes", lambda: int(chest.memory_bytes * 0.9))
    with pytest.raises(FilterError, match="free now"):
        check_budget(*CHEST[:2], p, CHEST[2])


def test_a_memory_refusal_advises_a_coarser_shell_that_fits(monkeypatch):
    p = FilterParameters()
    cost = filter_cost(*HEMIPELVIS[:2], p, HEMIPELVIS[2])
    free = int(0.6 * cost.memory_bytes)
    monkeypatch.setattr(budget, "budget_bytes", lambda: free)
    with pytest.raises(FilterError) as err:
        check_budget(*HEMIPELVIS[:2], p, HEMIPELVIS[2])
    advised = float(re.search(r"resolution_mm and shell_voxel_mm ([\d.]+)", str(err.value)).group(1))
    assert advised > p.shell_voxel_mm and "crop" in str(err.value)
    followed = FilterParameters(resolution_mm=advised, shell_voxel_mm=advised)
    followed.validate()
    assert check_budget(*HEMIPELVIS[:2], followed, HEMIPELVIS[2]).memory_bytes <= free


def test_time_is_an_estimate_refused_only_beyond_the_minutes_allowed(monkeypatch):
    monkeypatch.setattr(budget, "budget_bytes", lambda: 64 * GIB)
    p = FilterParameters()
    chest = check_budget(*CHEST[:2], p, CHEST[2])  # no limit asked: it runs, however long
    assert chest.seconds > 30 and chest.describe().startswith("about ")
    with pytest.raises(FilterError) as err:
        check_budget(*CHEST[:2], p, CHEST[2], max_seconds=chest.seconds / 2)
    minutes = float(re.search(r"max_minutes ([\d.]+)", str(err.value)).group(1))
    assert check_budget(*CHEST[:2], p, CHEST[2], max_seconds=60 * minutes).seconds <= 60 * minutes


def test_the_filter_refuses_a_model_that_cannot_fit_before_any_work(monkeypatch):
    big = pv.Box(bounds=(0, 340, 0, 250, 0, 320)).triangulate()
    monkeypatch.setattr(budget, "budget_bytes", lambda: 200 * 2**20)
    stages: list[str] = []
    from acetadesk.base.progress import Task

    with pytest.raises(FilterError, match="crop the segmentation"):
        SurfaceFilter(FilterParameters()).run(big, Task(lambda s, f: stages.append(s)))
    assert stages == []  # not one stage started


@pytest.mark.parametrize("level", [0.0, 0.5])
def test_contour_faces_out_of_the_region_above_the_level(level):
    """A hollow ball: the outer side faces away from the centre, the cavity's side towards it."""
    from acetadesk.surface.remesh import contour_grid
    from acetadesk.surface.topology import face_normals, signed_volume

    h = 0.5
    ax = np.arange(-12.0, 12.0 + h / 2, h)
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    r = np.sqrt(x**2 + y**2 + z**2)
    # above the level for 5.1 < r < 9.9 (radii off the grid: no triangle of zero area)
    field = (level + np.minimum(9.9 - r, r - 5.1)).astype(np.float32)
    shell = contour_grid(field, np.array([ax[0]] * 3), h, level)
    pts, f = np.asarray(shell.points), faces_of(shell)
    centre = pts[f].mean(axis=1)
    radial = np.einsum("ij,ij->i", face_normals(pts, f), centre) / np.linalg.norm(centre, axis=1)
    outer = np.linalg.norm(centre, axis=1) > 7.5
    assert outer.any() and (~outer).any()
    assert np.all(radial[outer] > 0) and np.all(radial[~outer] < 0)
    assert signed_volume(pts, f) == pytest.approx(4 / 3 * np.pi * (9.9**3 - 5.1**3), rel=0.02)
