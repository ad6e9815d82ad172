"""A CT seen in patient axes: arrays [z, y, x] with x towards the patient's left (LPS), as views.

The anatomy heuristics of `separate` reason in patient directions (lateral, posterior, superior);
this module turns any axis-aligned grid (flipped or permuted axes) into that frame without copying
the voxels, and back. Oblique grids are taken along their nearest patient axes, which is close
enough for finding bones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acetadesk.imaging.volume import Volume


@dataclass(frozen=True)
class PatientFrame:
    """How the CT's array axes map to patient axes (z, y, x)."""

    order: tuple[int, int, int]
    """Array axis (of [k, j, i]) that becomes z, y and x."""
    flips: tuple[bool, bool, bool]
    """Whether z, y, x run against the patient axis in the original array."""
    spacing_zyx: tuple[float, float, float]
    origin_xyz: tuple[float, float, float]
    """Patient position (LPS mm) of oriented voxel [0, 0, 0]."""

    def to_patient(self, array: np.ndarray) -> np.ndarray:
        """The array seen as [z, y, x] with each axis increasing to superior, posterior, left."""
        view = np.transpose(array, self.order)
        index = tuple(slice(None, None, -1) if f else slice(None) for f in self.flips)
        return view[index]

    def from_patient(self, array: np.ndarray) -> np.ndarray:
        """Inverse of `to_patient`: an oriented array back on the CT's own axes (contiguous copy)."""
        index = tuple(slice(None, None, -1) if f else slice(None) for f in self.flips)
        return np.ascontiguousarray(np.transpose(array[index], np.argsort(self.order)))

    def point_mm(self, zyx: np.ndarray) -> np.ndarray:
        """Oriented indices [z, y, x] (..., 3) to LPS mm (x, y, z)."""
        zyx = np.asarray(zyx, dtype=float)
        mm = zyx * np.asarray(self.spacing_zyx)
        return np.asarray(self.origin_xyz) + mm[..., ::-1]

    def index_of(self, xyz_mm) -> np.ndarray:
        """LPS mm (x, y, z) to continuous oriented indices [z, y, x]."""
        rel = np.asarray(xyz_mm, dtype=float) - np.asarray(self.origin_xyz)
        return rel[..., ::-1] / np.asarray(self.spacing_zyx)


def patient_frame(volume: Volume) -> PatientFrame:
    """The patient frame of a volume's grid."""
    d = volume.direction
    physical = [int(np.argmax(np.abs(d[:, c]))) for c in range(3)]  # patient axis of index axis i, j, k
    if sorted(physical) != [0, 1, 2]:
        physical = [0, 1, 2]
    index_axis = {p: c for c, p in enumerate(physical)}  # patient axis -> index axis (0=i,1=j,2=k)
    order = tuple(2 - index_axis[p] for p in (2, 1, 0))
    flips = tuple(bool(d[p, index_axis[p]] < 0) for p in (2, 1, 0))
    shape_kji = volume.array.shape
    spacing_zyx = tuple(float(volume.spacing[index_axis[p]]) for p in (2, 1, 0))
    corner = np.zeros(3)
    for p in range(3):
        c = index_axis[p]
        if d[p, c] < 0:
            corner[c] = shape_kji[2 - c] - 1
    origin = volume.index_to_physical(corner)
    # along each patient axis the first oriented voxel holds the smallest coordinate
    origin_xyz = tuple(float(origin[p]) for p in range(3))
    return PatientFrame(order, flips, spacing_zyx, origin_xyz)  # type: ignore[arg-type]
