"""Projection into cavities: the spanning faces of S are subdivided and cast down onto M.

Choices where the paper is open:
- Subdivision is linear and adaptive (VTK's vtkAdaptiveSubdivisionFilter, edges split until none is
  longer than E_S), applied to the whole surface so the result stays crack-free. Loop subdivision
  would round and shrink the flat spanning faces away from the rest of S; there is nothing to smooth.
- "The nearest other projected point lies within D" is read as a neighbour-consistency test: a
  projected vertex is kept when at least one of its mesh neighbours was also projected and their
  projection lengths differ by at most D. With E_S = 5 mm the projected points are 2.5-5 mm apart, so
  a literal 3D distance below D = 2 mm could never hold; a ray that slipped into a fissure, in
  contrast, travels much further than all of its neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyvista as pv
import vtk

from acetadesk.surface.mesh import make_mesh
from acetadesk.surface.queries import ClosestPoints, RayQueries
from acetadesk.surface.remesh import vertex_normals
from acetadesk.surface.topology import edge_counts, faces_of


@dataclass
class ProjectionStats:
    """What the projection step did."""

    long_faces: int = 0
    candidates: int = 0
    hits: int = 0
    projected: int = 0
    rejected_isolated: int = 0
    max_depth_mm: float = 0.0


def face_edge_lengths(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) lengths of the edges of every face."""
    p = points[faces]
    return np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2)


def subdivide_long_edges(surface: pv.PolyData, max_edge_mm: float) -> pv.PolyData:
    """Split edges until none is longer than `max_edge_mm`; the original points keep their ids."""
    f = vtk.vtkAdaptiveSubdivisionFilter()
    f.SetInputData(surface)
    f.SetMaximumEdgeLength(max_edge_mm)
    f.SetMaximumTriangleArea(1e12)
    f.SetMaximumNumberOfPasses(64)
    f.Update()
    out = pv.wrap(f.GetOutput())
    return make_mesh(np.asarray(out.points), faces_of(out))


def project_into_cavities(
    surface: pv.PolyData,
    rays: RayQueries,
    edge_threshold_mm: float,
    subdivide_edge_mm: float,
    projection_min_mm: float,
    projection_max_mm: float,
    neighbour_distance_mm: float,
) -> tuple[pv.PolyData, ProjectionStats]:
    """Step 3 of the method: subdivide the faces with an edge over E_T and cast them onto M."""
    stats = ProjectionStats()
    pts0 = np.asarray(surface.points, dtype=float)
    f0 = faces_of(surface)
    long_faces = np.any(face_edge_lengths(pts0, f0) > edge_threshold_mm, axis=1)
    stats.long_faces = int(long_faces.sum())
    if not long_faces.any():
        return surface, stats
    sub = subdivide_long_edges(surface, subdivide_edge_mm)
    pts = np.asarray(sub.points, dtype=float).copy()
    n0 = len(pts0)
    candidate = np.zeros(len(pts), dtype=bool)
    candidate[np.unique(f0[long_faces])] = True
    if len(pts) > n0:  # new points that lie on a long face belong to S_sub
        on_long = ClosestPoints(make_mesh(pts0, f0[long_faces]))
        candidate[n0:] = on_long.distance(pts[n0:]) < 1e-6 * max(1.0, subdivide_edge_mm)
    idx = np.flatnonzero(candidate)
    stats.candidates = int(idx.size)
    inward = -vertex_normals(sub)
    depth, _ = rays.first_hit(pts[idx], inward[idx], projection_max_mm)
    valid_c = (depth > projection_min_mm) & (depth < projection_max_mm)
    stats.hits = int(valid_c.sum())
    lam = np.full(len(pts), np.nan)
    lam[idx[valid_c]] = depth[valid_c]
    # neighbour consistency: smallest projection-length difference to a projected neighbour
    edges, _, _ = edge_counts(faces_of(sub))
    a, b = edges[:, 0], edges[:, 1]
    both = np.isfinite(lam[a]) & np.isfinite(lam[b])
    diff = np.abs(lam[a[both]] - lam[b[both]])
    best = np.full(len(pts), np.inf)
    np.minimum.at(best, a[both], diff)
    np.minimum.at(best, b[both], diff)
    accept = np.isfinite(lam) & (best <= neighbour_distance_mm)
    stats.rejected_isolated = int(np.count_nonzero(np.isfinite(lam) & ~accept))
    stats.projected = int(accept.sum())
    if accept.any():
        stats.max_depth_mm = float(np.nanmax(lam[accept]))
        pts[accept] += lam[accept, None] * inward[accept]
    return make_mesh(pts, faces_of(sub)), stats
