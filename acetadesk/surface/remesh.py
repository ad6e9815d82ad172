"""Remeshing by voxelisation: fill a closed surface on a grid, then run marching cubes on it.

This restores evenly spaced vertices after a shrink has bunched them (the method's remesh step).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from scipy import ndimage

from acetadesk.errors import FilterError
from acetadesk.surface.mesh import faces_of, make_mesh, orient_outward
from acetadesk.surface.queries import RayCaster

MAX_REMESH_VOXELS = 400_000_000


def voxelize(mesh: pv.PolyData, spacing_mm: float, margin_voxels: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Inside of a closed surface on an axis-aligned grid: (mask [z, y, x] uint8, grid origin xyz).

    Scan-line parity: one ray per grid row along +x (Embree, batched), every crossing toggles
    inside/outside. Rows whose crossings do not pair up (a ray through an edge) are cast again a
    hair's breadth aside.
    """
    b = np.asarray(mesh.bounds, dtype=float).reshape(3, 2)
    origin = b[:, 0] - margin_voxels * spacing_mm
    dims = np.ceil((b[:, 1] - b[:, 0]) / spacing_mm).astype(int) + 2 * margin_voxels + 1
    if int(np.prod(dims)) > MAX_REMESH_VOXELS:
        raise FilterError(
            f"the model ({(b[:, 1] - b[:, 0]).round()} mm) needs {np.prod(dims) / 1e6:.0f} M voxels at "
            f"{spacing_mm} mm; crop the segmentation to one hemipelvis or raise the resolution"
        )
    rays = RayCaster(mesh)
    nx, ny, nz = dims
    kk, jj = np.meshgrid(np.arange(nz), np.arange(ny), indexing="ij")
    rows = np.stack([kk.ravel(), jj.ravel()], axis=1)
    toggles = np.zeros((nz, ny, nx + 1), dtype=np.uint8)
    pending = np.arange(len(rows))
    for attempt in range(3):
        jitter = np.array([0.0, 1.3e-3, 0.7e-3]) * spacing_mm * attempt
        start = np.empty((len(pending), 3))
        start[:, 0] = origin[0] - spacing_mm
        start[:, 1] = origin[1] + rows[pending, 1] * spacing_mm + jitter[1]
        start[:, 2] = origin[2] + rows[pending, 0] * spacing_mm + jitter[2]
        xs = _crossings(rays, start, spacing_mm * (nx + 1))
        counts = np.bincount(xs[0], minlength=len(pending))
        good = counts % 2 == 0
        keep = good[xs[0]]
        row_id, x = xs[0][keep], xs[1][keep]
        i = np.clip(np.ceil((x - origin[0]) / spacing_mm).astype(int), 0, nx)
        k, j = rows[pending[row_id], 0], rows[pending[row_id], 1]
        np.add.at(toggles, (k, j, i), 1)
        pending = pending[~good]
        if pending.size == 0:
            break
    np.bitwise_and(toggles, 1, out=toggles)
    inside = np.bitwise_xor.accumulate(toggles[:, :, :nx], axis=2)
    return inside, origin


def _crossings(rays: RayCaster, start: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """All (ray index, x) where rays from `start` along +x cross the mesh within `length`."""
    direction = np.tile([1.0, 0.0, 0.0], (len(start), 1))
    live = np.arange(len(start))
    pos = start[:, 0].copy()
    out_ray, out_x = [], []
    for _ in range(10000):
        if live.size == 0:
            break
        origins = start[live].copy()
        origins[:, 0] = pos[live]
        dist, _ = rays.first_hit(origins, direction[live], start[live, 0] + length - pos[live])
        hit = np.isfinite(dist)
        live = live[hit]
        x = pos[live] + dist[hit]
        out_ray.append(live)
        out_x.append(x)
        pos[live] = x + 1e-5
    return np.concatenate(out_ray), np.concatenate(out_x)


def outer_solid(mask: np.ndarray) -> np.ndarray:
    """The largest piece of a voxel mask with its internal voids filled: one outer envelope."""
    labels, n = ndimage.label(mask)
    if n > 1:
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        mask = labels == int(sizes.argmax())
    outside, _ = ndimage.label(~mask.astype(bool))
    return outside != outside[0, 0, 0]  # the grid's margin is outside: everything else is filled


def contour_grid(field: np.ndarray, origin: np.ndarray, spacing_mm: float, level: float) -> pv.PolyData:
    """Iso-surface (flying edges) of a [z, y, x] scalar grid, in mm, normals outward."""
    grid = pv.ImageData(dimensions=field.shape[::-1], spacing=(spacing_mm,) * 3, origin=tuple(origin))
    grid.point_data["f"] = np.ascontiguousarray(field, dtype=np.float32).ravel(order="C")
    surf = grid.contour(
        [level], scalars="f", method="flying_edges", compute_normals=False, compute_scalars=False
    )
    if surf.n_points == 0:
        return surf
    return orient_outward(make_mesh(np.asarray(surf.points), faces_of(surf)))


def remesh(mesh: pv.PolyData, spacing_mm: float, smoothing_voxels: float = 0.7) -> pv.PolyData:
    """Evenly re-tessellate a closed surface at about `spacing_mm` (voxelise, blur, marching cubes)."""
    mask, origin = voxelize(mesh, spacing_mm)
    if not mask.any():
        raise FilterError("the surface has collapsed to nothing while filtering; check the segmentation")
    mask = outer_solid(mask)
    field = mask.astype(np.float32)
    if smoothing_voxels > 0:
        field = ndimage.gaussian_filter(field, smoothing_voxels, mode="constant")
    out = contour_grid(field, origin, spacing_mm, 0.5)
    if out.n_points == 0:
        raise FilterError("remeshing produced no surface; the segmentation may be too thin")
    return out


def vertex_normals(mesh: pv.PolyData) -> np.ndarray:
    """Area-weighted unit vertex normals (outward for an outward-oriented mesh)."""
    pts = np.asarray(mesh.points, dtype=float)
    f = faces_of(mesh)
    fn = np.cross(pts[f[:, 1]] - pts[f[:, 0]], pts[f[:, 2]] - pts[f[:, 0]])  # length = 2 * area
    idx = f.ravel()
    vn = np.stack(
        [np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(pts)) for c in range(3)], axis=1
    )
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(norm > 0, norm, 1.0)
