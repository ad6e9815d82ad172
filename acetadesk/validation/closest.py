"""Exact point-to-surface queries for many points at once, on libigl's AABB tree.

Why libigl: VTK's locators answer one point per call (a Python loop over 80,000 vertices), VTK's
batched vtkImplicitPolyDataDistance takes about 5 s for 80,000 points here, and trimesh's proximity
loops over points in Python. libigl answers 80,000 exact queries in well under a second, and its
pseudo-normal sign (Baerentzen and Aanaes) is the robust inside/outside test for closed meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from acetadesk.validation.geometry import TriangleMesh


@dataclass
class ClosestPoints:
    """Per query point: the closest surface point, its distance and the face it lies on."""

    points: np.ndarray
    distances: np.ndarray
    faces: np.ndarray


class SurfaceLocator:
    """Answers exact closest-point queries on one triangle mesh; build once, query many times."""

    def __init__(self, mesh: TriangleMesh) -> None:
        self.mesh = mesh
        self._v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        self._f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self._tree = igl.AABB()
        self._tree.init(self._v, self._f)
        self.face_normals = mesh.face_normals()

    def query(self, points: np.ndarray) -> ClosestPoints:
        """The exact closest point on the surface for every row of `points` (N, 3)."""
        q = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        sq, face, closest = self._tree.squared_distance(self._v, self._f, q)
        return ClosestPoints(np.asarray(closest), np.sqrt(np.maximum(sq, 0.0)), np.asarray(face))

    def signed_distances(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (negative inside); meaningful only for a closed, outward-oriented mesh."""
        q = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        s, _, _, _ = igl.signed_distance(q, self._v, self._f, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
        return np.asarray(s)
