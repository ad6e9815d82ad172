"""A plain triangle mesh (vertices, faces in LPS mm) with the few measures validation needs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyvista as pv
import scipy.sparse as sp

from acetadesk.base.errors import MeshError

MESH_SUFFIXES = (".stl", ".ply", ".obj", ".vtp", ".vtk")


def apply_matrix(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 3) through a 4x4 homogeneous matrix."""
    m = np.asarray(matrix, dtype=float)
    return np.asarray(points, dtype=float) @ m[:3, :3].T + m[:3, 3]


@dataclass
class TriangleMesh:
    """Vertices (V, 3) float and faces (F, 3) int; no other data."""

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)

    @classmethod
    def from_polydata(cls, mesh: pv.PolyData) -> TriangleMesh:
        """Triangulated, cleaned copy of a PyVista surface (merged duplicate STL vertices)."""
        if mesh.n_cells == 0:
            raise MeshError("The mesh has no faces; export the model again as a surface.")
        surf = mesh if isinstance(mesh, pv.PolyData) else mesh.extract_surface()
        surf = surf.triangulate().clean()
        faces = surf.faces.reshape(-1, 4)[:, 1:]
        tri = cls(np.asarray(surf.points), faces)
        return tri.without_degenerate_faces()

    def to_polydata(self) -> pv.PolyData:
        """The mesh as PyVista PolyData."""
        cells = np.hstack([np.full((len(self.faces), 1), 3), self.faces]).ravel()
        return pv.PolyData(self.vertices.copy(), cells)

    @property
    def n_vertices(self) -> int:
        """Number of vertices (the paper's N for the planned shell)."""
        return len(self.vertices)

    def without_degenerate_faces(self) -> TriangleMesh:
        """Drop faces with repeated vertices or zero area (they break normals and signs)."""
        f = self.faces
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        keep &= self.face_areas() > 1e-12
        return self if keep.all() else TriangleMesh(self.vertices, f[keep])

    def transformed(self, matrix: np.ndarray) -> TriangleMesh:
        """A copy moved by a 4x4 matrix (faces flipped if the matrix mirrors)."""
        faces = self.faces if np.linalg.det(matrix[:3, :3]) > 0 else self.faces[:, ::-1]
        return TriangleMesh(apply_matrix(matrix, self.vertices), faces.copy())

    def _cross(self) -> np.ndarray:
        t = self.vertices[self.faces]
        return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])

    def face_areas(self) -> np.ndarray:
        """Area of every face in mm^2."""
        return 0.5 * np.linalg.norm(self._cross(), axis=1)

    def face_normals(self) -> np.ndarray:
        """Unit normal of every face (right-hand rule)."""
        c = self._cross()
        n = np.linalg.norm(c, axis=1, keepdims=True)
        return c / np.where(n > 0, n, 1.0)

    def vertex_areas(self) -> np.ndarray:
        """Surface area belonging to each vertex (a third of each adjacent face)."""
        a = np.repeat(self.face_areas() / 3.0, 3)
        return np.bincount(self.faces.ravel(), weights=a, minlength=self.n_vertices)

    def area(self) -> float:
        """Total surface area in mm^2."""
        return float(self.face_areas().sum())

    def signed_volume(self) -> float:
        """Enclosed volume in mm^3, positive when the faces point outwards."""
        t = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    def is_closed(self) -> bool:
        """True when every edge has exactly two faces that traverse it in opposite directions."""
        f = self.faces
        u = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
        v = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
        n = np.int64(self.n_vertices)
        directed = u * n + v
        uniq, counts = np.unique(directed, return_counts=True)
        if (counts != 1).any():
            return False
        reverse = v * n + u
        return bool(np.isin(reverse, uniq, assume_unique=False).all())

    def oriented_outward(self) -> TriangleMesh:
        """The same mesh with faces flipped when its volume is negative (inside-out export)."""
        if self.signed_volume() < 0:
            return TriangleMesh(self.vertices, self.faces[:, ::-1].copy())
        return self

    def area_centroid(self) -> np.ndarray:
        """Centre of the surface (area-weighted face centres)."""
        a = self.face_areas()
        c = self.vertices[self.faces].mean(axis=1)
        return (c * a[:, None]).sum(axis=0) / max(a.sum(), 1e-12)

    def sample(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """`n` points spread uniformly by area on the surface, with their face normals."""
        rng = np.random.default_rng(seed)
        a = self.face_areas()
        face = rng.choice(len(a), size=n, p=a / a.sum())
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        t = self.vertices[self.faces[face]]
        pts = (1 - s)[:, None] * t[:, 0] + (s * (1 - r2))[:, None] * t[:, 1] + (s * r2)[:, None] * t[:, 2]
        return pts, self.face_normals()[face]

    def vertex_adjacency(self) -> sp.csr_matrix:
        """Symmetric vertex-to-vertex adjacency through the edges of the faces."""
        f = self.faces
        rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
        cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
        data = np.ones(len(rows), dtype=np.int8)
        n = self.n_vertices
        return sp.csr_matrix((data, (rows, cols)), shape=(n, n))


def load_mesh(path: str | Path) -> TriangleMesh:
    """Read an STL/PLY/OBJ/VTP/VTK surface in mm by the program's one model reader (the same rules
    as `slice` and `estimate`), or raise MeshError with what to do."""
    from acetadesk.surface.mesh_files import read_model_arrays

    p = Path(path)
    if p.is_file() and p.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{p.name}: unknown mesh format; use one of {', '.join(MESH_SUFFIXES)}.")
    points, faces = read_model_arrays(p)
    return TriangleMesh(points, faces).without_degenerate_faces()
