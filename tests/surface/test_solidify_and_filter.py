"""Solidify on simple surfaces, and the filter's refusals."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from acetadesk.base.errors import Cancelled, FilterError
from acetadesk.base.progress import CancelToken, Task
from acetadesk.surface.checks import check_shell
from acetadesk.surface.mesh import faces_of, make_mesh, mesh_stats
from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter
from acetadesk.surface.queries import RayCaster
from acetadesk.surface.remesh import vertex_normals
from acetadesk.surface.solidify import solidify
from acetadesk.surface.topology import boundary_edges


def open_cap(radius=20.0) -> pv.PolyData:
    """The upper half of a sphere, outward normals, open at its equator."""
    s = pv.Icosphere(radius=radius, nsub=5)
    f = faces_of(s)
    keep = np.asarray(s.points)[f].mean(axis=1)[:, 2] > 0
    return make_mesh(s.points, f[keep]).clean()


def inward_thickness(shell: pv.PolyData, outer: pv.PolyData, t_mm: float) -> np.ndarray:
    """Thickness along -normal from each outer vertex, to the shell's inner side."""
    pts = np.asarray(outer.points)
    n = vertex_normals(outer)
    rays = RayCaster(shell)
    depth, _ = rays.first_hit(pts - 0.05 * n, -n, 5 * t_mm)
    return depth + 0.05


def test_solidify_gives_an_even_closed_shell_towards_the_inside():
    cap = open_cap()
    shell = solidify(cap, 0.8, 0.25)
    checks = check_shell(shell)
    assert checks.printable, checks.failures()
    rim = np.unique(boundary_edges(faces_of(cap)))
    pts = np.asarray(cap.points)
    away = np.asarray(cap.points)[:, 2] > 3.0  # more than 3 mm from the rim
    t = inward_thickness(shell, make_mesh(pts, faces_of(cap)), 0.8)[away]
    assert np.median(np.abs(t - 0.8)) < 0.05
    assert np.mean(np.abs(t - 0.8) < 0.1) > 0.95
    # the outer side stays on the surface: the shell lies inside the sphere of radius 20
    r = np.linalg.norm(np.asarray(shell.points), axis=1)
    assert r.max() < 20.05 and np.percentile(r, 1) > 19.1
    assert len(rim) > 0


def test_solidify_fills_a_plate_thinner_than_twice_the_thickness():
    # a closed slab 1.0 mm thick: both faces' shells overlap, giving solid wall, not folds
    slab = pv.Box(bounds=(-10, 10, -10, 10, -0.5, 0.5)).triangulate().subdivide(4, "linear").clean()
    shell = solidify(slab, 0.8, 0.2)
    checks = check_shell(shell)
    assert checks.printable, checks.failures()
    assert mesh_stats(shell)["volume_mm3"] == pytest.approx(400.0, rel=0.05)


def test_filter_refuses_empty_and_bad_parameters():
    with pytest.raises(FilterError, match="empty"):
        SurfaceFilter().run(pv.PolyData())
    with pytest.raises(FilterError, match="resolution"):
        SurfaceFilter(FilterParameters(resolution_mm=2.0)).run(pv.Icosphere(radius=30))
    with pytest.raises(FilterError, match="E_S"):
        FilterParameters(subdivide_edge_mm=30.0).validate()
    for name in ("offset_mm", "projection_min_mm", "min_opening_mm", "thickness_mm", "gap_mm"):
        for bad in (float("nan"), float("inf")):
            with pytest.raises(FilterError, match=name):  # the window calls validate() directly
                FilterParameters(**{name: bad}).validate()
    with pytest.raises(FilterError, match=r"too small|thick"):
        SurfaceFilter().run(pv.Icosphere(radius=0.3))


def test_filter_can_be_cancelled_between_stages():
    token = CancelToken()
    seen = []

    def progress(stage: str, fraction: float) -> None:
        seen.append(stage)
        if stage == "envelope":
            token.cancel()

    with pytest.raises(Cancelled):
        SurfaceFilter(FilterParameters(resolution_mm=1.0)).run(
            pv.Icosphere(radius=30, nsub=4), Task(progress, token)
        )
    assert "prune" not in seen


def test_filter_on_a_sphere_gives_a_closed_shell_of_its_surface():
    ball = pv.Icosphere(radius=25.0, nsub=5)
    r = SurfaceFilter(FilterParameters(resolution_mm=1.0, working_resolution_mm=1.5)).run(ball)
    assert r.checks.printable
    assert set(r.intermediates) == {"envelope", "projected", "wrapped", "pruned"}
    assert set(r.timings_s) == {
        "prepare",
        "envelope",
        "projection",
        "shrinkwrap",
        "prune",
        "solidify",
        "checks",
    }
    radius = np.linalg.norm(np.asarray(r.surface.points), axis=1)
    assert abs(radius.mean() - 25.0) < 0.1  # snapped onto M
    vol = mesh_stats(r.shell)["volume_mm3"]
    assert vol == pytest.approx(4 / 3 * np.pi * (25.0**3 - 24.2**3), rel=0.05)


def test_a_wrap_that_does_not_settle_is_refused_with_what_to_do():
    from acetadesk.surface.pipeline import _check_settling

    p = FilterParameters()
    _check_settling(np.full(1000, 9.7), 1, p)  # too early to judge
    _check_settling(np.full(1000, 0.3), 4, p)  # settled: a hemipelvis
    with pytest.raises(FilterError, match="separate the hemipelvis"):
        _check_settling(np.r_[np.zeros(400), np.full(600, 9.7)], 2, p)  # the whole torso CT
