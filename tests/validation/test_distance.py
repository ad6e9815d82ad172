"""Point-to-surface distances, their sign, statistics, regions and the verdict."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from acetadesk.validation.closest import SurfaceLocator
from acetadesk.validation.distance import (
    deviation_regions,
    distance_statistics,
    printed_distances,
    verdict,
)
from acetadesk.validation.geometry import TriangleMesh

from .conftest import vtk_distances


@pytest.fixture(scope="module")
def sphere() -> TriangleMesh:
    return TriangleMesh.from_polydata(pv.Sphere(radius=10.0, theta_resolution=120, phi_resolution=60))


def test_distances_are_point_to_surface_not_point_to_point():
    # two big triangles: the query's nearest vertex is 10 mm away, the surface 1 mm
    square = TriangleMesh(
        np.array([[-10, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0]]), np.array([[0, 1, 2], [0, 2, 3]])
    )
    d = SurfaceLocator(square).query(np.array([[0.3, 0.2, 1.0], [0.0, 0.0, -2.5]])).distances
    np.testing.assert_allclose(d, [1.0, 2.5])


def test_signed_distances_match_the_sphere_and_vtk(sphere):
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    q = dirs * rng.uniform(7.0, 13.0, size=(2000, 1))
    d = printed_distances(q, SurfaceLocator(sphere), signed=True)
    r = np.linalg.norm(q, axis=1) - 10.0
    far = np.abs(r) > 0.05  # a faceted sphere differs from the ideal one by < 0.04 mm
    assert (np.sign(d[far]) == np.sign(r[far])).all()
    np.testing.assert_allclose(d, r, atol=0.04)
    np.testing.assert_allclose(np.abs(d), np.abs(vtk_distances(q, sphere)), atol=1e-9)


def test_unsigned_when_asked(sphere):
    d = printed_distances(np.array([[0, 0, 5.0], [0, 0, 15.0]]), SurfaceLocator(sphere), False)
    assert (d > 0).all()


def test_statistics_of_known_distances():
    d = np.array([-2.0, 0.5, -0.5, 0.25, 0.0, 1.5, 0.1, -0.1])
    areas = np.array([1, 1, 1, 1, 1, 1, 1, 13.0])  # the last vertex carries most of the area
    s = distance_statistics(d, areas, tolerance_mm=1.0, signed=True)
    a = np.abs(d)
    assert s.n == 8
    assert s.mad_mm == pytest.approx(a.mean())
    assert s.std_mm == pytest.approx(a.std())
    assert s.max_mm == 2.0
    assert s.p95_mm == pytest.approx(np.percentile(a, 95))
    assert s.mean_signed_mm == pytest.approx(d.mean())
    assert s.within_tolerance_vertices == pytest.approx(6 / 8)
    assert s.within_tolerance == pytest.approx(18 / 20)


def test_regions_say_where_and_which_way(truth):
    d = truth.distances
    regions = deviation_regions(truth.planned, d, 0.5, signed=True)
    assert regions, "the blob pushes the planned surface under it beyond 0.5 mm"
    top = regions[0]
    assert np.linalg.norm(np.array(top.centroid_mm) - truth.blob_centre) < 3.0
    assert top.kind.startswith("excess")
    assert top.max_abs_mm == pytest.approx(np.abs(d).max())
    assert "left" in top.where  # the blob sits at +x (patient left in LPS)
    stats = distance_statistics(d, truth.planned.vertex_areas(), 0.5, True)
    ok, text = verdict(stats, regions, 0.95)
    assert ok and "largest region beyond tolerance" in text and "mm LPS" in text
    bad, text = verdict(stats, regions, 0.9999)
    assert not bad and text.startswith("Failed")


def test_no_region_when_all_within(truth):
    assert deviation_regions(truth.planned, np.zeros(truth.planned.n_vertices), 1.0, True) == []
