"""The mirror template: the other hemipelvis mirrored across the pelvis's symmetry plane.

The plane starts at the separation's midline (x = const, patient left-right) and is refined by
mirroring the whole bone (both hemipelves and the sacrum) across it and registering the mirror onto
the bone itself (`register.register_fragment`, robust to the fracture and to the pelvis's own
asymmetry), from several turns about the vertical and the front-back axis (a patient lying turned
by a few degrees puts a plain x-mirror twice as far off). The fit is an improper motion A; the
plane is the one whose reflection is nearest to A (its normal spans the kernel of A's linear part
plus the identity). The template is the other side reflected across that plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyvista as pv

from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.register import RegistrationSettings, register_fragment
from acetadesk.reduction.surfaces import (
    Surface,
    Target,
    coarse_volume,
    filled,
    pool,
    surface_of,
    working_grid,
)
from acetadesk.surface.mesh import extract_surface, make_mesh
from acetadesk.surface.topology import faces_of

SYMMETRY_SPACING_MM = 2.0
SYMMETRY_TURNS_DEG = (10.0, 20.0)


@dataclass(frozen=True)
class Plane:
    """A plane n . x = offset (patient LPS mm), n a unit normal pointing to the patient's left."""

    normal: tuple[float, float, float]
    offset_mm: float

    def reflection(self) -> np.ndarray:
        """The 4x4 reflection across the plane (determinant -1)."""
        n = np.asarray(self.normal, dtype=float)
        m = np.eye(4)
        m[:3, :3] -= 2.0 * np.outer(n, n)
        m[:3, 3] = 2.0 * self.offset_mm * n
        return m

    def tilt_deg(self) -> float:
        """Angle between the plane's normal and the patient's left-right axis."""
        return float(np.degrees(np.arccos(min(1.0, abs(self.normal[0])))))

    def report(self) -> dict:
        """Plain data for a JSON report."""
        return {
            "normal": [round(float(v), 5) for v in self.normal],
            "offset_mm": round(self.offset_mm, 2),
            "tilt_deg": round(self.tilt_deg(), 2),
        }


def midline_plane(x_mm: float) -> Plane:
    """The sagittal plane x = `x_mm`."""
    return Plane((1.0, 0.0, 0.0), float(x_mm))


def plane_of(improper: np.ndarray) -> Plane:
    """The plane whose reflection is nearest to an improper motion (a reflection composed with a motion)."""
    lin = improper[:3, :3] + np.eye(3)
    _, _, vt = np.linalg.svd(lin)
    n = vt[-1] / np.linalg.norm(vt[-1])
    if n[0] < 0:
        n = -n
    offset = float(improper[:3, 3] @ n) / 2.0
    return Plane((float(n[0]), float(n[1]), float(n[2])), offset)


def _turns(centre: np.ndarray) -> list[tuple[str, np.ndarray]]:
    out = [("midline", np.eye(4))]
    for axis, name in ((2, "vertical"), (1, "front-back")):
        for deg in SYMMETRY_TURNS_DEG:
            for sign in (1.0, -1.0):
                v = np.zeros(3)
                v[axis] = np.radians(sign * deg)
                out.append(
                    (
                        f"turned {sign * deg:+.0f} deg about the {name} axis",
                        rigid.motion(rigid.rotation(v), centre_mm=centre),
                    )
                )
    return out


def symmetry_plane(
    bone: np.ndarray, volume: Volume, initial: Plane, task: Task | None = None
) -> tuple[Plane, float]:
    """The pelvis's symmetry plane from a mask of both hemipelves (and the sacrum) on the CT grid.

    Returns the plane and the trimmed mean distance (mm) of the mirrored bone to the bone.
    """
    task = task or Task()
    box, factors = working_grid([bone], volume, SYMMETRY_SPACING_MM)
    grid_mask = filled(pool(bone, box, factors) >= 0.35)
    grid = coarse_volume(volume, box, factors, grid_mask)
    surf = surface_of(grid_mask, grid)
    s0 = initial.reflection()
    mirrored = surf.moved(s0)
    target = Target.of(surf)
    centre = surf.points.mean(axis=0)
    settings = RegistrationSettings(start_inlier_mm=20.0, final_inlier_mm=4.0, samples=3000)
    fit = register_fragment(mirrored, target, [], settings, task=task, candidates=_turns(centre))
    return plane_of(fit.matrix @ s0), fit.score_mm


def template_surface(other: np.ndarray, volume: Volume, plane: Plane, spacing_mm: float) -> Surface:
    """The working surface of the other hemipelvis (CT grid mask) mirrored across the plane."""
    box, factors = working_grid([other], volume, spacing_mm)
    grid_mask = filled(pool(other, box, factors) >= 0.35)
    grid = coarse_volume(volume, box, factors, grid_mask)
    return surface_of(grid_mask, grid).moved(plane.reflection())


def template_model(other: np.ndarray, volume: Volume, matrix: np.ndarray) -> pv.PolyData:
    """The other hemipelvis's full-resolution surface moved by `matrix` (a reflection, faces turned
    so they stay outward): the segmented model M of the mirror template, for the surface filter."""
    mesh = extract_surface(other, volume)
    f = faces_of(mesh)
    if np.linalg.det(matrix[:3, :3]) < 0:
        f = f[:, ::-1]
    return make_mesh(rigid.apply(matrix, np.asarray(mesh.points)), f)
