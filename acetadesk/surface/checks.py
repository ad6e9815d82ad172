"""Checks of a printable shell: watertight, manifold, consistently oriented, no self-intersections."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pyvista as pv
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from acetadesk.surface.mesh import faces_of, signed_volume


@dataclass
class ShellChecks:
    """What a printable, closed shell must satisfy, with the counts behind each verdict."""

    watertight: bool
    manifold: bool
    consistently_oriented: bool
    positive_volume: bool
    self_intersections: int
    boundary_edges: int
    nonmanifold_edges: int
    nonmanifold_vertices: int
    components: int
    volume_mm3: float

    @property
    def printable(self) -> bool:
        """True when every guarantee holds."""
        return (self.watertight and self.manifold and self.consistently_oriented
                and self.positive_volume and self.self_intersections == 0)

    def failures(self) -> list[str]:
        """Plain-language list of what fails."""
        out = []
        if not self.watertight:
            out.append(f"not watertight ({self.boundary_edges} open edges)")
        if not self.manifold:
            out.append(f"not manifold ({self.nonmanifold_edges} edges, "
                       f"{self.nonmanifold_vertices} vertices)")
        if not self.consistently_oriented:
            out.append("inconsistent face orientation")
        if not self.positive_volume:
            out.append("normals face inward (negative volume)")
        if self.self_intersections:
            out.append(f"{self.self_intersections} self-intersecting edges")
        return out

    def as_dict(self) -> dict:
        """Plain dict for reports."""
        d = asdict(self)
        d["printable"] = self.printable
        return d


def _face_edges(faces: np.ndarray) -> np.ndarray:
    """(3F, 2) directed edges of every face, slot by slot."""
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique undirected edges, how many faces use each, and the inverse index of every face edge."""
    e = _face_edges(faces)
    n = np.int64(faces.max()) + 1
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    ukey, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    uniq = np.stack([ukey // n, ukey % n], axis=1)
    return uniq, counts, inverse.ravel()


def boundary_edges(faces: np.ndarray) -> np.ndarray:
    """(B, 2) directed edges used by exactly one face (the rims of an open surface)."""
    _, counts, inverse = edge_counts(faces)
    return _face_edges(faces)[counts[inverse] == 1]


def _nonmanifold_vertices(faces: np.ndarray, n_points: int) -> int:
    """Vertices whose incident faces form more than one edge-connected fan."""
    nf = len(faces)
    corner = np.arange(3 * nf).reshape(nf, 3)  # corner id of (face, slot)
    # for every face edge (slot s -> s+1), the two corners at its ends
    ends = np.concatenate([corner[:, [0, 1]], corner[:, [1, 2]], corner[:, [2, 0]]])
    e = _face_edges(faces)
    key = np.sort(e, axis=1)
    n = np.int64(n_points)
    order = np.argsort(key[:, 0] * n + key[:, 1], kind="stable")
    ks, es, en = key[order], e[order], ends[order]
    same = np.all(ks[1:] == ks[:-1], axis=1)
    a, b = np.flatnonzero(same), np.flatnonzero(same) + 1
    # link the corners of the same vertex on the two faces sharing the edge
    va_a = np.where(es[a, 0] == ks[a, 0], en[a, 0], en[a, 1])
    va_b = np.where(es[b, 0] == ks[b, 0], en[b, 0], en[b, 1])
    vb_a = np.where(es[a, 0] == ks[a, 1], en[a, 0], en[a, 1])
    vb_b = np.where(es[b, 0] == ks[b, 1], en[b, 0], en[b, 1])
    rows = np.concatenate([va_a, vb_a])
    cols = np.concatenate([va_b, vb_b])
    n = 3 * nf
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    vertex_of_corner = faces.ravel()
    pairs = np.unique(vertex_of_corner.astype(np.int64) * (3 * nf) + labels)
    fans = np.bincount(pairs // (3 * nf), minlength=n_points)
    return int(np.count_nonzero(fans > 1))


def count_self_intersections(points: np.ndarray, faces: np.ndarray) -> int:
    """Edges that pass through a triangle they do not belong to (any such edge means an intersection).

    Two non-coplanar triangles intersect only if an edge of one crosses the other, so casting every
    edge as a short ray (embree, batched) finds every intersection.
    """
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    if len(faces) == 0:
        return 0
    uniq, _, _ = edge_counts(faces)
    pts = points - points.mean(axis=0)  # centred, so float32 keeps ~1e-5 mm precision
    a = pts[uniq[:, 0]]
    b = pts[uniq[:, 1]]
    d = b - a
    length = np.linalg.norm(d, axis=1)
    # stay clear of the end points by more than float32 rounding; shorter edges cannot be tested
    margin = np.maximum(1e-3 * length, 2e-4)
    ok = length > 3 * margin
    a, d, length, margin = a[ok], d[ok], length[ok], margin[ok]
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, pts[faces].astype(np.float32))
    fn = np.cross(pts[faces[:, 1]] - pts[faces[:, 0]], pts[faces[:, 2]] - pts[faces[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    edges = uniq[ok]
    dirs = d / length[:, None]
    start = a + margin[:, None] * dirs
    remaining = length - 2 * margin
    live = np.arange(len(edges))
    crossings = 0
    for _ in range(4):  # a contact or grazing hit can hide a crossing behind it: look past it
        if live.size == 0:
            break
        out = scene.run(start[live].astype(np.float32), dirs[live].astype(np.float32),
                        dists=remaining[live].astype(np.float32).copy(), query="INTERSECT", output=True)
        tri = np.asarray(out["primID"]).astype(np.int64)
        t = np.asarray(out["tfar"], dtype=np.float64)
        hit = tri >= 0
        live, tri, t = live[hit], tri[hit], t[hit]
        ftri = faces[tri]
        e = edges[live]
        touches = np.any((ftri == e[:, :1]) | (ftri == e[:, 1:]), axis=1)
        # a ray lying in the triangle's plane is a grazing contact, not a crossing
        grazing = np.abs(np.einsum("ij,ij->i", dirs[live], fn[tri])) < 1e-6
        real = ~touches & ~grazing
        crossings += int(np.count_nonzero(real))
        live, t = live[~real], t[~real]
        step = t + 1e-4
        start[live] += step[:, None] * dirs[live]
        remaining[live] -= step
        keep = remaining[live] > 0
        live = live[keep]
    return crossings


def check_shell(mesh: pv.PolyData, self_intersections: bool = True) -> ShellChecks:
    """Run every check on a closed shell mesh."""
    f = faces_of(mesh)
    pts = np.asarray(mesh.points, dtype=float)
    if len(f) == 0:
        return ShellChecks(False, False, False, False, 0, 0, 0, 0, 0, 0.0)
    _, counts, _ = edge_counts(f)
    n_boundary = int(np.count_nonzero(counts == 1))
    n_nonmanifold_e = int(np.count_nonzero(counts > 2))
    directed = _face_edges(f)
    _, dcounts = np.unique(directed[:, 0] * np.int64(len(pts)) + directed[:, 1], return_counts=True)
    oriented = bool(np.all(dcounts == 1))
    nm_vertices = _nonmanifold_vertices(f, len(pts))
    n_comp = count_components(f, len(pts))
    vol = signed_volume(pts, f)
    inter = count_self_intersections(pts, f) if self_intersections else 0
    return ShellChecks(
        watertight=n_boundary == 0 and n_nonmanifold_e == 0,
        manifold=n_nonmanifold_e == 0 and nm_vertices == 0,
        consistently_oriented=oriented,
        positive_volume=vol > 0,
        self_intersections=inter,
        boundary_edges=n_boundary,
        nonmanifold_edges=n_nonmanifold_e,
        nonmanifold_vertices=nm_vertices,
        components=n_comp,
        volume_mm3=abs(vol),
    )


def component_labels(faces: np.ndarray, n_points: int) -> np.ndarray:
    """Connected-component label of every vertex (vertices joined by face edges)."""
    e = _face_edges(faces)
    graph = coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n_points, n_points))
    _, labels = connected_components(graph, directed=False)
    return labels


def count_components(faces: np.ndarray, n_points: int) -> int:
    """Number of connected pieces that hold at least one face."""
    labels = component_labels(faces, n_points)
    return int(np.unique(labels[np.unique(faces)]).size)
