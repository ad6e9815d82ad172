"""Batched geometric queries on a triangle mesh: closest points and rays (libigl), rays in bulk (Embree).

All take (N, 3) arrays and answer in compiled code: nothing here loops over points in Python.
`NearestVertices` (a k-d tree of the vertices) answers queries from far away, where an exact search
for the closest triangle is slow.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Protocol

import numpy as np
import pyvista as pv

from acetadesk.surface.topology import faces_of

PARALLEL_QUERIES = 50_000
"""Closest-point batches at least this large are split over the cores."""


class ClosestPoints:
    """Closest points on a fixed mesh, for many query points at once (libigl's AABB tree)."""

    def __init__(self, mesh: pv.PolyData | None = None, *, vertices=None, faces=None) -> None:
        """On a PolyData, or on plain (vertices (N, 3), triangles (M, 3)) arrays."""
        import igl

        if mesh is not None:
            vertices, faces = mesh.points, faces_of(mesh)
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self._tree = igl.AABB()
        self._tree.init(self.vertices, self.faces)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance, closest point, face index) for every row of `points`."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if len(pts) == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        workers = min(os.cpu_count() or 1, 8)
        if len(pts) < PARALLEL_QUERIES or workers == 1:
            sq, face, closest = self._tree.squared_distance(self.vertices, self.faces, pts)
        else:  # libigl releases the GIL: one slice per core (680 k points: 0.72 s against 1.03 s whole)
            parts = np.array_split(pts, workers)
            with ThreadPoolExecutor(workers) as pool:
                res = list(pool.map(self._squared_distance, parts))
            sq = np.concatenate([np.asarray(r[0]).ravel() for r in res])
            face = np.concatenate([np.asarray(r[1]).ravel() for r in res])
            closest = np.concatenate([np.asarray(r[2]) for r in res])
        return np.sqrt(np.maximum(sq, 0.0)).ravel(), np.asarray(closest), np.asarray(face).ravel()

    def _squared_distance(self, pts: np.ndarray):
        return self._tree.squared_distance(self.vertices, self.faces, pts)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance from every row of `points` to the mesh."""
        return self.query(points)[0]

    def first_hit(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float | np.ndarray = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """(distance to the first hit or inf, triangle index or -1) along unit `directions`.

        The same AABB tree answers rays (libigl): for the filter's few thousand rays on M this
        saves building an Embree scene of M (0.3 s for a hemipelvis, and its memory); `RayCaster`
        remains the tool for millions of rays.
        """
        n = len(origins)
        if n == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        limit = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (n,))
        longest = float(limit.max())
        prim, t, _ = self._tree.intersect_ray_first(
            self.vertices,
            self.faces,
            np.ascontiguousarray(origins, dtype=np.float64),
            np.ascontiguousarray(directions, dtype=np.float64),
            longest if np.isfinite(longest) else np.inf,
        )
        prim = np.asarray(prim, dtype=np.int64).ravel()
        t = np.asarray(t, dtype=np.float64).ravel()
        hit = (prim >= 0) & (t <= limit)
        return np.where(hit, t, np.inf), np.where(hit, prim, -1)


class RayQueries(Protocol):
    """What casts rays on M: `ClosestPoints` (libigl, few rays) or `RayCaster` (Embree, many)."""

    def first_hit(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float | np.ndarray = np.inf
    ) -> tuple[np.ndarray, np.ndarray]: ...


class NearestVertices:
    """Nearest vertex of a fixed mesh (scipy's k-d tree, all cores), for queries far from M.

    The envelope at offset O needs M's closest point only to within a fraction of O: the nearest
    vertex is within half an edge of it, where an exact closest-triangle search from far away
    visits many boxes. With `cell_mm`, one vertex per cell of that size is kept (a coarser, faster
    answer, to within the cell's half-diagonal), for the first shrinks from the start sphere.
    """

    def __init__(self, mesh: pv.PolyData, cell_mm: float = 0.0) -> None:
        from scipy.spatial import cKDTree

        vertices = np.ascontiguousarray(mesh.points, dtype=np.float64)
        if cell_mm > 0 and len(vertices):
            cells = np.floor((vertices - vertices.min(axis=0)) / cell_mm).astype(np.int64)
            span = cells.max(axis=0) + 1
            key = (cells[:, 2] * span[1] + cells[:, 1]) * span[0] + cells[:, 0]  # one number per cell
            _, first = np.unique(key, return_index=True)
            vertices = vertices[np.sort(first)]
        self.vertices = vertices
        self._tree = cKDTree(self.vertices)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance, nearest vertex, vertex index) for every row of `points`."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if len(pts) == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        dist, idx = self._tree.query(pts, k=1, workers=-1)
        return np.asarray(dist), self.vertices[idx], np.asarray(idx, dtype=np.int64)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from every row of `points` to the nearest vertex."""
        return self.query(points)[0]


class RayCaster:
    """First hits of many rays on a fixed mesh (Embree, in packets: `EmbreeTriangles`)."""

    def __init__(self, mesh: pv.PolyData) -> None:
        from acetadesk.surface.embree_scene import EmbreeTriangles

        pts = np.asarray(mesh.points, dtype=np.float64)
        # Embree works in float32: shift to the mesh centre so large patient coordinates keep precision
        self._shift = pts.mean(axis=0) if len(pts) else np.zeros(3)
        self._scene = EmbreeTriangles((pts - self._shift).astype(np.float32), faces_of(mesh))

    def first_hit(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float | np.ndarray = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """(distance to the first hit or inf, triangle index or -1) along unit `directions`."""
        n = len(origins)
        if n == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        o = (np.asarray(origins, dtype=np.float64) - self._shift).astype(np.float32)
        d = np.asarray(directions, dtype=np.float32)
        tfar = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (n,))
        tfar = np.where(np.isfinite(tfar), tfar, 1e30).astype(np.float32)
        prim, dist = self._scene.intersect(o, d, tfar)
        return dist, prim
