"""Checks of a printable shell: watertight, manifold, consistently oriented, no self-intersections."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np
import pyvista as pv
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components

from acetadesk.surface.embree_scene import EmbreeTriangles
from acetadesk.surface.topology import edge_counts, face_edges, faces_of, signed_volume, sorted_edge_keys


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
        return (
            self.watertight
            and self.manifold
            and self.consistently_oriented
            and self.positive_volume
            and self.self_intersections == 0
        )

    def failures(self) -> list[str]:
        """Plain-language list of what fails."""
        out = []
        if not self.watertight:
            out.append(f"not watertight ({self.boundary_edges} open edges)")
        if not self.manifold:
            out.append(f"not manifold ({self.nonmanifold_edges} edges, {self.nonmanifold_vertices} vertices)")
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


def count_self_intersections(points: np.ndarray, faces: np.ndarray, edges: np.ndarray | None = None) -> int:
    """Edges that pass through a triangle they do not belong to (any such edge means an intersection).

    Two non-coplanar triangles intersect only if an edge of one crosses the other, so casting every
    edge as a short ray (embree, batched) finds every intersection.
    """
    if len(faces) == 0:
        return 0
    uniq = edge_counts(faces)[0] if edges is None else edges
    pts = points - points.mean(axis=0)  # centred, so float32 keeps ~1e-5 mm precision
    p32 = pts.astype(np.float32)  # what Embree works in: the rays are made in it too (half the memory)
    start = p32[uniq[:, 0]]
    dirs = p32[uniq[:, 1]] - start
    length = np.sqrt(np.einsum("ij,ij->i", dirs, dirs))
    # stay clear of the end points by more than float32 rounding; shorter edges cannot be tested
    margin = np.maximum(np.float32(1e-3) * length, np.float32(2e-4))
    ok = length > 3 * margin
    if not ok.all():
        start, dirs, length, margin, uniq = start[ok], dirs[ok], length[ok], margin[ok], uniq[ok]
    dirs /= length[:, None]  # the unit directions, in place
    start += margin[:, None] * dirs  # the rays' starts, in place
    remaining = length - 2 * margin
    del length, margin
    scene = EmbreeTriangles(p32, faces)
    # a cheap any-hit pass first: most edges touch nothing and need no closer look
    live = np.flatnonzero(scene.occluded(start, dirs, remaining))
    start, dirs, remaining, edges = start[live], dirs[live], remaining[live], uniq[live]
    crossings = 0
    for _ in range(4):  # a contact or grazing hit can hide a crossing behind it: look past it
        if len(start) == 0:
            break
        tri, t = scene.intersect(start, dirs, remaining)
        hit = tri >= 0
        start, dirs, remaining = start[hit], dirs[hit], remaining[hit]
        edges, tri, t = edges[hit], tri[hit], t[hit]
        ftri = faces[tri]
        touches = np.any((ftri == edges[:, :1]) | (ftri == edges[:, 1:]), axis=1)
        # a ray lying in the triangle's plane is a grazing contact, not a crossing
        fp = pts[ftri]
        fn = np.cross(fp[:, 1] - fp[:, 0], fp[:, 2] - fp[:, 0])
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
        grazing = np.abs(np.einsum("ij,ij->i", dirs.astype(np.float64), fn)) < 1e-6
        real = ~touches & ~grazing
        crossings += int(np.count_nonzero(real))
        step = (t + 1e-4).astype(np.float32)
        go = ~real & (remaining - step > 0)
        start = start[go] + step[go, None] * dirs[go]
        dirs, remaining, edges = dirs[go], remaining[go] - step[go], edges[go]
    return crossings


def check_shell(mesh: pv.PolyData, self_intersections: bool = True) -> ShellChecks:
    """Run every check on a closed shell mesh (one sort of the edges serves all but the rays)."""
    f = faces_of(mesh)
    pts = np.asarray(mesh.points, dtype=float)
    if len(f) == 0:
        return ShellChecks(False, False, False, False, 0, 0, 0, 0, 0, 0.0)
    nf = len(f)
    vol = signed_volume(pts, f)  # first: its temporaries are gone before the big arrays below
    if len(pts) < 2**31:  # 32-bit vertex numbers: half the memory of the edge arrays
        f = f.astype(np.int32)
    e = face_edges(f)
    ks, order = sorted_edge_keys(f)
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    run = np.diff(np.r_[starts, len(ks)])
    del ks
    with ThreadPoolExecutor(1) as pool:
        # the rays (embree, mostly off the GIL) run while the topology is counted (numpy)
        crossings = (
            pool.submit(count_self_intersections, pts, f, e[order[starts]]) if self_intersections else None
        )
        n_boundary = int(np.count_nonzero(run == 1))
        n_nonmanifold_e = int(np.count_nonzero(run > 2))
        pair = starts[run == 2]
        p, q = order[pair], order[pair + 1]  # the two face edges of every properly shared edge
        oriented = bool(np.all(e[p, 0] != e[q, 0])) and n_nonmanifold_e == 0
        if n_boundary == 0 and oriented:
            nm_vertices = _pinched_vertices_oriented(f, len(pts), p, q)
        else:
            nm_vertices = _nonmanifold_vertices_from_pairs(f, len(pts), p, q)
        n_comp = _face_components(nf, p % nf, q % nf)
        inter = crossings.result() if crossings is not None else 0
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


def _face_components(n_faces: int, fa: np.ndarray, fb: np.ndarray) -> int:
    """Number of edge-connected pieces, from the face pairs that share an edge."""
    graph = coo_matrix((np.ones(len(fa), dtype=np.int8), (fa, fb)), shape=(n_faces, n_faces))
    count, _ = connected_components(graph, directed=False)
    return int(count)


def _pinched_vertices_oriented(faces: np.ndarray, n_points: int, p: np.ndarray, q: np.ndarray) -> int:
    """Pinched vertices of a closed, consistently oriented mesh, by counting fans around each vertex.

    Around a vertex, "next corner" (across the twin of the edge leaving the vertex) is a permutation
    of its corners; each cycle is one fan. The cycles are the permutation graph's components (one
    pass of scipy's graph search); as many fans as used vertices means one fan each, the rule.
    """
    nf = len(faces)
    m = 3 * nf
    index: type[np.signedinteger] = np.int32 if m < 2**31 else np.int64  # scipy's graphs keep 32 bits
    twin: np.ndarray = np.empty(m, dtype=index)
    twin[p] = q
    twin[q] = p
    i: np.ndarray = np.arange(m, dtype=index)  # face-edge index: slot block i // nf, face i % nf
    nxt = np.empty(m, dtype=index)
    nxt[3 * (i % nf) + i // nf] = 3 * (twin % nf) + (twin // nf + 1) % 3
    del twin, i
    graph = csr_matrix((np.ones(m, dtype=np.int8), nxt, np.arange(m + 1, dtype=index)), shape=(m, m))
    n_fans, fan = connected_components(graph, directed=True, connection="weak")
    del graph, nxt
    corner_vertex = faces.ravel()
    used = np.count_nonzero(np.bincount(corner_vertex, minlength=n_points))
    if n_fans == used:
        return 0
    fans = np.bincount(np.unique(corner_vertex.astype(np.int64) * n_fans + fan) // n_fans, minlength=n_points)
    return int(np.count_nonzero(fans > 1))


def _nonmanifold_vertices_from_pairs(faces: np.ndarray, n_points: int, p: np.ndarray, q: np.ndarray) -> int:
    """Vertices whose corners form more than one fan, from the face-edge pairs sharing an edge.

    Face edge i (of the 3F, slot block i // F) runs from corner 3 (i % F) + i // F to the next
    corner of its face. Joining the corners of the same vertex across every shared edge and
    counting the groups per vertex finds pinched vertices.
    """
    nf = len(faces)
    slot_p, face_p = p // nf, p % nf
    slot_q, face_q = q // nf, q % nf
    start_p = 3 * face_p + slot_p
    end_p = 3 * face_p + (slot_p + 1) % 3
    start_q = 3 * face_q + slot_q
    end_q = 3 * face_q + (slot_q + 1) % 3
    flat = faces.ravel()
    same_dir = flat[start_p] == flat[start_q]
    rows = np.concatenate([start_p, end_p])
    cols = np.concatenate([np.where(same_dir, start_q, end_q), np.where(same_dir, end_q, start_q)])
    n = 3 * nf
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    groups = np.unique(flat.astype(np.int64) * n + labels)
    fans = np.bincount(groups // n, minlength=n_points)
    return int(np.count_nonzero(fans > 1))
