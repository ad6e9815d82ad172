"""Mesh extraction, file formats and the shell checks."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from acetadesk.base.errors import MeshError, SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.surface.checks import check_shell
from acetadesk.surface.mesh import (
    extract_surface,
    faces_of,
    make_mesh,
    mesh_stats,
    points_inside,
    read_mesh,
    write_mesh,
)


def ball_volume(radius_mm: float, spacing=(0.5, 0.5, 0.8), direction=None) -> Volume:
    n = (np.ceil(2 * radius_mm / np.array(spacing)) + 4).astype(int)
    d = np.eye(3) if direction is None else direction
    origin = np.array([1.0, -2.0, 0.5]) - d @ (0.5 * (n - 1) * np.array(spacing))
    vol = Volume(np.zeros(n[::-1], np.int16), spacing, origin, d)
    kk, jj, ii = np.indices(vol.array.shape)
    p = vol.index_to_physical(np.stack([ii, jj, kk], -1).reshape(-1, 3)).reshape(*vol.array.shape, 3)
    vol.array[np.linalg.norm(p - np.array([1.0, -2.0, 0.5]), axis=-1) <= radius_mm] = 1
    return vol


@pytest.mark.parametrize("direction", [None, np.diag([-1.0, -1.0, 1.0]), np.diag([1.0, 1.0, -1.0])])
def test_extract_surface_is_in_patient_mm_outward_and_accurate(direction):
    vol = ball_volume(10.0, direction=direction)
    mesh = extract_surface(vol.array > 0, vol)
    stats = mesh_stats(mesh)
    centre = np.asarray(mesh.points).mean(axis=0)
    assert np.allclose(centre, [1.0, -2.0, 0.5], atol=0.1)  # in LPS mm, whatever the grid direction
    assert stats["volume_mm3"] == pytest.approx(4 / 3 * np.pi * 1000, rel=0.03)
    r = np.linalg.norm(np.asarray(mesh.points) - [1.0, -2.0, 0.5], axis=1)
    assert abs(r.mean() - 10.0) < 0.2
    checks = check_shell(mesh)
    assert checks.printable, checks.failures()


def test_extract_surface_closes_a_mask_touching_the_ct_border():
    vol = ball_volume(10.0)
    vol.array[:, :3, :] = 1  # bone up to the edge of the field of view
    checks = check_shell(extract_surface(vol.array > 0, vol))
    assert checks.watertight and checks.printable


def test_extract_surface_refuses_an_empty_mask():
    vol = ball_volume(5.0)
    with pytest.raises(SegmentationError, match="empty"):
        extract_surface(np.zeros(vol.array.shape, bool), vol)


def test_checks_find_holes_intersections_and_inverted_normals():
    sphere = pv.Icosphere(radius=10.0, nsub=4)
    assert check_shell(sphere).printable
    open_mesh = make_mesh(sphere.points, faces_of(sphere)[10:])
    c = check_shell(open_mesh)
    assert not c.watertight and c.boundary_edges > 0
    other = sphere.copy()
    other.points += [5.0, 0, 0]
    both = sphere.merge(other, merge_points=False)
    assert check_shell(both).self_intersections > 0
    inverted = make_mesh(sphere.points, faces_of(sphere)[:, ::-1])
    assert not check_shell(inverted).positive_volume


def test_checks_find_a_pinched_vertex():
    a = pv.Icosphere(radius=5.0, nsub=2)
    pa = np.asarray(a.points)
    top = int(np.argmax(pa[:, 2]))
    b_pts = pa * [1, 1, -1] + [0, 0, 2 * pa[top, 2]]  # mirror: touches a at its top vertex
    fb = faces_of(a)[:, ::-1] + len(pa)
    pts = np.vstack([pa, b_pts])
    faces = np.vstack([faces_of(a), fb])
    faces[faces == len(pa) + top] = top  # share the touching vertex
    c = check_shell(make_mesh(pts, faces))
    assert c.nonmanifold_vertices == 1 and not c.manifold


@pytest.mark.parametrize("suffix", [".stl", ".ply", ".obj", ".3mf", ".vtp"])
def test_mesh_formats_round_trip(tmp_path, suffix):
    sphere = pv.Icosphere(radius=12.0, nsub=3)
    path = write_mesh(sphere, tmp_path / f"m{suffix}")
    back = read_mesh(path)
    assert back.n_cells == sphere.n_cells
    assert mesh_stats(back)["volume_mm3"] == pytest.approx(mesh_stats(sphere)["volume_mm3"], rel=1e-4)


def test_read_mesh_errors_are_plain(tmp_path):
    with pytest.raises(MeshError, match="no mesh file"):
        read_mesh(tmp_path / "missing.stl")
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"solid nothing\nendsolid\n")
    with pytest.raises(MeshError):
        read_mesh(bad)


def test_points_inside():
    sphere = pv.Icosphere(radius=10.0, nsub=4)
    inside = points_inside(sphere, np.array([[0, 0, 0], [9.0, 0, 0], [11.0, 0, 0]]))
    assert inside.tolist() == [True, True, False]


@pytest.mark.parametrize("offset", [0, 2**31])  # packed-key sort, and the argsort for huge indices
def test_edge_counts_match_a_plain_unique(offset):
    from acetadesk.surface.topology import boundary_edges, edge_counts, face_edges

    s = pv.Icosphere(radius=5.0, nsub=3)
    f = faces_of(s)
    f = f[np.random.default_rng(1).random(len(f)) > 0.1] + offset  # holes: boundary edges too
    e = face_edges(f)
    n = np.int64(f.max()) + 1
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    ukey, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    uniq, got_counts, got_inverse = edge_counts(f)
    assert np.array_equal(uniq, np.stack([ukey // n, ukey % n], axis=1))
    assert np.array_equal(got_counts, counts) and np.array_equal(got_inverse, inverse.ravel())
    assert np.array_equal(boundary_edges(f), e[counts[inverse.ravel()] == 1])
    assert (counts == 1).any()
