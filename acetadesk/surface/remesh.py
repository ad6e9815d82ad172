"""Remeshing by voxelisation: fill a closed surface on a grid, then run marching cubes on it.

This restores evenly spaced vertices after a shrink has bunched them (the method's remesh step).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from scipy import ndimage

from acetadesk.base.errors import FilterError
from acetadesk.surface.mesh import make_mesh
from acetadesk.surface.topology import face_normals, faces_of

MAX_REMESH_VOXELS = 400_000_000


def grid_of(bounds: np.ndarray, spacing_mm: float, margin_voxels: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(origin xyz, dims xyz) of the grid `voxelize` lays over bounds [[x0, x1], [y0, y1], [z0, z1]]."""
    b = np.asarray(bounds, dtype=float).reshape(3, 2)
    origin = b[:, 0] - margin_voxels * spacing_mm
    dims = np.ceil((b[:, 1] - b[:, 0]) / spacing_mm).astype(int) + 2 * margin_voxels + 1
    return origin, dims


def voxelize(mesh: pv.PolyData, spacing_mm: float, margin_voxels: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Inside of a closed surface on an axis-aligned grid: (mask [z, y, x] uint8, grid origin xyz).

    Scan conversion by parity: every grid row along +x is crossed by the triangles whose (y, z)
    shadow holds the row, all found at once (`row_crossings`); each crossing toggles inside and
    outside from the next voxel on. The work grows with the surface's area plus the grid's volume,
    never with the number of crossings along a row (ribs, spine).
    """
    b = np.asarray(mesh.bounds, dtype=float).reshape(3, 2)
    origin, dims = grid_of(b, spacing_mm, margin_voxels)
    if int(np.prod(dims)) > MAX_REMESH_VOXELS:
        raise FilterError(
            f"the model ({(b[:, 1] - b[:, 0]).round()} mm) needs {np.prod(dims) / 1e6:.0f} M voxels at "
            f"{spacing_mm} mm; crop the segmentation to one hemipelvis or raise the resolution"
        )
    nx, ny, nz = (int(v) for v in dims)
    row, x = row_crossings(np.asarray(mesh.points, dtype=float), faces_of(mesh), origin, spacing_mm, dims)
    # a row whose crossings do not pair up meets a hole in the surface: it toggles nothing
    odd = np.bincount(row, minlength=ny * nz) % 2 == 1
    keep = ~odd[row]
    row, x = row[keep], x[keep]
    i = np.clip(np.ceil((x - origin[0]) / spacing_mm).astype(np.int64), 0, nx)
    toggles = np.zeros((nz, ny, nx + 1), dtype=np.uint8)
    flat, counts = np.unique(row * (nx + 1) + i, return_counts=True)
    toggles.reshape(-1)[flat[counts % 2 == 1]] = 1
    inside = np.bitwise_xor.accumulate(toggles[:, :, :nx], axis=2)
    return inside, origin


SCAN_CHUNK = 2_000_000
"""Triangle-row candidates tested per numpy pass in `row_crossings` (bounds its memory)."""


def row_crossings(
    points: np.ndarray, faces: np.ndarray, origin: np.ndarray, spacing_mm: float, dims: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(row index k * ny + j, x) of every crossing of the grid rows along +x with the triangles.

    Row (j, k) runs at y = origin_y + j h, z = origin_z + k h. Whether it passes through a
    triangle's (y, z) shadow is decided by edge functions computed on each edge in one fixed
    vertex order, so the two triangles sharing an edge see the same value with opposite signs; a
    row exactly on an edge or a vertex is decided by a symbolic shift of the row (simulation of
    simplicity). Each row therefore meets a closed surface an even number of times, exactly.
    """
    h = float(spacing_mm)
    ny, nz = int(dims[1]), int(dims[2])
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    yz = points[:, 1:] - origin[1:]  # rows at j h, k h
    c0, c1, c2 = yz[faces[:, 0]], yz[faces[:, 1]], yz[faces[:, 2]]
    # widened by a hair: a row on the shadow's border is decided by the exact test, not by rounding
    # (np.minimum of the corners: reducing a length-3 axis with .min(axis=1) is several times slower)
    lo = np.ceil(np.minimum(np.minimum(c0, c1), c2) / h - 1e-7).astype(np.int64)
    hi = np.floor(np.maximum(np.maximum(c0, c1), c2) / h + 1e-7).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [ny - 1, nz - 1])
    nj = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    nk = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    count = nj * nk
    has = np.flatnonzero(count > 0)
    out_row, out_x = [], []
    bounds = np.cumsum(count[has])
    start = 0
    while start < len(has):
        base = int(bounds[start - 1]) if start else 0
        stop = int(np.searchsorted(bounds, base + SCAN_CHUNK, side="right"))
        stop = max(stop, start + 1)
        t = has[start:stop]
        c = count[t]
        ti = np.repeat(t, c)
        first = np.cumsum(c) - c
        off = np.arange(int(c.sum()), dtype=np.int64) - np.repeat(first, c)
        j = lo[ti, 0] + off % nj[ti]
        k = lo[ti, 1] + off // nj[ti]
        r, x = _crossings_of(points, faces, ti, j, k, origin, h)
        out_row.append(k[r] * ny + j[r])
        out_x.append(x)
        start = stop
    if not out_row:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    return np.concatenate(out_row), np.concatenate(out_x)


