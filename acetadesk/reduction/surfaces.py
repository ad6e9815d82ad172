"""The surfaces the reduction registers: fragments and template on a coarse working grid.

Registration needs the bone's outer surface, not the threshold's every pore: masks are cropped to
their box, pooled to about `WORKING_SPACING_MM` (a block counts as bone when `POOL_SHARE` of it
is), closed cavities filled, and each fragment's surface taken from the filled union, so that where
two fragments touch neither shows a fracture surface there; the vertices that still face another
fragment (within `contact_mm`) are marked as contact and kept out of the fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyvista as pv
from scipy import ndimage
from scipy.spatial import cKDTree

from acetadesk.base.errors import ReductionError
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.surface.mesh import extract_surface, make_mesh
from acetadesk.surface.queries import ClosestPoints
from acetadesk.surface.topology import faces_of

WORKING_SPACING_MM = 1.5
POOL_SHARE = 0.35
"""A working voxel is bone when this share of its CT voxels is (thin iliac wing survives pooling)."""
PAD_MM = 6.0
FACING_MM = 15.0
"""A vertex whose normal meets another fragment this close lies on a fracture surface."""


def working_grid(masks: list[np.ndarray], volume: Volume, spacing_mm: float = WORKING_SPACING_MM):
    """The crop box (CT index slices) holding every mask, and the pooling factors per array axis."""
    boxes = []
    for m in masks:
        nz = [np.flatnonzero(m.any(axis=a)) for a in ((1, 2), (0, 2), (0, 1))]
        if any(len(n) == 0 for n in nz):
            continue
        boxes.append([(int(n[0]), int(n[-1]) + 1) for n in nz])
    if not boxes:
        raise ReductionError("the fragments and the template are empty; check the labels and the threshold")
    spacing_kji = np.asarray(volume.spacing[::-1], dtype=float)
    factors = tuple(max(1, round(spacing_mm / s)) for s in spacing_kji)
    box = []
    for axis in range(3):
        pad = int(np.ceil(PAD_MM / spacing_kji[axis]))
        lo = max(0, min(b[axis][0] for b in boxes) - pad)
        hi = min(volume.array.shape[axis], max(b[axis][1] for b in boxes) + pad)
        box.append(slice(lo, hi))
    return tuple(box), factors


def pool(mask: np.ndarray, box: tuple[slice, ...], factors: tuple[int, ...]) -> np.ndarray:
    """Share of bone (float32) of each block of `factors` voxels of `mask[box]`."""
    sub = mask[box]
    pad = [(0, (-n) % f) for n, f in zip(sub.shape, factors, strict=True)]
    arr = np.pad(sub.astype(np.float32), pad) if any(p[1] for p in pad) else sub.astype(np.float32)
    z, y, x = (n // f for n, f in zip(arr.shape, factors, strict=True))
    return arr.reshape(z, factors[0], y, factors[1], x, factors[2]).mean(axis=(1, 3, 5))


def coarse_volume(
    volume: Volume, box: tuple[slice, ...], factors: tuple[int, ...], array: np.ndarray
) -> Volume:
    """The working grid as a Volume: voxel [a, b, c] is the centre of its block of CT voxels."""
    lo_kji = np.array([s.start for s in box], dtype=float)
    f_kji = np.asarray(factors, dtype=float)
    centre_ijk = (lo_kji + (f_kji - 1) / 2.0)[::-1]
    origin = volume.index_to_physical(centre_ijk)
    sx, sy, sz = (float(s) * f for s, f in zip(volume.spacing, factors[::-1], strict=True))
    spacing = (sx, sy, sz)
    return Volume(array, spacing, tuple(origin), volume.direction.copy())


def filled(bone: np.ndarray) -> np.ndarray:
    """Bone with its closed cavities (marrow, pores) filled, after a one-voxel closing."""
    ball = ndimage.generate_binary_structure(3, 1)
    closed = ndimage.binary_closing(np.pad(bone, 2), ball)[2:-2, 2:-2, 2:-2] | bone
    return ndimage.binary_fill_holes(closed)


@dataclass
class Solid:
    """A fragment's signed depth map (mm, positive inside) on its working grid, placed by `matrix`:
    tells how deep points lie inside it, and the way out."""

    grid: Volume
    depth: np.ndarray
    gradient: np.ndarray
    """(3, z, y, x): the depth's gradient along the array axes k, j, i, per mm."""
    matrix: np.ndarray

    @classmethod
    def of(cls, mask: np.ndarray, grid: Volume) -> Solid:
        """The solid of a working-grid mask, in its CT position."""
        sp = np.asarray(grid.spacing[::-1], dtype=float)
        inside = ndimage.distance_transform_edt(np.pad(mask, 1), sampling=sp)[1:-1, 1:-1, 1:-1]
        half = 0.5 * float(sp.mean())
        # outside, only the sign matters (a point counts as inside beyond a positive tolerance)
        depth = np.where(mask, inside - half, -half).astype(np.float32)
        grad = np.stack(list(np.gradient(depth, *sp))).astype(np.float32)
        return cls(grid, depth, grad, np.eye(4))

    def placed(self, matrix: np.ndarray) -> Solid:
        """The same solid moved by `matrix`."""
        return Solid(self.grid, self.depth, self.gradient, np.asarray(matrix, dtype=float))

    def inside(self, points: np.ndarray, tolerance_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(which points lie deeper than the tolerance, their depth, the outward unit direction)."""
        local = rigid.apply(np.linalg.inv(self.matrix), points)
        kji = self.grid.physical_to_index(local)[:, ::-1]
        depth = ndimage.map_coordinates(self.depth, kji.T, order=1, mode="constant", cval=-1e3)
        hit = depth > tolerance_mm
        if not hit.any():
            return hit, depth[hit], np.zeros((0, 3))
        g_kji = np.stack([ndimage.map_coordinates(g, kji[hit].T, order=1) for g in self.gradient], axis=1)
        # gradient along array axes (k, j, i) to patient mm: through the grid's axis directions
        g_xyz = g_kji[:, ::-1] @ self.grid.direction.T
        out = -g_xyz @ self.matrix[:3, :3].T
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
        return hit, depth[hit], out


@dataclass
class Surface:
    """A closed working surface (LPS mm) with outward vertex normals and the vertices that may be fitted."""

    mesh: pv.PolyData
    normals: np.ndarray
    fit: np.ndarray
    """True for the vertices of the outer bone surface (not facing another fragment)."""
    solid: Solid | None = None

    @property
    def points(self) -> np.ndarray:
        """The vertices, (N, 3) mm."""
        return np.asarray(self.mesh.points, dtype=float)

    def moved(self, m: np.ndarray) -> Surface:
        """The surface moved by the 4x4 matrix `m` (a reflection turns the faces so they stay outward)."""
        pts = rigid.apply(m, self.points)
        f = faces_of(self.mesh)
        if np.linalg.det(m[:3, :3]) < 0:
            f = f[:, ::-1]
        solid = None if self.solid is None else self.solid.placed(m @ self.solid.matrix)
        return Surface(make_mesh(pts, f), rigid.apply_normals(m, self.normals), self.fit.copy(), solid)

    def sample(self, count: int, seed: int, fit_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Up to `count` vertices (and their normals), drawn without replacement by a fixed seed."""
        idx = np.flatnonzero(self.fit) if fit_only else np.arange(len(self.normals))
        if len(idx) > count:
            idx = np.sort(np.random.default_rng(seed).choice(idx, count, replace=False))
        return self.points[idx], self.normals[idx]


def surface_of(mask: np.ndarray, grid: Volume) -> Surface:
    """The closed, outward surface of a working-grid mask with vertex normals."""
    # the blur alone puts the surface at sub-voxel positions; the windowed-sinc pass that smooths
    # a CT's terraces (0.6 s a surface) changes nothing the fit can see at this spacing
    mesh = extract_surface(mask, grid.with_array(mask), smoothing_voxels=0.7, passband=0.0)
    with_n = mesh.compute_normals(
        cell_normals=False,
        point_normals=True,
        split_vertices=False,
        consistent_normals=False,
        auto_orient_normals=False,
    )
    normals = np.asarray(with_n.point_data["Normals"], dtype=float)
    return Surface(mesh, normals, np.ones(mesh.n_points, dtype=bool))


def fragment_surfaces(labels: np.ndarray, grid: Volume, contact_mm: float) -> dict[int, Surface]:
    """One surface per fragment label of a working-grid label array (0 = no bone).

    The union is filled first and the filled voxels go to their nearest fragment, so a fragment's
    surface is its share of the whole bone's outer surface plus its free fracture surfaces. Each
    fragment is worked on in its own box (reaching FACING_MM beyond it).
    """
    bone = labels > 0
    full = filled(bone)
    _, idx = ndimage.distance_transform_edt(~bone, return_indices=True)
    lab = np.where(full, labels[tuple(idx)], 0).astype(labels.dtype)
    del idx
    spacing_kji = np.asarray(grid.spacing[::-1])
    reach = np.ceil((FACING_MM + 2 * spacing_kji.max()) / spacing_kji).astype(int)
    out: dict[int, Surface] = {}
    present = [int(v) for v in np.unique(lab) if v > 0]
    for k in present:
        mine = lab == k
        nz = [np.flatnonzero(mine.any(axis=a)) for a in ((1, 2), (0, 2), (0, 1))]
        box = tuple(
            slice(max(0, int(n[0]) - r), min(size, int(n[-1]) + 1 + r))
            for n, r, size in zip(nz, reach, lab.shape, strict=True)
        )
        sub = sub_grid(grid, box, mine[box])
        surf = surface_of(sub.array, sub)
        surf.solid = Solid.of(sub.array, sub)
        others = full[box] & (lab[box] != k)
        if others.any():
            dist = ndimage.distance_transform_edt(~others, sampling=spacing_kji)
            kji = sub.physical_to_index(surf.points)[:, ::-1]
            d = ndimage.map_coordinates(dist, kji.T, order=1, mode="nearest")
            surf.fit = (d > contact_mm) & ~_facing(surf, others, sub)
        out[k] = surf
    return out


def sub_grid(grid: Volume, box: tuple[slice, ...], array: np.ndarray) -> Volume:
    """The part `box` (array index slices) of a grid, holding `array`."""
    lo_ijk = np.array([b.start for b in box][::-1], dtype=float)
    origin = grid.index_to_physical(lo_ijk)
    return Volume(
        array, grid.spacing, (float(origin[0]), float(origin[1]), float(origin[2])), grid.direction.copy()
    )


def _facing(surf: Surface, others: np.ndarray, grid: Volume) -> np.ndarray:
    """Vertices whose outward normal meets another fragment within FACING_MM: fracture surfaces
    across a gap (the outer bone surface faces away from the other fragments)."""
    step = 0.5 * min(grid.spacing)
    hit = np.zeros(len(surf.points), dtype=bool)
    for t in np.arange(step, FACING_MM + step / 2, step):
        kji = grid.physical_to_index(surf.points + t * surf.normals)[:, ::-1]
        hit |= ndimage.map_coordinates(others, kji.T, order=0, mode="constant", cval=0).astype(bool)
    return hit


class Target:
    """Nearest vertices (k-d tree) with their normals on a surface, optionally on part of its vertices.

    ICP pairs a point with the nearest vertex and fits to that vertex's tangent plane: at a vertex
    spacing of about 1.5 mm the plane stands in for the surface to well under a tenth of a
    millimetre, and a k-d tree answers a few thousand points in about a millisecond (libigl's exact
    closest points took ten). The reported residuals use the exact distance (`exact_distance`).
    """

    def __init__(self, points: np.ndarray, normals: np.ndarray, keep: np.ndarray | None = None) -> None:
        pts = np.asarray(points, dtype=float)
        nrm = np.asarray(normals, dtype=float)
        if keep is not None:
            pts, nrm = pts[keep], nrm[keep]
        if len(pts) < 12:
            raise ReductionError(
                "no part of the template is left for this fragment; check the fragment labels"
            )
        self.points, self.normals = pts, nrm
        self.tree = cKDTree(pts)

    @classmethod
    def of(cls, surface: Surface, keep: np.ndarray | None = None) -> Target:
        """The target of a surface's vertices (those where `keep` is True)."""
        return cls(surface.points, surface.normals, keep)

    def query(
        self, points: np.ndarray, within_mm: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance to the nearest vertex, that vertex, its normal) for every row of `points`;
        with `within_mm`, points farther than that get distance inf (and vertex 0): much faster."""
        d, i = self.tree.query(np.asarray(points, dtype=float), distance_upper_bound=within_mm)
        i = np.where(i < len(self.points), i, 0)
        return d, self.points[i], self.normals[i]


def exact_distance(mesh: pv.PolyData, points: np.ndarray) -> np.ndarray:
    """Exact distance from every point to the mesh (libigl closest points)."""
    return ClosestPoints(mesh).distance(points)
