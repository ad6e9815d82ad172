"""Prune: open the surface where it bridges gaps, so the fracture lines show.

After the last remesh, every vertex of S whose distance to M is G or more is deleted (the method's
step 5). The rest is then snapped onto M (its closest points), which puts the outer surface exactly on
the bone; faces left spanning a gap after the snap (an edge whose midpoint is G or more from M) are
deleted too, so a gap that is wider than 2 G opens along its whole width, not just along its middle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyvista as pv
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from acetadesk.errors import FilterError
from acetadesk.surface.checks import edge_counts
from acetadesk.surface.mesh import faces_of, make_mesh
from acetadesk.surface.queries import ClosestPoints

MIN_PIECE_FACES = 30


@dataclass
class PruneStats:
    """What pruning removed."""

    vertices_in: int = 0
    vertices_pruned: int = 0
    bridging_faces: int = 0
    small_pieces: int = 0
    faces_out: int = 0
    mean_gap_before_snap_mm: float = 0.0


def compact(points: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    """Drop the points no face uses."""
    used = np.unique(faces)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return make_mesh(points[used], remap[faces])


def drop_small_pieces(faces: np.ndarray, n_points: int, min_faces: int) -> tuple[np.ndarray, int]:
    """Remove edge-connected pieces of fewer than `min_faces` faces."""
    if len(faces) == 0:
        return faces, 0
    _, _, inverse = edge_counts(faces)
    nf = len(faces)
    face_of_edge = np.tile(np.arange(nf), 3)
    # faces sharing an edge: join them through the edge id
    graph = coo_matrix((np.ones(3 * nf, dtype=np.int8), (face_of_edge, inverse)),
                       shape=(nf, int(inverse.max()) + 1))
    adjacency = graph @ graph.T
    _, labels = connected_components(adjacency, directed=False)
    sizes = np.bincount(labels)
    keep = sizes[labels] >= min_faces
    return faces[keep], int(np.count_nonzero(sizes < min_faces))


def prune_and_snap(surface: pv.PolyData, target: ClosestPoints, gap_mm: float,
                   resolution_mm: float) -> tuple[pv.PolyData, PruneStats]:
    """Delete what lies G or more from M, snap the rest onto M, drop faces still spanning a gap."""
    pts = np.asarray(surface.points, dtype=float)
    faces = faces_of(surface)
    stats = PruneStats(vertices_in=len(pts))
    dist, closest, _ = target.query(pts)
    stats.mean_gap_before_snap_mm = float(dist.mean())
    far = dist >= gap_mm
    stats.vertices_pruned = int(far.sum())
    faces = faces[~np.any(far[faces], axis=1)]
    snapped = closest
    if len(faces):
        p = snapped[faces]
        lengths = np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2)
        suspect = np.argwhere(lengths > 2 * resolution_mm)
        if len(suspect):
            fa, slot = suspect[:, 0], suspect[:, 1]
            mid = 0.5 * (p[fa, slot] + p[fa, (slot + 1) % 3])
            bridging = np.zeros(len(faces), dtype=bool)
            bridging[fa[target.distance(mid) >= gap_mm]] = True
            stats.bridging_faces = int(bridging.sum())
            faces = faces[~bridging]
    faces, stats.small_pieces = drop_small_pieces(faces, len(pts), MIN_PIECE_FACES)
    if len(faces) == 0:
        raise FilterError(
            f"no part of the surface lies within the gap distance G = {gap_mm:g} mm of the "
            "segmentation; raise G or check the segmentation")
    stats.faces_out = len(faces)
    return compact(snapped, faces), stats
