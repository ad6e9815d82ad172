"""Remeshing by voxelisation: fill a closed surface on a grid, then run marching cubes on it.

This restores evenly spaced vertices after a shrink has bunched them (the method's remesh step).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
import vtk
from scipy import ndimage
from vtk.util import numpy_support

from acetadesk.errors import FilterError
from acetadesk.surface.mesh import faces_of, make_mesh, orient_outward

MAX_REMESH_VOXELS = 400_000_000


def voxelize(mesh: pv.PolyData, spacing_mm: float, margin_voxels: int = 3
             ) -> tuple[np.ndarray, np.ndarray]:
    """Inside of a closed surface on an axis-aligned grid: (mask [z, y, x] uint8, grid origin xyz)."""
    b = np.asarray(mesh.bounds, dtype=float).reshape(3, 2)
    origin = b[:, 0] - margin_voxels * spacing_mm
    dims = np.ceil((b[:, 1] - b[:, 0]) / spacing_mm).astype(int) + 2 * margin_voxels + 1
    if int(np.prod(dims)) > MAX_REMESH_VOXELS:
        raise FilterError(
            f"the model ({(b[:, 1] - b[:, 0]).round()} mm) needs {np.prod(dims) / 1e6:.0f} M voxels at "
            f"{spacing_mm} mm; crop the segmentation to one hemipelvis or raise the resolution")
    stencil = vtk.vtkPolyDataToImageStencil()
    stencil.SetInputData(mesh)
    stencil.SetOutputSpacing(spacing_mm, spacing_mm, spacing_mm)
    stencil.SetOutputOrigin(*origin)
    stencil.SetOutputWholeExtent(0, dims[0] - 1, 0, dims[1] - 1, 0, dims[2] - 1)
    stencil.SetTolerance(1e-6)
    to_image = vtk.vtkImageStencilToImage()
    to_image.SetInputConnection(stencil.GetOutputPort())
    to_image.SetInsideValue(1)
    to_image.SetOutsideValue(0)
    to_image.SetOutputScalarTypeToUnsignedChar()
    to_image.Update()
    arr = numpy_support.vtk_to_numpy(to_image.GetOutput().GetPointData().GetScalars())
    return arr.reshape(dims[::-1]), origin


def outer_solid(mask: np.ndarray) -> np.ndarray:
    """The largest piece of a voxel mask with its internal voids filled: one outer envelope."""
    labels, n = ndimage.label(mask)
    if n > 1:
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        mask = labels == int(sizes.argmax())
    return ndimage.binary_fill_holes(mask)


def contour_grid(field: np.ndarray, origin: np.ndarray, spacing_mm: float, level: float) -> pv.PolyData:
    """Iso-surface (flying edges) of a [z, y, x] scalar grid, in mm, normals outward."""
    grid = pv.ImageData(dimensions=field.shape[::-1], spacing=(spacing_mm,) * 3, origin=tuple(origin))
    grid.point_data["f"] = np.ascontiguousarray(field, dtype=np.float32).ravel(order="C")
    surf = grid.contour([level], scalars="f", method="flying_edges", compute_normals=False,
                        compute_scalars=False)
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
    vn = np.stack([np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(pts))
                   for c in range(3)], axis=1)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(norm > 0, norm, 1.0)
