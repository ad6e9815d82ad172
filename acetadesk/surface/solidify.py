"""Solidify: turn the open outer surface into a closed shell of even thickness T, towards the bone.

An offset along vertex normals folds over itself wherever the bone is thinner than 2 T or curves
tighter than T, so the shell is built as a distance field instead and contoured once:
  f(x) = (x - v) . n_v          signed distance to the tangent plane of the nearest vertex v
  r(x) = (x - v) . b_v          for a rim vertex v: past the rim (b_v points out of the surface)
  shell = { x : -T <= f(x) <= 0 and r(x) <= 0 }
Marching cubes of max(f, -T - f, r) gives a closed, manifold, self-intersection-free surface whose
outer side lies on S (f = 0) and whose inner side lies T below it; where the bone is thinner than
2 T the two sides merge into solid wall instead of folding. Rims end square to the surface.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from scipy import ndimage
from scipy.spatial import cKDTree

from acetadesk.base.errors import FilterError
from acetadesk.base.progress import Task
from acetadesk.surface.mesh import drop_tiny_components
from acetadesk.surface.remesh import MAX_REMESH_VOXELS, contour_grid, vertex_normals
from acetadesk.surface.topology import boundary_slots, face_edges, face_normals, faces_of

MIN_PIECE_MM3 = 0.5  # closed specks smaller than this are marching-cubes noise, not bone
BLOCK = 2  # voxels per block edge when finding the narrow band around the surface


def rim_directions(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rim vertices of an open surface and, for each, the in-plane unit direction out of the surface."""
    slots = boundary_slots(faces)
    if len(slots) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    be = face_edges(faces)[slots]
    owner = slots % len(faces)  # the face whose edge it is: slot k of face_edges is face k mod F
    edge_vec = points[be[:, 1]] - points[be[:, 0]]
    out = np.cross(edge_vec, face_normals(points, faces[owner]))
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    acc = np.zeros_like(points)
    for c in range(3):
        acc[:, c] = np.bincount(be.ravel(), weights=np.repeat(out[:, c], 2), minlength=len(points))
    rim = np.unique(be)
    b = acc[rim]
    b /= np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    return rim, b


def solidify(
    surface: pv.PolyData, thickness_mm: float, voxel_mm: float, task: Task | None = None
) -> pv.PolyData:
    """A closed shell of thickness T under the open (or closed) outward-facing surface."""
    task = task or Task()
    pts = np.asarray(surface.points, dtype=float)
    faces = faces_of(surface)
    if len(faces) == 0:
        raise FilterError("nothing to solidify: the surface is empty")
    normals = vertex_normals(surface)
    rim, rim_dir = rim_directions(pts, faces)
    is_rim = np.full(len(pts), -1, dtype=np.int64)
    is_rim[rim] = np.arange(len(rim))

    h = float(voxel_mm)
    # the field must be exact at grid points next to either iso-level; deeper or farther ones only
    # need the right sign, which the default (+1, outside) gives
    reach = thickness_mm + 2.0 * h
    margin = reach + 2 * h
    lo = pts.min(axis=0) - margin
    dims = np.ceil((pts.max(axis=0) + margin - lo) / h).astype(int) + 1
    dims = ((dims + BLOCK - 1) // BLOCK) * BLOCK
    if int(np.prod(dims)) > MAX_REMESH_VOXELS:
        raise FilterError("the shell grid is too large; raise the resolution or crop the segmentation")
    # narrow band: blocks holding a vertex, grown by the reach
    nb = dims // BLOCK
    vb = np.floor((pts - lo) / (h * BLOCK)).astype(int)
    active = np.zeros(nb[::-1], dtype=bool)
    active[vb[:, 2], vb[:, 1], vb[:, 0]] = True
    grow = int(np.ceil(reach / (h * BLOCK)))
    active = ndimage.binary_dilation(active, iterations=grow)
    blocks = np.argwhere(active)  # (z, y, x) block indices
    task.report("solidify", 0.2)
    offs = np.stack(
        np.meshgrid(np.arange(BLOCK), np.arange(BLOCK), np.arange(BLOCK), indexing="ij"), axis=-1
    ).reshape(-1, 3)
    # the field is stored negated (inside positive, as contour_grid wants): far away it is -1
    field = np.full(tuple(dims[::-1]), -1.0, dtype=np.float32)
    flat_field = field.reshape(-1)
    stride = np.array([dims[1] * dims[0], dims[0], 1], dtype=np.int64)  # (z, y, x) -> flat index
    offs_flat = offs @ stride
    tree = cKDTree(pts)
    # keep the iso-surface off the grid points: vertices on neighbouring edges then never coincide
    tiny = 0.02 * h
    chunk = max(1, 2_000_000 // len(offs))
    for start in range(0, len(blocks), chunk):
        corner = blocks[start : start + chunk] * BLOCK
        x = (lo + (corner[:, None, ::-1] + offs[None, :, ::-1]) * h).reshape(-1, 3)
        dist, idx = tree.query(x, k=1, distance_upper_bound=reach, workers=-1)
        near = np.isfinite(dist)
        # flat grid indices of the points kept: block corner plus offset, no (N, 3) index rows
        flat = ((corner @ stride)[:, None] + offs_flat[None]).reshape(-1)[near]
        x, idx = x[near], idx[near]
        rel = x - pts[idx]
        f = np.einsum("ij,ij->i", rel, normals[idx])
        g = np.maximum(f, -thickness_mm - f)
        r_id = is_rim[idx]
        on_rim = r_id >= 0
        if on_rim.any():
            r = np.einsum("ij,ij->i", rel[on_rim], rim_dir[r_id[on_rim]])
            g[on_rim] = np.maximum(g[on_rim], r)
        close = np.abs(g) < tiny
        g[close] = np.where(g[close] < 0, -tiny, tiny)
        flat_field[flat] = -g
        task.report("solidify", 0.2 + 0.6 * min(1.0, (start + chunk) / len(blocks)))
    shell = contour_grid(field, lo, h, 0.0)
    del field
    if shell.n_points == 0:
        raise FilterError("solidify produced no shell; the surface may be smaller than the thickness")
    shell, _ = drop_tiny_components(shell, MIN_PIECE_MM3)
    return shell
