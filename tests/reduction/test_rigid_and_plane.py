"""Rigid motions and the symmetry plane's algebra."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.reduction import rigid
from acetadesk.reduction.mirror import Plane, plane_of


def test_motion_turns_about_its_centre_and_measures_back():
    r = rigid.rotation(np.radians(7.0) * np.array([0.0, 0.6, 0.8]))
    m = rigid.motion(r, (1.0, -2.0, 2.0), (10.0, 20.0, 30.0))
    assert rigid.apply(m, np.array([[10.0, 20.0, 30.0]]))[0] == pytest.approx([11.0, 18.0, 32.0])
    assert rigid.angle_deg(m) == pytest.approx(7.0)
    back = rigid.relative(m, m)
    assert rigid.displacement_mm(back, np.random.default_rng(0).normal(size=(50, 3)) * 40) < 1e-9
    noisy = m.copy()
    noisy[:3, :3] += 1e-3 * np.random.default_rng(1).normal(size=(3, 3))
    fixed = rigid.nearest_rigid(noisy)
    assert np.linalg.det(fixed[:3, :3]) == pytest.approx(1.0)
    assert rigid.angle_deg(rigid.relative(m, fixed)) < 0.2


def test_plane_reflection_is_an_involution_and_plane_of_recovers_it():
    n = np.array([0.98, 0.1, -0.17])
    n /= np.linalg.norm(n)
    plane = Plane(tuple(n), 12.5)
    s = plane.reflection()
    assert np.linalg.det(s[:3, :3]) == pytest.approx(-1.0)
    assert s @ s == pytest.approx(np.eye(4))
    on = 12.5 * n + np.cross(n, [0, 0, 1]) * 7
    assert rigid.apply(s, on[None])[0] == pytest.approx(on)
    # a reflection followed by a small turn about the normal (an asymmetric pelvis): same plane
    turn = rigid.motion(rigid.rotation(n * np.radians(3)), centre_mm=12.5 * n)
    found = plane_of(turn @ s)
    assert np.degrees(np.arccos(abs(np.dot(found.normal, n)))) < 0.01
    assert found.offset_mm == pytest.approx(12.5, abs=1e-6)
    assert found.tilt_deg() == pytest.approx(np.degrees(np.arccos(n[0])))
