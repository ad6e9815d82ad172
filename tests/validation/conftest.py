"""Synthetic ground truth for validation: a planned cup shell, a printed copy of it (slightly
deformed, with a leftover-support blob) and the known rigid motion of the print in its scanner."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import vtk
from vtk.util.numpy_support import numpy_to_vtk, vtk_to_numpy

from acetadesk.validation.geometry import TriangleMesh, apply_matrix
from acetadesk.validation.synthetic import _vertex_normals, cup_shell, icosphere, outer_point, union

BLOB_RADIUS_MM = 3.0
PRINT_ERROR_MM = 0.12  # amplitude of the smooth deformation standing in for print inaccuracy


def rotation(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """Rotation matrix about `axis` (Rodrigues)."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(angle_deg)
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx


def motion(
    axis: tuple[float, float, float], angle_deg: float, shift: tuple[float, float, float]
) -> np.ndarray:
    """4x4 rigid motion."""
    m = np.eye(4)
    m[:3, :3] = rotation(np.array(axis), angle_deg)
    m[:3, 3] = shift
    return m


def motion_error(
    recovered_printed_to_planned: np.ndarray, planned_to_printed: np.ndarray, centre: np.ndarray
) -> tuple[float, float]:
    """Rotation error (deg) and translation error at `centre` (mm) of a recovered registration."""
    t = recovered_printed_to_planned @ planned_to_printed  # identity when exact
    ang = float(np.degrees(np.arccos(np.clip((np.trace(t[:3, :3]) - 1) / 2, -1, 1))))
    return ang, float(np.linalg.norm(apply_matrix(t, centre[None])[0] - centre))


def vtk_distances(points: np.ndarray, mesh: TriangleMesh) -> np.ndarray:
    """Signed point-to-surface distances computed by VTK: an implementation independent of ours."""
    imp = vtk.vtkImplicitPolyDataDistance()
    imp.SetInput(mesh.to_polydata())
    out = vtk.vtkDoubleArray()
    imp.FunctionValue(numpy_to_vtk(np.ascontiguousarray(points, dtype=float), deep=1), out)
    return vtk_to_numpy(out).copy()


@dataclass
class Truth:
    """A planned shell, the print in the plan's frame, and what a validation should find."""

    planned: TriangleMesh
    printed: TriangleMesh  # as printed, in planned coordinates (with the blob)
    blob_centre: np.ndarray
    distances: np.ndarray  # true signed distance of each planned vertex to the printed surface

    def scanned(self, planned_to_scanner: np.ndarray) -> TriangleMesh:
        """The printed model where a scanner sees it."""
        return self.printed.transformed(planned_to_scanner)


@pytest.fixture(scope="session")
def truth() -> Truth:
    plan = cup_shell()
    x = plan.vertices
    n = _vertex_normals(x, plan.faces)
    delta = PRINT_ERROR_MM * np.sin(x[:, 0] / 6.0) * np.cos(x[:, 1] / 8.0 + 0.3)
    printed = TriangleMesh(x + delta[:, None] * n, plan.faces)
    p, pn = outer_point(plan, [0.6, -0.3, 0.5])
    blob_centre = p + 1.5 * pn
    printed = union(printed, icosphere(blob_centre, BLOB_RADIUS_MM))
    return Truth(plan, printed, blob_centre, vtk_distances(plan.vertices, printed))


@pytest.fixture(scope="session")
def scanner_pose() -> np.ndarray:
    """Where the print lies in its CT: turned 35 degrees about an oblique axis and shifted."""
    return motion((0.3, -0.5, 0.8), 35.0, (12.5, -7.3, 4.1))
