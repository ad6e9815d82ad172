"""Surface meshes: extraction from a label map, file formats, statistics.

Meshes are `pyvista.PolyData` of triangles in patient coordinates (LPS, mm) throughout.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyvista as pv
from scipy import ndimage

from acetadesk.base.errors import MeshError, SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.surface.topology import compact, component_labels, face_volumes6, faces_of, signed_volume

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".3mf", ".vtp", ".vtk")


def make_mesh(points: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    """A triangle PolyData from (N, 3) points and (F, 3) faces."""
    regular: Any = np.asarray(faces, dtype=np.int64).reshape(-1, 3)  # pyvista's hint wants dtype[int]
    return pv.PolyData.from_regular_faces(np.asarray(points, dtype=float), regular)


def orient_outward(mesh: pv.PolyData) -> pv.PolyData:
    """Flip the winding of a closed mesh if its signed volume is negative."""
    f = faces_of(mesh)
    if len(f) and signed_volume(np.asarray(mesh.points), f) < 0:
        return make_mesh(np.asarray(mesh.points), f[:, ::-1])
    return mesh


SURFACE_SMOOTHING_PASSBAND = 0.05
"""Windowed-sinc pass band for the segmented surface (smaller is smoother; 0 switches it off)."""


def extract_surface(
    mask: np.ndarray,
    reference: Volume,
    smoothing_voxels: float = 0.6,
    passband: float = SURFACE_SMOOTHING_PASSBAND,
) -> pv.PolyData:
    """Closed surface of a label map (flying edges on the lightly blurred mask), in LPS mm.

    The blur (Gaussian, `smoothing_voxels` voxels) puts the surface at sub-voxel positions; a
    windowed-sinc smoothing (VTK, no shrinking) then removes the terraces that thick slices leave,
    as Slicer's closed-surface smoothing does.
    """
    if mask.shape != reference.array.shape:
        raise SegmentationError("the label map does not lie on the CT grid")
    kji = np.argwhere(mask)
    if kji.size == 0:
        raise SegmentationError("the segmentation is empty; threshold the CT first")
    pad = 3  # zeros all round, so a mask touching the CT's border still gives a closed surface
    lo = kji.min(axis=0)
    hi = kji.max(axis=0) + 1
    sub = np.zeros(tuple(hi - lo + 2 * pad), dtype=np.float32)
    sub[pad:-pad, pad:-pad, pad:-pad] = mask[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    lo = lo - pad
    if smoothing_voxels > 0:
        sub = ndimage.gaussian_filter(sub, smoothing_voxels, mode="constant")
    grid = pv.ImageData(dimensions=sub.shape[::-1], origin=tuple(float(v) for v in lo[::-1]))
    grid.point_data["m"] = sub.ravel(order="C")
    surf = grid.contour(
        [0.5], scalars="m", method="flying_edges", compute_normals=False, compute_scalars=False
    )
    if surf.n_points == 0:
        raise SegmentationError("the segmentation is too thin to make a surface; check the threshold")
    if passband > 0:
        surf = smooth_windowed_sinc(surf, passband)
    pts = reference.index_to_physical(np.asarray(surf.points))
    return orient_outward(make_mesh(pts, faces_of(surf)))


def smooth_windowed_sinc(mesh: pv.PolyData, passband: float, iterations: int = 20) -> pv.PolyData:
    """Windowed-sinc smoothing (Taubin's non-shrinking low-pass filter, as VTK implements it)."""
    import vtk

    f = vtk.vtkWindowedSincPolyDataFilter()
    f.SetInputData(mesh)
    f.SetNumberOfIterations(iterations)
    f.SetPassBand(passband)
    f.BoundarySmoothingOff()
    f.FeatureEdgeSmoothingOff()
    f.NonManifoldSmoothingOn()
    f.NormalizeCoordinatesOn()
    f.Update()
    return pv.wrap(f.GetOutput())


def mesh_stats(mesh: pv.PolyData) -> dict:
    """Vertex and face counts, area, enclosed volume and bounds of a mesh."""
    f = faces_of(mesh)
    pts = np.asarray(mesh.points)
    return {
        "vertices": int(mesh.n_points),
        "faces": len(f),
        "area_mm2": float(mesh.area) if len(f) else 0.0,
        "volume_mm3": abs(signed_volume(pts, f)) if len(f) else 0.0,
        "bounds_mm": [float(b) for b in mesh.bounds],
    }


def write_mesh(mesh: pv.PolyData, path: str | Path) -> Path:
    """Write STL (binary), OBJ, PLY, VTP or 3MF, chosen by the suffix; units are mm."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError(f"cannot write {path.name}: use one of {', '.join(MESH_SUFFIXES)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".3mf":
        to_trimesh(mesh).export(path)
    elif suffix == ".stl":  # trimesh writes the records with numpy: 0.55 s for 1.4 M triangles, VTK 1.0 s
        from trimesh.exchange.stl import export_stl

        path.write_bytes(export_stl(to_trimesh(mesh)))
    elif suffix == ".vtp":  # LZ4: 0.32 s for a 0.7 M-triangle surface, zlib 0.98 s (22 and 14 MB)
        mesh.save(path, compression="lz4")
    else:
        mesh.save(path)
    return path


def read_mesh(path: str | Path) -> pv.PolyData:
    """Read a triangle mesh (STL, OBJ, PLY, VTP, VTK or 3MF) in mm."""
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"no mesh file at {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".3mf":
            import trimesh

            tm: Any = trimesh.load(path, force="mesh")
            mesh = make_mesh(np.asarray(tm.vertices), np.asarray(tm.faces))
        else:
            data: Any = pv.read(path)
            if not isinstance(data, pv.PolyData):
                data = data.extract_surface()
            mesh = data.triangulate()
    except Exception as exc:  # a broken file: say which and what to do
        raise MeshError(f"cannot read {path.name} as a mesh ({exc}); export it again as STL") from exc
    if mesh.n_cells == 0:
        raise MeshError(f"{path.name} holds no triangles")
    return mesh.clean()


def to_trimesh(mesh: pv.PolyData):
    """The mesh as a `trimesh.Trimesh` (no processing, same vertex order)."""
    import trimesh

    return trimesh.Trimesh(np.asarray(mesh.points), faces_of(mesh), process=False)


def drop_tiny_components(mesh: pv.PolyData, min_volume_mm3: float) -> tuple[pv.PolyData, int]:
    """Remove closed pieces enclosing less than `min_volume_mm3` (marching-cubes specks)."""
    pts = np.asarray(mesh.points, dtype=float)
    f = faces_of(mesh)
    labels = component_labels(f, len(pts))
    face_label = labels[f[:, 0]]
    vol = np.bincount(face_label, weights=face_volumes6(pts, f) / 6.0, minlength=labels.max() + 1)
    keep_label = np.abs(vol) >= min_volume_mm3
    keep = keep_label[face_label]
    present = np.bincount(face_label, minlength=len(keep_label)) > 0
    dropped = int(np.count_nonzero(present & ~keep_label))
    if dropped == 0:
        return mesh, 0
    return make_mesh(*compact(pts, f[keep])), dropped


def with_normals(mesh: pv.PolyData) -> pv.PolyData:
    """The mesh with point normals, so that the 3D view shades it smoothly without computing them."""
    if "Normals" in mesh.point_data:
        return mesh
    return mesh.compute_normals(
        cell_normals=False, split_vertices=False, consistent_normals=False, auto_orient_normals=False
    )


def points_inside(mesh: pv.PolyData, points: np.ndarray) -> np.ndarray:
    """True for the points enclosed by a closed mesh (generalised winding number > 0.5, libigl)."""
    import igl

    v = np.ascontiguousarray(mesh.points, dtype=np.float64)
    f = np.ascontiguousarray(faces_of(mesh), dtype=np.int64)
    w = igl.fast_winding_number(v, f, np.ascontiguousarray(points, dtype=np.float64))
    return np.asarray(w).ravel() > 0.5
