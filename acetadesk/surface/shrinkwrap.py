"""Shrinkwrap: pull every vertex of the surface model S towards the segmented model M."""

from __future__ import annotations

import numpy as np
import pyvista as pv

from acetadesk.surface.mesh import make_mesh
from acetadesk.surface.queries import ClosestPoints, NearestVertices
from acetadesk.surface.topology import faces_of


def shrink(
    surface: pv.PolyData,
    target: ClosestPoints | NearestVertices,
    offset_mm: float,
    distances: list[np.ndarray] | None = None,
) -> pv.PolyData:
    """Move each vertex s to m - O * dir (m its closest point on M, dir the unit vector s -> m).

    That is s + (lambda - O) dir: the vertex stops at distance O from M. Vertices already on M
    (lambda = 0) stay where they are.
    """
    pts = np.asarray(surface.points, dtype=float)
    dist, closest, _ = target.query(pts)
    if distances is not None:  # the caller follows convergence
        distances.append(dist)
    if offset_mm == 0:
        return make_mesh(closest, faces_of(surface))
    safe = np.where(dist > 1e-9, dist, 1.0)
    direction = (closest - pts) / safe[:, None]
    moved = pts + (dist - offset_mm)[:, None] * direction
    moved[dist <= 1e-9] = pts[dist <= 1e-9]
    return make_mesh(moved, faces_of(surface))
