"""Synthetic ground truth for validation: an asymmetric 0.8 mm cup shell, a leftover-support blob,
and a CT-like volume of a printed model.

The phantom's material value sits inside the PLA preset band (see `PLA_PRINT_BAND` in
`acetadesk.validation.pipeline`): the paper segmented its printed models at about -900 to -200 HU,
which is what a 0.8 mm PLA wall looks like after partial volume at 0.75 mm slices (bulk PLA reads
higher, around 0..+200 HU). The phantom models that apparent value directly (-550 HU, the band's
middle, so CT noise stays inside the band) and adds box partial volume at the wall's edges.
"""

from __future__ import annotations

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy

from acetadesk.imaging.volume import Volume
from acetadesk.validation.geometry import TriangleMesh

AIR_HU = -1000.0
PHANTOM_PLA_HU = -550.0


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    t = vertices[faces]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])  # area-weighted
    vn = np.zeros_like(vertices)
    for c in range(3):
        np.add.at(vn, faces[:, c], fn)
    return vn / np.linalg.norm(vn, axis=1, keepdims=True)


def cup_shell(
    radius_mm: float = 20.0,
    thickness_mm: float = 0.8,
    rings: int = 40,
    azimuths: int = 160,
    axes: tuple[float, float, float] = (1.0, 0.85, 0.75),
) -> TriangleMesh:
    """A closed shell shaped like an acetabular cup: a bumpy, stretched sphere cap with an uneven rim.

    The rim height varies with azimuth and the cap is stretched unequally along x, y, z, so the
    shape has distinct principal axes and no symmetry. Vertices: 2 * (1 + rings * azimuths).
    """
    s = np.arange(1, rings + 1) / rings
    phi = 2 * np.pi * np.arange(azimuths) / azimuths
    theta_max = np.radians(72 + 20 * np.cos(phi) + 9 * np.sin(2 * phi + 0.7))
    th = s[:, None] * theta_max[None, :]
    d = np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)], axis=-1)
    bumps = 0.04 * np.cos(3 * th) * np.sin(2 * phi + 1.0) + 0.03 * np.sin(5 * th + phi)
    ring_pts = (radius_mm * (1 + bumps))[..., None] * d * np.asarray(axes)
    outer = np.vstack([[0, 0, radius_mm * axes[2] * 1.0], ring_pts.reshape(-1, 3)])

    def vid(i: np.ndarray | int, j: np.ndarray) -> np.ndarray:  # ring i (1-based), azimuth j
        return 1 + (i - 1) * azimuths + (j % azimuths)

    j = np.arange(azimuths)
    fan = np.stack([np.zeros(azimuths, dtype=int), vid(1, j), vid(1, j + 1)], axis=1)
    grid_i, grid_j = np.meshgrid(np.arange(1, rings), j, indexing="ij")
    ii, jj = grid_i.ravel(), grid_j.ravel()
    a, b = vid(ii, jj), vid(ii, jj + 1)
    c, e = vid(ii + 1, jj), vid(ii + 1, jj + 1)
    quads = np.vstack([np.stack([a, c, e], 1), np.stack([a, e, b], 1)])
    outer_faces = np.vstack([fan, quads])

    n_out = len(outer)
    inner = outer - thickness_mm * _vertex_normals(outer, outer_faces)
    inner_faces = outer_faces[:, ::-1] + n_out
    o0, o1 = vid(rings, j), vid(rings, j + 1)
    i0, i1 = o0 + n_out, o1 + n_out
    rim = np.vstack([np.stack([o1, o0, i0], 1), np.stack([o1, i0, i1], 1)])
    mesh = TriangleMesh(np.vstack([outer, inner]), np.vstack([outer_faces, inner_faces, rim]))
    return mesh.oriented_outward()


