"""The shell's coverage of the bone (issue 19) on small synthetic cases with known answers, and the
pieces it is made of: outer voxels, distances to a mesh, a coarse mask's resampling, the words."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from acetadesk.imaging.volume import Volume
from acetadesk.surface.coverage import measure_coverage, outer_voxels
from acetadesk.surface.coverage_text import coverage_advice, coverage_line
from acetadesk.surface.mesh import extract_surface, make_mesh
from acetadesk.surface.queries import ClosestPoints, SurfaceDistance, point_triangle_squared
from acetadesk.surface.segmented import fine_factors, fine_mask, is_coarse, segmented_model
from acetadesk.surface.topology import compact, faces_of


def _grid(shape, spacing=1.0):
    return Volume(np.zeros(shape, dtype=np.int16), (spacing,) * 3, (0.0, 0.0, 0.0))


def _ball(shape, centre, radius, spacing=1.0):
    k, j, i = np.indices(shape) * spacing
    c = np.asarray(centre)
    return (i - c[0]) ** 2 + (j - c[1]) ** 2 + (k - c[2]) ** 2 <= radius**2


def _scipy_outer(mask, spacing=1.0, closing_mm=3.0):
    """The definition written the plain way: scipy's closing with a ball, fill holes, bone next to outside."""
    from scipy import ndimage

    r = int(np.ceil(closing_mm / spacing))
    g = np.mgrid[-r : r + 1, -r : r + 1, -r : r + 1] * spacing
    ball = (g**2).sum(axis=0) <= closing_mm**2 * (1 + 1e-6)
    padded = np.pad(mask, r + 2)
    filled = ndimage.binary_fill_holes(ndimage.binary_closing(padded, structure=ball))
    return (padded & ndimage.binary_dilation(~filled))[(slice(r + 2, -(r + 2)),) * 3]


def _outer_full(mask, spacing=1.0):
    outer, _, lo = outer_voxels(mask, np.full(3, spacing))
    full = np.zeros(mask.shape, dtype=bool)
    idx = np.argwhere(outer) + lo
    full[tuple(idx.T)] = True
    return full


def test_marrow_behind_a_narrow_opening_is_not_outer_but_behind_a_wide_one_it_is():
    shape = (48, 48, 48)
    shell = _ball(shape, (24, 24, 24), 18) & ~_ball(shape, (24, 24, 24), 13)  # cortex 5 mm, marrow inside
    k, j, i = np.indices(shape)
    narrow = shell & ~((np.abs(i - 24) <= 1) & (np.abs(j - 24) <= 1) & (k > 30))  # a 3 mm hole to the marrow
    wide = shell & ~((np.abs(i - 24) <= 4) & (np.abs(j - 24) <= 4) & (k > 30))  # a 9 mm one
    marrow_wall = _ball(shape, (24, 24, 24), 14) & ~_ball(shape, (24, 24, 24), 13)
    for mask, opens in ((shell, False), (narrow, False), (wide, True)):
        outer = _outer_full(mask)
        assert np.array_equal(outer, _scipy_outer(mask))  # the same set as the plain definition
        assert bool((outer & marrow_wall & mask).any()) == opens


def test_outer_voxels_match_the_plain_definition_on_an_irregular_bone():
    rng = np.random.default_rng(3)
    from scipy import ndimage

    noise = ndimage.gaussian_filter(rng.normal(size=(40, 44, 36)), 2.5)
    mask = noise > 0.02
    mask[:3] = mask[-3:] = False
    assert np.array_equal(_outer_full(mask, 0.8), _scipy_outer(mask, 0.8))


def test_a_shell_of_the_whole_surface_covers_it_and_a_missing_cap_is_found():
    shape = (60, 60, 60)
    mask = _ball(shape, (30, 30, 30), 20)
    grid = _grid(shape)
    surface = extract_surface(mask, grid)
    cov = measure_coverage(mask, grid, surface)
    assert cov.outer_voxels > 4000 and cov.uncovered_share == 0.0
    pts, f = np.asarray(surface.points), faces_of(surface)
    capless = make_mesh(*compact(pts, f[pts[f].mean(axis=1)[:, 2] < 40.0]))  # the top (z > 40) gone
    cov = measure_coverage(mask, grid, capless, segmented=surface, wrap=surface)
    # the same by the plain definition and libigl's exact distances
    centres = np.argwhere(_scipy_outer(mask))[:, ::-1].astype(float)
    exact = ClosestPoints(capless).distance(centres)
    assert cov.uncovered_share == pytest.approx(np.mean(exact > 2.0), abs=1e-9)
    assert cov.far_share == pytest.approx(np.mean(exact > 4.0), abs=1e-9)
    assert 0.1 < cov.far_share < cov.uncovered_share
    top = cov.regions[0]
    assert top.centroid_mm[2] > 44 and top.where.startswith("top")
    # the wrap lay there (the whole sphere) and the shell does not: opened, not inside nor apart
    assert cov.kind_voxels["opened"] == cov.uncovered_voxels and top.kind == "opened"
    assert cov.patch is not None and np.asarray(cov.patch.points)[:, 2].min() > 38
    assert len(cov.uncovered_index) == cov.uncovered_voxels
    d = cov.as_dict()
    assert d["uncovered_share"] == round(cov.uncovered_share, 4) and d["uncovered_area_mm2"] > 0


