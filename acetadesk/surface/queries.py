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


class SurfaceDistance:
    """Distances to a fine, even mesh (a shell) from many points, cheap to build (0.1 s for 1.4 M faces
    where libigl's AABB tree takes 1.9 s): the nearest vertex (a k-d tree), refined where asked to
    the nearest of the triangles around the `REFINE_NEIGHBOURS` nearest vertices.

    The nearest vertex is never nearer than the surface and at most `reach` (the longest edge over
    sqrt 3: no point of a triangle is farther from all its corners) farther, so a distance can only
    be wrong on the near side of a threshold by `reach`; `distance(points, exact_at)` refines only
    the points within `reach` beyond one of the thresholds, so that `distance > t` is exact for each.
    """

    REFINE_NEIGHBOURS = 6

    def __init__(self, mesh: pv.PolyData) -> None:
        from scipy.spatial import cKDTree

        self.vertices = np.ascontiguousarray(mesh.points, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces_of(mesh), dtype=np.int64)
        # unbalanced, uncompacted: half the build time; queries barely slower for an even mesh
        self._tree = cKDTree(self.vertices, balanced_tree=False, compact_nodes=False)
        self.reach = self._longest_edge() / np.sqrt(3.0)

    def _longest_edge(self) -> float:
        if len(self.faces) == 0:
            return 0.0
        v = self.vertices.astype(np.float32)
        corners = [v[self.faces[:, c]] for c in range(3)]
        longest = 0.0
        for i, j in ((0, 1), (1, 2), (2, 0)):
            d = corners[i] - corners[j]
            longest = max(longest, float(np.einsum("ij,ij->i", d, d).max()))
        return float(np.sqrt(longest)) * (1 + 1e-5) + 1e-6  # float32 rounding

    def distance(self, points: np.ndarray, exact_at: tuple[float, ...] | None = None) -> np.ndarray:
        """Distance of every point to the mesh, to within `reach` and never below the true one; with
        `exact_at` (thresholds), exact for the points it takes to make `distance > t` exact for each
        t; without it, exact everywhere (the slow path)."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if len(pts) == 0 or len(self.faces) == 0:
            return np.full(len(pts), np.inf)
        d, _ = self._tree.query(pts, k=1, workers=-1)
        d = np.asarray(d, dtype=np.float64)
        if exact_at is None:
            sel = np.arange(len(d))
        else:
            doubt = np.zeros(len(d), dtype=bool)
            for t in exact_at:
                doubt |= (d > t) & (d - self.reach <= t)
            sel = np.flatnonzero(doubt)
        if sel.size:
            d[sel] = self._refined(pts[sel])
        return d

    def _refined(self, pts: np.ndarray) -> np.ndarray:
        k = min(self.REFINE_NEIGHBOURS, len(self.vertices))
        _, near = self._tree.query(pts, k=k, workers=-1)
        near = np.asarray(near).reshape(len(pts), k)
        # the triangles around those vertices, one (point, triangle) pair each: a vertex-to-face
        # table of only the faces that touch one of them (a whole table costs 0.3 s on a shell)
        wanted = np.zeros(len(self.vertices), dtype=bool)
        wanted[near.ravel()] = True
        faces = np.flatnonzero(wanted[self.faces].any(axis=1))
        corners = self.faces[faces].ravel()
        keep = wanted[corners]
        corners, around = corners[keep], np.repeat(faces, 3)[keep]
        order = np.argsort(corners, kind="stable")
        corners, around = corners[order], around[order]
        first = np.searchsorted(corners, np.arange(len(self.vertices) + 1))
        vert = near.ravel()
        start, count = first[vert], first[vert + 1] - first[vert]
        owner = np.repeat(np.repeat(np.arange(len(pts), dtype=np.int64), k), count)
        offset = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        tri = around[np.repeat(start, count) + offset]  # a triangle twice for a point is harmless
        v = self.vertices[self.faces[tri]]
        d = np.sqrt(point_triangle_squared(pts[owner], v[:, 0], v[:, 1], v[:, 2]))
        out = np.full(len(pts), np.inf)
        np.minimum.at(out, owner, d)
        return out


def point_triangle_squared(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared distance from each point p to the triangle (a, b, c) of its row (Ericson's regions)."""

    def dot(u: np.ndarray, w: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", u, w)

    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        q = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        cases = (
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), "bc"),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), "ac"),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), "ab"),
            ((d6 >= 0) & (d5 <= d6), "c"),
            ((d3 >= 0) & (d4 <= d3), "b"),
            ((d1 <= 0) & (d2 <= 0), "a"),
        )
        # applied from the last test of Ericson's order to the first, so that the first that holds wins
        for m, region in cases:
            if not m.any():
                continue
            if region == "a":
                q[m] = a[m]
            elif region == "b":
                q[m] = b[m]
            elif region == "c":
                q[m] = c[m]
            elif region == "ab":
                t = d1[m] / (d1[m] - d3[m])
                q[m] = a[m] + ab[m] * np.nan_to_num(t)[:, None]
            elif region == "ac":
                t = d2[m] / (d2[m] - d6[m])
                q[m] = a[m] + ac[m] * np.nan_to_num(t)[:, None]
            else:
                t = (d4[m] - d3[m]) / ((d4[m] - d3[m]) + (d5[m] - d6[m]))
                q[m] = b[m] + (c[m] - b[m]) * np.nan_to_num(t)[:, None]
    r = p - q
    return dot(r, r)
