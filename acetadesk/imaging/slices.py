"""Axial, coronal and sagittal slices of a volume as a viewer shows them (radiological convention).

Screen axes in patient coordinates (LPS): axial is seen from the feet (patient's right on the
left of the screen, anterior at the top), coronal from the front (right on the left, superior at
the top), sagittal from the patient's left (anterior on the left, superior at the top). Each view
takes the array axis closest to its normal as the slice axis, so an oblique grid is shown along
its nearest patient axes; positions reported in mm always come from the exact grid geometry.

Pixel coordinates (col, row) have pixel centres at whole numbers; the image covers
[-0.5, width - 0.5] x [-0.5, height - 0.5].
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import numpy as np

from acetadesk.imaging.volume import Volume

VIEWS = ("axial", "coronal", "sagittal")

# (screen right, screen down, normal) as LPS unit axes (index, sign)
_SCREEN = {
    "axial": ((0, +1), (1, +1), (2, +1)),
    "coronal": ((0, +1), (2, -1), (1, +1)),
    "sagittal": ((1, +1), (2, -1), (0, -1)),
}

ORIENTATION_LABELS = {  # left, right, top, bottom edge of the screen
    "axial": ("R", "L", "A", "P"),
    "coronal": ("R", "L", "S", "I"),
    "sagittal": ("A", "P", "S", "I"),
}

WINDOW_PRESETS = {  # name -> (window, level) in HU
    "Bone": (1800.0, 400.0),
    "Soft tissue": (400.0, 40.0),
    "Full range": (3000.0, 500.0),
}


def axis_assignment(direction: np.ndarray) -> tuple[int, int, int]:
    """For patient axes x, y, z: the array axis (0 = k, 1 = j, 2 = i) that runs closest to it."""
    d = np.abs(np.asarray(direction, dtype=float))  # rows: x, y, z; columns: i, j, k
    best: tuple[int, ...] = (2, 1, 0)
    best_score = -1.0
    for perm in permutations(range(3)):  # perm[p] = column (i/j/k) for patient axis p
        score = sum(d[p, c] for p, c in enumerate(perm))
        if score > best_score + 1e-9:
            best, best_score = perm, score
    return (2 - best[0], 2 - best[1], 2 - best[2])


@dataclass(frozen=True)
class SliceGeometry:
    """How one view cuts the array: which axes run across, down and through the screen."""

    view: str
    shape_kji: tuple[int, int, int]
    col_axis: int
    col_flip: bool
    row_axis: int
    row_flip: bool
    slice_axis: int
    pixel_mm: tuple[float, float]  # (across, down) size of one screen pixel in mm
    slice_mm: float

    @classmethod
    def of(cls, volume: Volume, view: str) -> SliceGeometry:
        """The geometry of `view` for `volume`."""
        if view not in _SCREEN:
            raise ValueError(f"view must be one of {VIEWS}, not {view!r}")
        assign = axis_assignment(volume.direction)
        (rp, rs), (dp, ds), (np_, _) = _SCREEN[view]
        col_axis, row_axis, slice_axis = assign[rp], assign[dp], assign[np_]

        def sign(axis: int, patient: int) -> float:
            return float(np.sign(volume.direction[patient, 2 - axis]) or 1.0)

        spacing_of = {0: volume.spacing[2], 1: volume.spacing[1], 2: volume.spacing[0]}
        return cls(
            view,
            tuple(volume.array.shape),
            col_axis,
            sign(col_axis, rp) != rs,
            row_axis,
            sign(row_axis, dp) != ds,
            slice_axis,
            (spacing_of[col_axis], spacing_of[row_axis]),
            spacing_of[slice_axis],
        )

    @property
    def n_slices(self) -> int:
        """Number of slices along the view's normal."""
        return self.shape_kji[self.slice_axis]

    @property
    def width(self) -> int:
        """Pixels across."""
        return self.shape_kji[self.col_axis]

    @property
    def height(self) -> int:
        """Pixels down."""
        return self.shape_kji[self.row_axis]

    def extract(self, array: np.ndarray, index: int) -> np.ndarray:
        """Slice `index` of a [k, j, i] array as a (height, width) image, screen-oriented (a view)."""
        index = int(np.clip(index, 0, self.n_slices - 1))
        plane = np.take(array, index, axis=self.slice_axis)
        rest = [a for a in range(3) if a != self.slice_axis]
        if rest.index(self.row_axis) == 1:
            plane = plane.T
        if self.row_flip:
            plane = plane[::-1, :]
        if self.col_flip:
            plane = plane[:, ::-1]
        return plane

    def voxel(self, index: float, col: float, row: float) -> tuple[int, int, int]:
        """The (k, j, i) voxel under a screen position of slice `index` (clamped into the grid)."""
        idx = [0, 0, 0]
        c = int(np.clip(round(col), 0, self.width - 1))
        r = int(np.clip(round(row), 0, self.height - 1))
        idx[self.col_axis] = self.width - 1 - c if self.col_flip else c
        idx[self.row_axis] = self.height - 1 - r if self.row_flip else r
        idx[self.slice_axis] = int(np.clip(round(index), 0, self.n_slices - 1))
        return tuple(idx)  # type: ignore[return-value]

    def continuous_kji(self, index: float, col: float, row: float) -> np.ndarray:
        """Continuous (k, j, i) of a screen position (no clamping)."""
        kji = np.zeros(3)
        kji[self.col_axis] = self.width - 1 - col if self.col_flip else col
        kji[self.row_axis] = self.height - 1 - row if self.row_flip else row
        kji[self.slice_axis] = index
        return kji

    def screen_of(self, kji: np.ndarray) -> np.ndarray:
        """(index, col, row) of continuous (k, j, i) positions, shape (..., 3)."""
        kji = np.asarray(kji, dtype=float)
        c = kji[..., self.col_axis]
        r = kji[..., self.row_axis]
        c = self.width - 1 - c if self.col_flip else c
        r = self.height - 1 - r if self.row_flip else r
        return np.stack([kji[..., self.slice_axis], c, r], axis=-1)

    def mm(self, volume: Volume, index: float, col: float, row: float) -> np.ndarray:
        """LPS mm of a screen position."""
        return volume.index_to_physical(self.continuous_kji(index, col, row)[::-1])

    def screen_of_mm(self, volume: Volume, points_mm: np.ndarray) -> np.ndarray:
        """(index, col, row) of LPS points, shape (..., 3)."""
        ijk = volume.physical_to_index(np.asarray(points_mm, dtype=float))
        return self.screen_of(ijk[..., ::-1])

    def plane(self, volume: Volume, index: int) -> tuple[np.ndarray, np.ndarray]:
        """A point on slice `index` and the unit normal of the slice, LPS mm."""
        origin = self.mm(volume, index, 0.0, 0.0)
        normal = volume.direction[:, 2 - self.slice_axis].astype(float)
        return origin, normal / np.linalg.norm(normal)

    def view_direction(self, volume: Volume) -> np.ndarray:
        """The unit direction the viewer looks along (into the screen), LPS."""
        _, normal = self.plane(volume, 0)
        p, s = _SCREEN[self.view][2]
        return normal * (np.sign(normal[p]) or 1.0) * s


def window_to_uint8(image: np.ndarray, window: float, level: float) -> np.ndarray:
    """Grey values for `image` (HU) shown with a window width and level, as a contiguous uint8 array."""
    window = max(float(window), 1.0)
    lo = level - window / 2.0
    out = (np.asarray(image, dtype=np.float32) - lo) * (255.0 / window)
    np.clip(out, 0, 255, out=out)
    return np.ascontiguousarray(out.astype(np.uint8))
