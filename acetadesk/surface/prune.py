"""Prune: open the surface where it bridges gaps, so the fracture lines show.

After the last remesh, every vertex of S whose distance to M is G or more is deleted (the method's
step 5). A vertex over a gap lies only half the gap's width from M, so that rule alone opens gaps
wider than 2 G, and a threshold segmentation narrows every gap by up to a voxel (partial volume moves
both walls outwards). The method's intent is that S must not bridge a gap of G or more, so a vertex
is also deleted when it is at least G / 2 from M *and* the bone below it, along its inward normal, is
at least G deep: the surface then spans a gap at least G wide and G deep. Pits narrower than G are
never opened by this.

The rest is snapped onto M (its closest points), which puts the outer surface exactly on the bone;
faces left spanning a gap after the snap (an edge whose midpoint meets the same rule) are deleted
too, so a gap opens across its whole width, not just along its middle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyvista as pv

from acetadesk.base.errors import FilterError
from acetadesk.surface.mesh import make_mesh
from acetadesk.surface.queries import ClosestPoints, RayQueries
from acetadesk.surface.remesh import vertex_normals
from acetadesk.surface.topology import compact, face_normals, face_pieces, faces_of

MIN_PIECE_FACES = 30


@dataclass
class PruneStats:
    """What pruning removed."""

    vertices_in: int = 0
    vertices_pruned: int = 0
    bridging_faces: int = 0
    small_pieces: int = 0
    pits_closed: int = 0
    faces_out: int = 0
    mean_gap_before_snap_mm: float = 0.0


def drop_small_pieces(faces: np.ndarray, n_points: int, min_faces: int) -> tuple[np.ndarray, int]:
    """Remove edge-connected pieces of fewer than `min_faces` faces."""
    if len(faces) == 0:
        return faces, 0
    labels = face_pieces(faces)
    sizes = np.bincount(labels)
    keep = sizes[labels] >= min_faces
    return faces[keep], int(np.count_nonzero(sizes < min_faces))


def spans_gap(
    points: np.ndarray, normals: np.ndarray, dist: np.ndarray, rays: RayQueries, gap_mm: float
) -> np.ndarray:
    """The pruning rule: G or more from M, or G/2 from M over bone at least G deep along -normal."""
    far = dist >= gap_mm
    maybe = np.flatnonzero(~far & (dist >= 0.5 * gap_mm))
    if maybe.size:
        depth, _ = rays.first_hit(points[maybe], -normals[maybe], gap_mm)
        far[maybe[~np.isfinite(depth)]] = True
    return far


def _small_openings(
    points: np.ndarray, faces: np.ndarray, removed: np.ndarray, max_extent_mm: float
) -> np.ndarray:
    """Removed faces whose removed piece spans less than `max_extent_mm`: pits, not fracture lines."""
    idx = np.flatnonzero(removed)
    if idx.size == 0 or max_extent_mm <= 0:
        return np.zeros(len(faces), dtype=bool)
    labels = face_pieces(faces[idx])
    centres = points[faces[idx]].mean(axis=1)
    n = labels.max() + 1
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    np.minimum.at(lo, labels, centres)
    np.maximum.at(hi, labels, centres)
    small = np.linalg.norm(hi - lo, axis=1) < max_extent_mm
    out = np.zeros(len(faces), dtype=bool)
    out[idx[small[labels]]] = True
    return out


def prune_and_snap(
    surface: pv.PolyData,
    target: ClosestPoints,
    rays: RayQueries,
    gap_mm: float,
    resolution_mm: float,
    min_opening_mm: float = 3.0,
) -> tuple[pv.PolyData, PruneStats]:
    """Delete what spans a gap of G or more, snap the rest onto M, drop faces still spanning one.

    Openings smaller than `min_opening_mm` across are closed again: a pore or a noise pit in the
    cortex, not a fracture line (which runs for centimetres).
    """
    pts = np.asarray(surface.points, dtype=float)
    all_faces = faces_of(surface)
    stats = PruneStats(vertices_in=len(pts))
    dist, closest, _ = target.query(pts)
    stats.mean_gap_before_snap_mm = float(dist.mean())
    settled = float(np.median(dist))
    if settled > max(2.0 * gap_mm, 4.0 * resolution_mm):
        raise FilterError(
            f"the surface did not settle on the segmentation (half of it is still {settled:.1f} mm away). "
            "This happens when the segmentation holds more than one bone or large enclosed cavities "
            "(a whole pelvis, the spine, ribs): separate the hemipelvis first (side, scissors, crop, "
            "keep island), or raise the edge threshold E_T"
        )
    far = spans_gap(pts, vertex_normals(surface), dist, rays, gap_mm)
    stats.vertices_pruned = int(far.sum())
    removed = far[all_faces[:, 0]] | far[all_faces[:, 1]] | far[all_faces[:, 2]]
    snapped = closest
    # edge lengths after the snap, slot k running from corner k to corner k + 1 (column by column)
    squared = np.zeros((len(all_faces), 3))
    for c in range(3):
        x = snapped[:, c]
        x0, x1, x2 = x[all_faces[:, 0]], x[all_faces[:, 1]], x[all_faces[:, 2]]
        squared[:, 0] += (x1 - x0) ** 2
        squared[:, 1] += (x2 - x1) ** 2
        squared[:, 2] += (x0 - x2) ** 2
    suspect = np.argwhere((squared > (2 * resolution_mm) ** 2) & ~removed[:, None])
    if len(suspect):
        fa, slot = suspect[:, 0], suspect[:, 1]
        p = snapped[all_faces[fa]]
        rows = np.arange(len(fa))
        mid = 0.5 * (p[rows, slot] + p[rows, (slot + 1) % 3])
        fn = face_normals(snapped, all_faces[fa])
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
        bridging = np.zeros(len(all_faces), dtype=bool)
        bridging[fa[spans_gap(mid, fn, target.distance(mid), rays, gap_mm)]] = True
        stats.bridging_faces = int(np.count_nonzero(bridging & ~removed))
        removed |= bridging
    restored = _small_openings(pts, all_faces, removed, min_opening_mm)
    stats.pits_closed = int(np.count_nonzero(restored))
    faces = all_faces[~removed | restored]
    faces, stats.small_pieces = drop_small_pieces(faces, len(pts), MIN_PIECE_FACES)
    if len(faces) == 0:
        raise FilterError(
            f"no part of the surface lies within the gap distance G = {gap_mm:g} mm of the "
            "segmentation; raise G or check the segmentation"
        )
    stats.faces_out = len(faces)
    return make_mesh(*compact(snapped, faces)), stats
