"""Exact point-to-surface queries of the validation, on the filter's libigl AABB tree.

Why libigl: VTK's locators answer one point per call (a Python loop over 80,000 vertices), VTK's
batched vtkImplicitPolyDataDistance takes about 5 s for 80,000 points here, and trimesh's proximity
loops over points in Python. libigl answers 80,000 exact queries in well under a second, and its
pseudo-normal sign (Baerentzen and Aanaes) is the robust inside/outside test for closed meshes.
The tree and its batched, multi-core query are `acetadesk.surface.queries.ClosestPoints`; this
module adds what the validation needs on a `TriangleMesh`: face normals and signed distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acetadesk.surface.queries import ClosestPoints
from acetadesk.validation.geometry import TriangleMesh


@dataclass
class SurfaceHits:
    """Per query point: the closest surface point, its distance and the face it lies on."""

    points: np.ndarray
    distances: np.ndarray
    faces: np.ndarray


class SurfaceLocator:
    """Answers exact closest-point queries on one triangle mesh; build once, query many times."""

    def __init__(self, mesh: TriangleMesh) -> None:
        self.mesh = mesh
        self._closest = ClosestPoints(vertices=mesh.vertices, faces=mesh.faces)
        self.face_normals = mesh.face_normals()

    def query(self, points: np.ndarray) -> SurfaceHits:
        """The exact closest point on the surface for every row of `points` (N, 3)."""
        distances, closest, faces = self._closest.query(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return SurfaceHits(closest, distances, faces)

    def signed_distances(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (negative inside); meaningful only for a closed, outward-oriented mesh."""
        import igl

        q = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        v, f = self._closest.vertices, self._closest.faces
        s, _, _, _ = igl.signed_distance(q, v, f, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
        return np.asarray(s)
