"""The filter against the phantom's analytic ground truth (the sample case, run through `acetadesk demo`)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import pyvista as pv
from scipy.spatial import cKDTree

from acetadesk.sample.phantom import PhantomGeometry
from acetadesk.surface.mesh import faces_of, points_inside, read_mesh
from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter
from acetadesk.surface.queries import ClosestPoints, RayCaster
from acetadesk.surface.remesh import vertex_normals
from acetadesk.surface.topology import boundary_edges

GEO = PhantomGeometry()
pytestmark = pytest.mark.slow


def true_distance(points: np.ndarray, field=GEO.hemipelvis, h: float = 0.01) -> np.ndarray:
    """Unsigned distance to the true bone surface, to first order (|f| / |grad f|)."""
    f = field(points)
    grad = np.stack([(field(points + h * e) - field(points - h * e)) / (2 * h) for e in np.eye(3)], -1)
    return np.abs(f) / np.maximum(np.linalg.norm(grad, axis=1), 1e-6)


@pytest.fixture(scope="module")
def shell(demo_output) -> pv.PolyData:
    return read_mesh(demo_output / "shell.stl")


@pytest.fixture(scope="module")
def outer(demo_output) -> pv.PolyData:
    return pv.read(demo_output / "intermediates" / "surface.vtp")


@pytest.fixture(scope="module")
def report(demo_output) -> dict:
    return json.loads((demo_output / "report.json").read_text())


def test_report_holds_parameters_timings_statistics_checks_and_memory(report):
    f = report["filter"]
    assert f["parameters"] == FilterParameters().as_dict()
    assert set(f["timings_s"]) >= {"envelope", "projection", "shrinkwrap", "prune", "solidify"}
    assert f["checks"]["printable"] and f["checks"]["self_intersections"] == 0
    assert f["checks"]["watertight"] and f["checks"]["manifold"] and f["checks"]["positive_volume"]
    assert report["segmented_model"]["vertices"] > 0 and f["shell"]["vertices"] > 0
    assert report["peak_memory_mb"] > 0
    assert f["projection"]["projected"] > 0  # the cup needed the projection
    # the shell covers the phantom's outer bone surface (issue 19), said the same at the top level
    assert report["coverage"] == f["coverage"] and not report["coverage"]["poor"]
    assert 0 <= report["coverage"]["uncovered_share"] < 0.05 and report["coverage"]["outer_voxels"] > 10_000


def test_outer_surface_lies_on_the_true_cortical_surface(outer, shell):
    d = true_distance(np.asarray(outer.points))
    assert d.mean() < 0.5, f"mean {d.mean():.2f} mm"
    # the shell's own outer side (its vertices on the outer surface) too
    sp = np.asarray(shell.points)
    on_outer = ClosestPoints(outer).distance(sp) < 0.05
    assert on_outer.mean() > 0.3
    assert true_distance(sp[on_outer]).mean() < 0.5


def test_the_floor_of_the_cup_is_reached(shell):
    floor = GEO.cup_floor
    assert ClosestPoints(shell).distance(floor[None])[0] < 1.0


def test_without_projection_the_floor_is_not_reached(demo_output):
    """The projection step is what gets there: with it switched off the test above fails."""
    segmented = read_mesh(demo_output / "segmented.stl")
    params = FilterParameters(
        edge_threshold_mm=1e6,
        subdivide_edge_mm=5.0,
        resolution_mm=1.0,
        working_resolution_mm=1.5,
        shell_voxel_mm=0.5,
    )
    r = SurfaceFilter(params, keep_intermediates=False).run(segmented)
    assert r.projection.projected == 0
    assert ClosestPoints(r.shell).distance(GEO.cup_floor[None])[0] > 10.0


@pytest.mark.parametrize("gap", [g for g in GEO.gaps if g.width_mm >= 2.0], ids=lambda g: g.name)
def test_gaps_of_2_mm_or_more_stay_open(shell, gap):
    """No shell material on the gap's mid-plane where the bone's outer wall would be."""
    rng = np.random.default_rng(3)
    n = np.asarray(gap.normal)
    u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    r = np.sqrt(rng.random(60000)) * (gap.radius_mm - 1.5)
    th = rng.random(60000) * 2 * np.pi
    pts = np.asarray(gap.centre) + (r * np.cos(th))[:, None] * u + (r * np.sin(th))[:, None] * v
    depth = GEO.hemipelvis_intact(pts)
    band = pts[(depth < -0.1) & (depth > -1.2)]  # where an unbroken wall's shell would be
    assert len(band) > 500
    inside = points_inside(shell, band)
    assert inside.mean() < 0.002, f"{100 * inside.mean():.1f}% of the gap's mid-plane is bridged"


def test_the_one_mm_gap_is_narrower_than_G_and_may_be_bridged(shell):
    """Documents the limit: G = 1 mm cannot open a 1 mm gap (its CT width is even smaller)."""
    gap = GEO.gaps[0]
    assert gap.width_mm == 1.0 and gap.width_mm < 2 * FilterParameters().gap_mm


def test_femoral_head_and_sacrum_are_not_part_of_the_result(shell):
    pts = np.asarray(shell.points)
    hemi = GEO.hemipelvis_intact(pts)
    assert np.count_nonzero(GEO.femur(pts, hemi) < -0.3) == 0
    assert np.count_nonzero(GEO.sacrum(pts, hemi) < -0.3) == 0


def test_wall_thickness_is_T_away_from_the_rims(outer, shell):
    t_mm = FilterParameters().thickness_mm
    pts = np.asarray(outer.points)
    rim = pts[np.unique(boundary_edges(faces_of(outer)))]
    far_from_rim = cKDTree(rim).query(pts)[0] > 2.0
    # and where the bone itself is thicker than T (true depth below the surface)
    n = vertex_normals(outer)
    deep_enough = GEO.hemipelvis(pts - 1.2 * n) < -0.2
    sel = far_from_rim & deep_enough
    sample = np.flatnonzero(sel)[:: max(1, int(sel.sum() // 20000))]
    depth, _ = RayCaster(shell).first_hit(pts[sample] - 0.05 * n[sample], -n[sample], 3.0)
    t = depth + 0.05
    err = np.abs(t - t_mm)
    assert np.median(err) < 0.05
    assert np.mean(err < 0.1) > 0.95, f"only {100 * np.mean(err < 0.1):.1f}% within 0.1 mm"


def test_the_one_pass_truth_is_the_three_calls():
    """`phantom_with_truth` gives exactly the CT, the parts and the fragments of the separate calls."""
    from acetadesk.sample.phantom import (
        PhantomGeometry,
        PhantomSpec,
        contact_fractures,
        make_phantom,
        phantom_fragments,
        phantom_parts,
        phantom_with_truth,
    )

    spec = PhantomSpec(spacing=(2.0, 2.0, 2.0), geometry=PhantomGeometry(contacts=contact_fractures()))
    vol, parts, fragments = phantom_with_truth(spec)
    assert np.array_equal(vol.array, make_phantom(spec).array)
    assert np.array_equal(parts, phantom_parts(spec)) and set(np.unique(parts)) == {0, 1, 2, 3}
    assert np.array_equal(fragments, phantom_fragments(spec)) and set(np.unique(fragments)) == {0, 1, 2, 3}
