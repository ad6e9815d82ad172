"""The shell's cross-sections on the slices, and the reduced copy the 3D view shows."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from acetadesk.surface.sections import MeshSections
from acetadesk.surface.topology import faces_of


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


def test_display_copy_reduces_a_large_mesh_in_place():
    from acetadesk.tasks.filter_task import display_copy

    sphere = pv.Sphere(radius=20, theta_resolution=300, phi_resolution=300)
    small = display_copy(sphere, max_faces=20_000)
    assert small.n_cells < 30_000 and small.n_cells > 5_000
    assert np.allclose(small.bounds, sphere.bounds, atol=1.5)
    assert display_copy(small, max_faces=10**6) is small


def test_display_copy_keeps_the_two_sides_of_a_thin_shell_apart():
    """Reducing a 0.8 mm shell for display must not fuse its outer and inner side (a pitted look)."""
    from acetadesk.tasks.filter_task import display_copy

    outer = pv.Sphere(radius=20.0, theta_resolution=200, phi_resolution=200)
    inner = pv.Sphere(radius=19.2, theta_resolution=200, phi_resolution=200).flip_faces()
    shell = outer.append_polydata(inner).triangulate()
    small = display_copy(shell, max_faces=8_000)  # a grid cell of this budget is twice the wall
    assert small.n_cells <= 8_500
    r = np.linalg.norm(np.asarray(small.points), axis=1)
    assert np.all((np.abs(r - 20.0) < 0.25) | (np.abs(r - 19.2) < 0.25)), np.sort(r)[[0, -1]]
    assert np.count_nonzero(np.abs(r - 19.2) < 0.25) > 1000  # the inner side is still there


def test_model_arrays_hand_the_window_what_the_files_hold(tmp_path):
    from acetadesk.surface.mesh import read_mesh, write_mesh
    from acetadesk.tasks.filter_task import read_model_arrays, write_model_arrays

    shell = pv.Icosphere(radius=10.123456789, nsub=3).translate((100.1, -50.3, 700.7))
    surface = pv.Icosphere(radius=3.0, nsub=2)
    back = read_model_arrays(write_model_arrays(tmp_path / "m.npz", {"shell": shell, "surface": surface}))
    assert set(back) == {"shell", "surface"}
    assert np.array_equal(faces_of(back["shell"]), faces_of(shell))
    # the shell as its STL holds it (float32), the surface exactly
    from_stl = read_mesh(write_mesh(shell, tmp_path / "shell.stl"))
    ours, theirs = np.asarray(back["shell"].points), np.asarray(from_stl.points)
    assert np.array_equal(np.sort(ours, axis=0), np.sort(theirs, axis=0))
    assert not np.array_equal(np.asarray(back["shell"].points), np.asarray(shell.points))
    assert np.array_equal(np.asarray(back["surface"].points), np.asarray(surface.points))