def test_uncovered_marrow_walls_are_told_inside_the_bone():
    shape = (56, 56, 56)
    c = (28, 28, 28)
    k, j, i = np.indices(shape)
    bone = _ball(shape, c, 22) & ~_ball(shape, c, 15)
    bone &= ~((np.abs(i - 28) <= 5) & (np.abs(j - 28) <= 5) & (k > 35))  # an 11 mm opening on top
    grid = _grid(shape)
    outer_only = extract_surface(_ball(shape, c, 22), grid)  # a shell of the outer surface alone
    island = _ball(shape, (8, 8, 8), 4)  # and a piece apart, which it leaves out
    cov = measure_coverage(bone | island, grid, outer_only, wrap=outer_only)
    assert cov.uncovered_share > 0.1
    d = cov.as_dict()
    outer_island = _outer_full(island)
    assert cov.kind_voxels["outside"] == outer_island.sum()  # all of the island, and only it
    assert d["uncovered_inside_share"] > 0.9 * (d["uncovered_share"] - d["uncovered_outside_share"])
    advice = coverage_advice(d)
    assert advice is not None and "inside the bone" in advice and "close it with the brush" in advice
    assert "never reached" in advice and "pieces apart" in advice


def test_point_to_triangle_distances_are_libiglss():
    import igl

    rng = np.random.default_rng(7)
    a, b, c = rng.normal(size=(3, 3000, 3))
    p = rng.normal(size=(3000, 3)) * 2
    mine = point_triangle_squared(p, a, b, c)
    for n in range(0, 3000, 7):
        ref = igl.point_mesh_squared_distance(
            p[n : n + 1], np.stack([a[n], b[n], c[n]]), np.array([[0, 1, 2]])
        )
        assert mine[n] == pytest.approx(float(np.asarray(ref[0]).ravel()[0]), abs=1e-9)


def test_surface_distance_decides_each_threshold_exactly_and_is_never_short():
    mesh = pv.Sphere(radius=20, theta_resolution=120, phi_resolution=120).triangulate()
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(4000, 3))
    pts *= (rng.uniform(10, 30, size=4000) / np.linalg.norm(pts, axis=1))[:, None]
    exact = ClosestPoints(mesh).distance(pts)
    sd = SurfaceDistance(mesh)
    d = sd.distance(pts, exact_at=(2.0, 4.0))
    assert np.all(d >= exact - 1e-9) and np.all(d <= exact + sd.reach)
    assert np.array_equal(d > 2.0, exact > 2.0) and np.array_equal(d > 4.0, exact > 4.0)
    assert ((exact > 2.0) & (exact < 2.0 + sd.reach)).sum() > 20  # points the refinement had to decide
    assert np.allclose(sd.distance(pts), exact, atol=1e-9)


def test_a_coarse_mask_is_resampled_and_keeps_a_one_voxel_wing():
    assert fine_factors((3.0, 3.0, 3.0)) == (3, 3, 3) and fine_factors((0.86, 0.86, 3.0)) == (1, 1, 3)
    assert not is_coarse((0.75, 0.75, 1.25)) and is_coarse((0.75, 0.75, 1.3))
    shape = (20, 30, 30)
    mask = np.zeros(shape, dtype=bool)
    mask[4:16, 5:25, 14] = True  # a wing one 3 mm voxel thick
    mask[4:16, 5:9, 10:20] = True  # on a body
    grid = _grid(shape, 3.0)
    fine, fgrid = fine_mask(mask, grid)
    assert fgrid.spacing == (1.0, 1.0, 1.0)
    assert fine.sum() * 1.0 == pytest.approx(mask.sum() * 27.0, rel=0.15)  # the voxels' volume
    # the wing is still three fine voxels (3 mm) thick along x
    centre = fgrid.physical_to_index(grid.index_to_physical(np.array([[14.0, 20.0, 10.0]])))[0]
    row = fine[round(centre[2]), round(centre[1]), :]
    assert row.sum() == 3
    m = segmented_model(mask, grid)
    cov = measure_coverage(mask, grid, m)
    assert cov.far_share == 0.0 and cov.uncovered_share < 0.02  # M covers its voxels
    same, same_grid = fine_mask(mask, _grid(shape, 1.0))
    assert same is mask and same_grid.spacing == (1.0, 1.0, 1.0)


def test_the_words_say_how_much_and_what_to_do():
    good = {
        "uncovered_share": 0.012,
        "uncovered_share_beyond_4mm": 0.003,
        "uncovered_area_mm2": 130.0,
        "poor": False,
    }
    assert coverage_line(good).startswith("coverage: 98.8% of the bone's outer surface within 2 mm")
    assert coverage_advice(good) is None
    coarse = {
        "uncovered_share": 0.30,
        "uncovered_share_beyond_4mm": 0.2,
        "uncovered_area_mm2": 2600.0,
        "uncovered_outside_share": 0.30,
        "uncovered_outside_area_mm2": 2600.0,
        "ct_voxel_mm": [3.0, 3.0, 3.0],
        "regions": [{"where": "top", "kind": "outside", "area_mm2": 2000.0}],
        "poor": True,
    }
    advice = coverage_advice(coarse, drawn=True)
    assert "30%" in advice and "magenta" in advice and "most at the top" in advice
    assert "thinner reconstruction" in advice and "inside the bone" not in advice
