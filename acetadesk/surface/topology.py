"""Triangle-mesh topology on plain numpy arrays: faces, edges, pieces, volume, compaction.

Every surface module builds on these; this module imports nothing of the project (and no VTK),
so it can sit under all of them without an import cycle.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components


def faces_of(mesh: Any) -> np.ndarray:
    """The (F, 3) triangle index array of a triangle `pyvista.PolyData`."""
    if mesh.n_cells == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if not mesh.is_all_triangles:
        mesh = mesh.triangulate()
    # the cell connectivity read directly (no legacy-format export), copied so that the caller owns it
    return np.array(mesh.regular_faces, dtype=np.int64)


def _columns(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return tuple(np.ascontiguousarray(points[:, i], dtype=float) for i in range(3))  # type: ignore[return-value]


def face_volumes6(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Six times the signed volume of the tetrahedron (origin, a, b, c) of every face.

    Coordinate by coordinate: four times faster than gathering (F, 3) rows and `np.cross`.
    """
    x, y, z = _columns(points)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    xa, ya, za, xb, yb, zb, xc, yc, zc = x[a], y[a], z[a], x[b], y[b], z[b], x[c], y[c], z[c]
    return xa * (yb * zc - zb * yc) + ya * (zb * xc - xb * zc) + za * (xb * yc - yb * xc)


def face_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) face normals (b - a) x (c - a), not normalised: their length is twice the area."""
    x, y, z = _columns(points)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    ux, uy, uz = x[b] - x[a], y[b] - y[a], z[b] - z[a]
    vx, vy, vz = x[c] - x[a], y[c] - y[a], z[c] - z[a]
    return np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=1)


def signed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a closed triangle mesh; positive when its normals face outward."""
    return float(face_volumes6(points, faces).sum() / 6.0)


def face_edges(faces: np.ndarray) -> np.ndarray:
    """(3F, 2) directed edges of every face, slot by slot."""
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def sorted_edge_keys(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The undirected key (min * n + max) of every face edge, sorted, and the face-edge slot of each.

    Ties keep slot order, as a stable argsort would. The slot is packed into the key's low bits
    when both fit in 63 bits, so that a plain sort (vectorised in numpy) does the work of the
    argsort: 0.035 s against 0.26 s for 2 M edges.
    """
    e = face_edges(faces)
    n = int(faces.max()) + 1 if len(faces) else 1
    key = np.minimum(e[:, 0], e[:, 1]).astype(np.int64) * n + np.maximum(e[:, 0], e[:, 1])
    slot_bits = max(1, (len(e) - 1).bit_length())
    if (n * n - 1).bit_length() + slot_bits <= 63:
        packed = np.sort((key << slot_bits) | np.arange(len(e), dtype=np.int64))
        return packed >> slot_bits, packed & ((1 << slot_bits) - 1)
    order = np.argsort(key, kind="stable")
    return key[order], order


def edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique undirected edges, how many faces use each, and the inverse index of every face edge."""
    n = np.int64(faces.max()) + 1
    ks, order = sorted_edge_keys(faces)
    new = np.r_[True, ks[1:] != ks[:-1]] if len(ks) else np.zeros(0, dtype=bool)
    starts = np.flatnonzero(new)
    counts = np.diff(np.r_[starts, len(ks)])
    inverse = np.empty(len(ks), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    ukey = ks[starts]
    return np.stack([ukey // n, ukey % n], axis=1), counts, inverse


def boundary_slots(faces: np.ndarray) -> np.ndarray:
    """Face-edge slots (indices into `face_edges`) of the edges used by exactly one face, ascending."""
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    ks, order = sorted_edge_keys(faces)
    differs = ks[1:] != ks[:-1]
    alone = np.r_[True, differs] & np.r_[differs, True]  # unlike both neighbours in sorted order
    return np.sort(order[alone])


def boundary_edges(faces: np.ndarray) -> np.ndarray:
    """(B, 2) directed edges used by exactly one face (the rims of an open surface)."""
    return face_edges(faces)[boundary_slots(faces)]


def component_labels(faces: np.ndarray, n_points: int) -> np.ndarray:
    """Connected-component label of every vertex (vertices joined by face edges)."""
    # a graph of faces and vertices, each face linked to its three corners: its rows are the faces
    # in order, so it is built without sorting (the vertex graph of the edges had to be sorted)
    # (float64 weights and 32-bit indices are what scipy's graph search works in: no conversion)
    nf = len(faces)
    index = np.int32 if 3 * nf + n_points < 2**31 else np.int64
    indptr = np.r_[np.arange(0, 3 * nf + 1, 3), np.full(n_points, 3 * nf)].astype(index)
    graph = csr_matrix(
        (np.ones(3 * nf), (faces.ravel() + nf).astype(index), indptr), shape=(nf + n_points, nf + n_points)
    )
    _, labels = connected_components(graph, directed=False)
    return labels[nf:]


def face_pieces(faces: np.ndarray) -> np.ndarray:
    """Edge-connected piece label of every face (faces joined when they share an edge)."""
    nf = len(faces)
    _, _, inverse = edge_counts(faces)
    graph = coo_matrix(
        (np.ones(3 * nf, dtype=np.int8), (np.tile(np.arange(nf), 3), inverse)),
        shape=(nf, int(inverse.max()) + 1),
    )
    _, labels = connected_components(graph @ graph.T, directed=False)
    return labels


def compact(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(points, faces) without the points no face uses, faces renumbered."""
    used = np.flatnonzero(np.bincount(faces.ravel(), minlength=len(points)))
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return points[used], remap[faces]
