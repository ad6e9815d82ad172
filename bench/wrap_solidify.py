"""The baseline the surface filter's coverage is compared with: a plain wrap-and-solidify in VTK.

What 3D Slicer's Surface Wrap Solidify extension does with its defaults (outer surface, no cavity
carving, 6 iterations, remesh spacing = the segmentation's voxel), written here from its published
description with VTK's own filters:
1. the segmentation's closed surface as Slicer makes it: discrete flying edges on the label map,
   windowed-sinc smoothing (smoothing factor 0.5: pass band 10^-2, 20 iterations);
2. a sphere around it, shrunk onto it (vtkSmoothPolyDataFilter with the surface as its source:
   Laplacian steps constrained to the surface) and remeshed (vtkPolyDataToImageStencil on a grid of
   the segmentation's mean voxel size, vtkDiscreteMarchingCubes), 6 times;
3. a light windowed-sinc smoothing (factor 0.2), then a solidify: the wrap and a copy moved
   `thickness_mm` inwards along its normals (the wrap is closed, so it has no rims to join).
Only its coverage is measured (bench/bench_coverage.py), not its printability.
"""

from __future__ import annotations

import math

import numpy as np
import pyvista as pv
import vtk
from vtk.util import numpy_support

from acetadesk.imaging.volume import Volume
from acetadesk.surface.mesh import make_mesh
from acetadesk.surface.topology import faces_of


def segmentation_surface(mask: np.ndarray, reference: Volume, smoothing_factor: float = 0.5) -> pv.PolyData:
    """Slicer's closed surface of a label map: discrete flying edges, windowed sinc, in LPS mm."""
    kji = np.argwhere(mask)
    pad = 2
    lo = np.maximum(kji.min(axis=0) - pad, 0)
    hi = np.minimum(kji.max(axis=0) + 1 + pad, mask.shape)
    sub = np.zeros(tuple(hi - lo + 2), dtype=np.uint8)
    sub[1:-1, 1:-1, 1:-1] = mask[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    image = vtk.vtkImageData()
    image.SetDimensions(*sub.shape[::-1])
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(sub.ravel(), deep=True))
    contour = vtk.vtkDiscreteFlyingEdges3D()
    contour.SetInputData(image)
    contour.SetValue(0, 1)
    contour.ComputeNormalsOff()
    contour.Update()
    smooth = vtk.vtkWindowedSincPolyDataFilter()
    smooth.SetInputConnection(contour.GetOutputPort())
    smooth.SetNumberOfIterations(20)
    smooth.SetPassBand(10.0 ** (-4.0 * smoothing_factor))
    smooth.BoundarySmoothingOff()
    smooth.FeatureEdgeSmoothingOff()
    smooth.NonManifoldSmoothingOn()
    smooth.NormalizeCoordinatesOn()
    smooth.Update()
    surf = pv.wrap(smooth.GetOutput())
    ijk = np.asarray(surf.points) + (lo - 1)[::-1]
    return make_mesh(reference.index_to_physical(ijk), faces_of(surf.triangulate()))


def _shrink(surface: pv.PolyData, target: pv.PolyData) -> pv.PolyData:
    f = vtk.vtkSmoothPolyDataFilter()
    f.SetInputData(0, surface)
    f.SetInputData(1, target)
    f.Update()
    return pv.wrap(f.GetOutput())


def _remesh(surface: pv.PolyData, spacing_mm: float) -> pv.PolyData:
    b = surface.bounds
    spacing = (spacing_mm,) * 3
    dims = [math.ceil((b[2 * i + 1] - b[2 * i]) / spacing_mm) + 3 for i in range(3)]
    origin = (b[0] - spacing_mm, b[2] - spacing_mm, b[4] - spacing_mm)
    image = vtk.vtkImageData()
    image.SetOrigin(origin)
    image.SetSpacing(spacing)
    image.SetExtent(0, dims[0], 0, dims[1], 0, dims[2])
    image.AllocateScalars(vtk.VTK_UNSIGNED_CHAR, 1)
    image.GetPointData().GetScalars().Fill(1)
    stencil = vtk.vtkPolyDataToImageStencil()
    stencil.SetInputData(surface)
    stencil.SetOutputOrigin(origin)
    stencil.SetOutputSpacing(spacing)
    stencil.SetOutputWholeExtent(image.GetExtent())
    stencil.Update()
    cut = vtk.vtkImageStencil()
    cut.SetInputData(image)
    cut.SetStencilConnection(stencil.GetOutputPort())
    cut.ReverseStencilOff()
    cut.SetBackgroundValue(0)
    cut.Update()
    cubes = vtk.vtkDiscreteMarchingCubes()
    cubes.SetInputConnection(cut.GetOutputPort())
    cubes.SetValue(0, 1)
    cubes.Update()
    return pv.wrap(cubes.GetOutput())


def _smooth(surface: pv.PolyData, smoothing_factor: float) -> pv.PolyData:
    f = vtk.vtkWindowedSincPolyDataFilter()
    f.SetInputData(surface)
    f.SetNumberOfIterations(20)
    f.SetPassBand(10.0 ** (-4.0 * smoothing_factor))
    f.FeatureEdgeSmoothingOff()
    f.BoundarySmoothingOff()
    f.NonManifoldSmoothingOn()
    f.NormalizeCoordinatesOn()
    f.Update()
    return pv.wrap(f.GetOutput())


def wrap(surface: pv.PolyData, spacing_mm: float, iterations: int = 6) -> pv.PolyData:
    """The outer wrap of a closed surface: sphere, then shrink and remesh `iterations` times."""
    b = np.asarray(surface.bounds).reshape(3, 2)
    radius = 1.5 * float((b[:, 1] - b[:, 0]).max()) / 2
    sphere = vtk.vtkSphereSource()
    sphere.SetRadius(radius)
    sphere.SetCenter(*b.mean(axis=1))
    res = max(int(radius / 5), 10)
    sphere.SetPhiResolution(res)
    sphere.SetThetaResolution(res)
    sphere.Update()
    s = pv.wrap(sphere.GetOutput())
    for _ in range(iterations):
        s = _remesh(_shrink(s, surface), spacing_mm)
    return _smooth(s, 0.2)


def solidify(surface: pv.PolyData, thickness_mm: float) -> pv.PolyData:
    """The wrap and a copy `thickness_mm` inwards along its normals, faces reversed."""
    n = surface.compute_normals(point_normals=True, cell_normals=False, auto_orient_normals=True)
    pts = np.asarray(n.points)
    inner = pts - thickness_mm * np.asarray(n.point_data["Normals"])
    f = faces_of(n.triangulate())
    return make_mesh(np.vstack([pts, inner]), np.vstack([f, f[:, ::-1] + len(pts)]))


def wrap_solidify(mask: np.ndarray, reference: Volume, thickness_mm: float = 0.8) -> pv.PolyData:
    """The baseline shell of a segmentation: wrap at the mean voxel size, solidify to `thickness_mm`."""
    surface = segmentation_surface(mask, reference)
    spacing = float(np.mean(reference.spacing))
    return solidify(wrap(surface, spacing), thickness_mm)