def _edge_function(
    points: np.ndarray, u: np.ndarray, v: np.ndarray, py: np.ndarray, pz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(value, side) of the (y, z)-projected edge u -> v at the points (py, pz); side is never 0.

    Computed on the edge ordered by vertex index, negated for the other direction; a point on the
    edge's line takes the side of a point shifted by (eps, eps^2). The value (twice the signed area
    of edge and point) weights the crossing's x.
    """
    swap = u > v
    a = np.where(swap, v, u)
    b = np.where(swap, u, v)
    ay, az = points[a, 1], points[a, 2]
    dy = points[b, 1] - ay
    dz = points[b, 2] - az
    e = dy * (pz - az) - dz * (py - ay)
    side = np.sign(e)
    zero = e == 0
    if zero.any():
        side[zero] = np.where(dz[zero] != 0, -np.sign(dz[zero]), np.sign(dy[zero]))
    return np.where(swap, -e, e), np.where(swap, -side, side)


def _crossings_of(
    points: np.ndarray,
    faces: np.ndarray,
    ti: np.ndarray,
    j: np.ndarray,
    k: np.ndarray,
    origin: np.ndarray,
    h: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Which candidates (triangle ti, row j, k) cross, and at which x."""
    py = origin[1] + j * h
    pz = origin[2] + k * h
    fa, fb, fc = faces[ti, 0], faces[ti, 1], faces[ti, 2]
    e_ab, s_ab = _edge_function(points, fa, fb, py, pz)
    e_bc, s_bc = _edge_function(points, fb, fc, py, pz)
    e_ca, s_ca = _edge_function(points, fc, fa, py, pz)
    hit = np.flatnonzero((s_ab == s_bc) & (s_bc == s_ca) & (s_ab != 0))
    wa, wb, wc = e_bc[hit], e_ca[hit], e_ab[hit]
    total = wa + wb + wc  # twice the projected area: not 0, or the three sides could not agree
    x = (wa * points[fa[hit], 0] + wb * points[fb[hit], 0] + wc * points[fc[hit], 0]) / total
    return hit, x


def label_pieces(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """6-connected pieces of a voxel mask: (labels, count), 0 outside the mask.

    cc3d (connected-components-3d) rather than `scipy.ndimage.label`: the same labelling, 1.7-4
    times faster on the remesh's grids, which makes it the largest single cost of the filter.
    """
    import cc3d

    labels, n = cc3d.connected_components(mask, connectivity=6, return_N=True)
    return labels, int(n)


def outer_solid(mask: np.ndarray) -> np.ndarray:
    """The largest piece of a voxel mask with its internal voids filled: one outer envelope."""
    mask = mask.astype(bool, copy=False)
    labels, n = label_pieces(mask)
    if n > 1:
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        mask = labels == int(sizes.argmax())
    del labels
    outside, _ = label_pieces(~mask)
    return outside != outside[0, 0, 0]  # the grid's margin is outside: everything else is filled


BLUR_TRUNCATE = 3.0
"""Gaussian kernel radius in sigmas: at the remesh's 0.7 voxels, 2 voxels each side (5 taps), whose
next tap would weigh 6e-5 of the sum: the iso-surface moves by less than 1e-4 voxel without it."""


def contour_grid(field: np.ndarray, origin: np.ndarray, spacing_mm: float, level: float) -> pv.PolyData:
    """Iso-surface (flying edges) of a [z, y, x] scalar grid, in mm, normals outward."""
    grid = pv.ImageData(dimensions=field.shape[::-1], spacing=(spacing_mm,) * 3, origin=tuple(origin))
    grid.point_data["f"] = np.ascontiguousarray(field, dtype=np.float32).ravel(order="C")
    surf = grid.contour(
        [level], scalars="f", method="flying_edges", compute_normals=False, compute_scalars=False
    )
    if surf.n_points == 0:
        return surf
    # VTK winds every triangle so that its normal points down the field, out of the region above
    # `level` (the inside): the surface faces outward without a volume check (tested)
    return make_mesh(np.asarray(surf.points), faces_of(surf))


def remesh(mesh: pv.PolyData, spacing_mm: float, smoothing_voxels: float = 0.7) -> pv.PolyData:
    """Evenly re-tessellate a closed surface at about `spacing_mm` (voxelise, blur, marching cubes)."""
    mask, origin = voxelize(mesh, spacing_mm)
    if not mask.any():
        raise FilterError("the surface has collapsed to nothing while filtering; check the segmentation")
    mask = outer_solid(mask)
    if smoothing_voxels > 0:  # read as bytes, written as float32: no float copy of the mask first
        field = ndimage.gaussian_filter(
            mask.view(np.uint8), smoothing_voxels, mode="constant", truncate=BLUR_TRUNCATE, output=np.float32
        )
    else:
        field = mask.astype(np.float32)
    out = contour_grid(field, origin, spacing_mm, 0.5)
    if out.n_points == 0:
        raise FilterError("remeshing produced no surface; the segmentation may be too thin")
    return out


def vertex_normals(mesh: pv.PolyData) -> np.ndarray:
    """Area-weighted unit vertex normals (outward for an outward-oriented mesh)."""
    pts = np.asarray(mesh.points, dtype=float)
    f = faces_of(mesh)
    fn = face_normals(pts, f)  # length = 2 * area
    idx = f.ravel()
    vn = np.stack(
        [np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(pts)) for c in range(3)], axis=1
    )
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(norm > 0, norm, 1.0)
