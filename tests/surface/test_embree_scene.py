"""Embree through ctypes (`EmbreeTriangles`): its hits against libigl's, packets of every fill."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from acetadesk.surface.checks import count_self_intersections
from acetadesk.surface.embree_scene import EmbreeTriangles, packet_width
from acetadesk.surface.mesh import faces_of, make_mesh
from acetadesk.surface.queries import ClosestPoints, RayCaster


def sphere() -> pv.PolyData:
    return pv.Icosphere(radius=10.0, nsub=4)


def random_rays(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    origins = rng.uniform(-14, 14, (n, 3))
    d = rng.normal(size=(n, 3))
    return origins, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_packet_width_is_native():
    assert packet_width() in (4, 8, 16)


@pytest.mark.parametrize("n", [1, 7, 1003])  # one lane, a part packet, many packets and a tail
def test_hits_agree_with_libigl(n):
    mesh = sphere()
    o, d = random_rays(n, seed=n)
    o[0] = 0.0  # from the centre: at least one hit
    limit = np.full(n, 12.0)
    prim, dist = EmbreeTriangles(np.asarray(mesh.points, np.float32), faces_of(mesh)).intersect(o, d, limit)
    ref_dist, ref_prim = ClosestPoints(mesh).first_hit(o, d, limit)
    hit = ref_prim >= 0
    assert np.array_equal(prim >= 0, hit)
    assert np.abs(dist[hit] - ref_dist[hit]).max(initial=0) < 1e-4
    assert np.all(np.isinf(dist[~hit]))
    # a triangle edge can be hit twice; where the two differ, the point hit lies on both triangles
    same = prim[hit] == ref_prim[hit]
    assert same.mean() > 0.99


def test_occluded_is_the_intersect_verdict_and_respects_the_length():
    mesh = sphere()
    scene = EmbreeTriangles(np.asarray(mesh.points, np.float32), faces_of(mesh))
    o, d = random_rays(2000, seed=3)
    for length in (0.5, 3.0, 30.0):
        limit = np.full(len(o), length)
        prim, dist = scene.intersect(o, d, limit)
        assert np.array_equal(scene.occluded(o, d, limit), prim >= 0)
        assert np.all(dist[prim >= 0] <= length + 1e-5)
    assert scene.occluded(o[:0], d[:0], limit[:0]).shape == (0,)
    assert scene.intersect(o[:0], d[:0], limit[:0])[0].shape == (0,)


def test_many_small_scenes_and_batches_stay_in_bounds():
    """The packets of every fill, many times over (a read past the buffers crashed intermittently)."""
    mesh = sphere()
    pts, f = np.asarray(mesh.points, np.float32), faces_of(mesh)
    hits = 0
    for n in range(1, 200):
        o, d = random_rays(n, seed=n)
        hits += int(EmbreeTriangles(pts, f).occluded(o, d, np.full(n, 20.0)).sum())
    assert hits > 0


def test_ray_caster_finds_the_sphere_from_its_centre():
    dist, prim = RayCaster(sphere()).first_hit(np.zeros((50, 3)), random_rays(50)[1], 20.0)
    assert np.all(prim >= 0)
    assert np.allclose(dist, 10.0, atol=0.05)  # the icosphere's faces lie just inside the radius


def test_self_intersections_are_found_and_a_clean_mesh_has_none():
    a = sphere()
    pts, f = np.asarray(a.points), faces_of(a)
    assert count_self_intersections(pts, f) == 0
    both = make_mesh(np.vstack([pts, pts + np.array([5.0, 0, 0])]), np.vstack([f, f + len(pts)]))
    assert count_self_intersections(np.asarray(both.points), faces_of(both)) > 0


def test_batches_give_the_rays_of_one_cast(monkeypatch):
    import acetadesk.surface.embree_scene as embree_scene

    mesh = sphere()
    scene = EmbreeTriangles(np.asarray(mesh.points, np.float32), faces_of(mesh))
    o, d = random_rays(1003, seed=5)
    limit = np.full(len(o), 12.0)
    whole = scene.intersect(o, d, limit), scene.occluded(o, d, limit)
    monkeypatch.setattr(embree_scene, "BATCH_RAYS", 100)  # ten batches and a part batch
    (prim, dist), occ = scene.intersect(o, d, limit), scene.occluded(o, d, limit)
    assert np.array_equal(prim, whole[0][0]) and np.array_equal(dist, whole[0][1])
    assert np.array_equal(occ, whole[1]) and occ.any() and not occ.all()
