"""Cross-sections of a triangle mesh with a plane: the red shell contour of the verification view.

A viewer scrolls through slices, so `MeshSections` keeps, per plane normal, every triangle's
extent along it; a query then touches only the triangles that straddle the plane (a few
thousand of a million) and stays in the millisecond range.
"""

from __future__ import annotations

import numpy as np

from acetadesk.surface.topology import faces_of


class MeshSections:
    """Plane sections of one mesh, for planes of a few fixed normals."""

    def __init__(self, mesh) -> None:
        self.points = np.asarray(mesh.points, dtype=np.float64)
        self.faces = faces_of(mesh)
        self._extent: dict[tuple[float, float, float], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _along(self, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = tuple(np.round(normal, 9))
        if key not in self._extent:
            d = self.points @ normal
            fd = d[self.faces]
            self._extent[key] = (d, fd.min(axis=1), fd.max(axis=1))
        return self._extent[key]

    def prepare(self, normals) -> None:
        """Precompute the extents along these normals (call off the UI thread)."""
        for n in normals:
            self._along(_unit(n))

    def segments(self, origin_mm, normal) -> np.ndarray:
        """The section with the plane through `origin_mm` with `normal`: (N, 2, 3) segment ends, mm."""
        n = _unit(normal)
        d, lo, hi = self._along(n)
        c = float(np.asarray(origin_mm, dtype=float) @ n)
        hit = np.flatnonzero((lo <= c) & (hi >= c) & (lo < hi))
        if hit.size == 0:
            return np.zeros((0, 2, 3))
        tri = self.faces[hit]
        s = d[tri] - c  # signed distances of the three corners
        pts = self.points[tri]
        ends = []
        for a, b in ((0, 1), (1, 2), (2, 0)):
            sa, sb = s[:, a], s[:, b]
            crosses = (sa < 0) != (sb < 0)
            t = np.where(crosses, sa / np.where(crosses, sa - sb, 1.0), 0.0)
            p = pts[:, a] + t[:, None] * (pts[:, b] - pts[:, a])
            ends.append((crosses, p))
        out = []
        masks = np.stack([e[0] for e in ends], axis=1)
        two = masks.sum(axis=1) == 2  # a plane through a corner only touches: no segment
        for row_mask, (i, j) in (
            (masks[:, 0] & masks[:, 1], (0, 1)),
            (masks[:, 1] & masks[:, 2], (1, 2)),
            (masks[:, 0] & masks[:, 2], (0, 2)),
        ):
            sel = row_mask & two
            if sel.any():
                out.append(np.stack([ends[i][1][sel], ends[j][1][sel]], axis=1))
        return np.concatenate(out) if out else np.zeros((0, 2, 3))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)
