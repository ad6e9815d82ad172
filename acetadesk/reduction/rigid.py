"""4x4 rigid motions in patient LPS mm: build, apply, measure (angle, displacement over points)."""

from __future__ import annotations

import numpy as np


def rotation(rotvec: np.ndarray) -> np.ndarray:
    """The 3x3 rotation of a rotation vector (axis times angle in radians; Rodrigues)."""
    v = np.asarray(rotvec, dtype=float)
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * kx + (1.0 - np.cos(theta)) * kx @ kx


def motion(rot: np.ndarray, translation_mm=(0.0, 0.0, 0.0), centre_mm=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 matrix: rotate by `rot` about `centre_mm`, then translate by `translation_mm`."""
    m = np.eye(4)
    r = np.asarray(rot, dtype=float)
    c = np.asarray(centre_mm, dtype=float)
    m[:3, :3] = r
    m[:3, 3] = c - r @ c + np.asarray(translation_mm, dtype=float)
    return m


def apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 3) moved by the 4x4 matrix `m`."""
    p = np.asarray(points, dtype=float)
    return p @ m[:3, :3].T + m[:3, 3]


def apply_normals(m: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) turned by the linear part of `m` (rigid or a reflection)."""
    n = np.asarray(normals, dtype=float) @ m[:3, :3].T
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def angle_deg(m: np.ndarray) -> float:
    """Rotation angle of the rigid matrix `m`, degrees."""
    c = (np.trace(m[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def displacement_mm(m: np.ndarray, points: np.ndarray) -> float:
    """Mean distance the points move under `m` (the error measure 'over the bone of a piece')."""
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(apply(m, p) - p, axis=1).mean()) if len(p) else 0.0


def relative(m_a: np.ndarray, m_b: np.ndarray) -> np.ndarray:
    """The motion of b relative to a: inverse(a) @ b."""
    return np.linalg.inv(m_a) @ m_b


def nearest_rigid(m: np.ndarray) -> np.ndarray:
    """The rigid matrix closest to `m` (its linear part orthonormalised, determinant +1)."""
    u, _, vt = np.linalg.svd(m[:3, :3])
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = m[:3, 3]
    return out