def bone_phantom(segments: int = 96) -> TriangleMesh:
    """A solid, bone-like block with an acetabulum-like cavity and a ramus: input for the filter.

    Its planned shell is what `SurfaceFilter` makes of it, as for a patient.
    """
    import manifold3d as m3

    body = m3.Manifold.sphere(1.0, segments).scale((24.0, 19.0, 15.0))
    ramus = m3.Manifold.cylinder(30.0, 6.0, 4.5, segments // 2).rotate((0.0, 70.0, 20.0))
    cavity = m3.Manifold.sphere(11.0, segments).translate((3.0, 2.0, 17.0))
    out = ((body + ramus.translate((8.0, -4.0, -6.0))) - cavity).to_mesh()
    return TriangleMesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))


def icosphere(center: np.ndarray, radius_mm: float, subdivisions: int = 3) -> TriangleMesh:
    """A closed sphere mesh."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_mm)
    return TriangleMesh(np.asarray(s.vertices) + np.asarray(center), np.asarray(s.faces))


def union(a: TriangleMesh, b: TriangleMesh) -> TriangleMesh:
    """Boolean union of two closed meshes (manifold3d)."""
    import manifold3d as m3

    def to_manifold(t: TriangleMesh) -> m3.Manifold:
        return m3.Manifold(m3.Mesh(t.vertices.astype(np.float32), t.faces.astype(np.uint32)))

    out = (to_manifold(a) + to_manifold(b)).to_mesh()
    return TriangleMesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))


def outer_point(shell: TriangleMesh, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The shell vertex farthest along `direction` and the shell's outward normal there."""
    k = int(np.argmax(shell.vertices @ np.asarray(direction, dtype=float)))
    return shell.vertices[k].copy(), _vertex_normals(shell.vertices, shell.faces)[k]


def voxel_occupancy(
    mesh: TriangleMesh, spacing_mm: float, margin_mm: float = 3.0, supersample: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of each voxel inside the closed mesh, [k, j, i], and the grid origin (x, y, z)."""
    lo = mesh.vertices.min(axis=0) - margin_mm
    hi = mesh.vertices.max(axis=0) + margin_mm
    dims = np.ceil((hi - lo) / spacing_mm).astype(int) + 1
    fine = spacing_mm / supersample
    fdims = dims * supersample
    forigin = lo - spacing_mm / 2 + fine / 2  # fine voxel centres tile each coarse voxel
    stencil = vtk.vtkPolyDataToImageStencil()
    stencil.SetInputData(mesh.to_polydata())
    stencil.SetOutputOrigin(*forigin)
    stencil.SetOutputSpacing(fine, fine, fine)
    stencil.SetOutputWholeExtent(0, fdims[0] - 1, 0, fdims[1] - 1, 0, fdims[2] - 1)
    to_image = vtk.vtkImageStencilToImage()
    to_image.SetInputConnection(stencil.GetOutputPort())
    to_image.SetInsideValue(1)
    to_image.SetOutsideValue(0)
    to_image.SetOutputScalarTypeToUnsignedChar()
    to_image.Update()
    fine_arr = vtk_to_numpy(to_image.GetOutput().GetPointData().GetScalars())
    fine_arr = fine_arr.reshape(fdims[2], fdims[1], fdims[0])
    ss = supersample
    occ = fine_arr.reshape(dims[2], ss, dims[1], ss, dims[0], ss).mean(axis=(1, 3, 5))
    return occ.astype(np.float32), lo


def printed_ct(
    printed: TriangleMesh,
    spacing_mm: float = 0.4,
    material_hu: float = PHANTOM_PLA_HU,
    noise_hu: float = 25.0,
    seed: int = 0,
) -> Volume:
    """A CT-like volume of a printed model: material inside the mesh, air outside, noise on top."""
    occ, origin = voxel_occupancy(printed, spacing_mm)
    rng = np.random.default_rng(seed)
    hu = AIR_HU + occ * (material_hu - AIR_HU) + rng.normal(0.0, noise_hu, occ.shape)
    return Volume(
        np.round(hu).astype(np.int16),
        (spacing_mm,) * 3,
        tuple(origin),
        np.eye(3),
        source="synthetic printed-model CT",
    )
