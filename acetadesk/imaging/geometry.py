"""Where the slices of a DICOM series lie: ordering along the normal, gaps, tilt, uneven steps.

Shared by series discovery (to say whether a series is usable, and why not) and by series reading
(to sort the slices and decide whether they must be resampled onto a regular grid).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

SAME_ORIENTATION_DEG = 0.02
"""Slices whose row/column directions differ by less than this share one orientation."""

MIN_SLICES = 3
GAP_FACTOR = 1.5
"""A step larger than this times the median step and its neighbours' steps is a missing slice."""

DUPLICATE_MM = 0.01
"""Slices closer than this along the normal are at the same position."""

UNEVEN_FRACTION = 0.01
UNEVEN_MIN_MM = 0.01
"""Steps differing from the median by more than max(1 % of it, 0.01 mm) make spacing uneven."""

SHEAR_FRACTION_OF_PIXEL = 0.05
"""In-plane drift of slice origins beyond this fraction of a pixel: a tilted (sheared) stack."""

LOCAL_WINDOW = 3
"""Steps on each side compared with a step to tell a missing slice from a change of spacing."""


class StackRefusal(Exception):
    """The slices do not make a volume; the message says why (no series name, no identity)."""


@dataclass(frozen=True)
class SlicePlacement:
    """What the geometry needs from one image header."""

    position: np.ndarray | None  # ImagePositionPatient, LPS mm
    orientation: np.ndarray | None  # ImageOrientationPatient: row direction, column direction
    pixel_spacing: tuple[float, float] | None  # (between columns, between rows) = (dx, dy) mm
    rows: int
    columns: int
    instance_number: int | None = None


@dataclass
class StackGeometry:
    """The slices sorted along the normal, with what reading them into a volume needs."""

    order: np.ndarray  # indices into the given placements, sorted along the normal
    row_dir: np.ndarray  # i axis (along a row), unit
    col_dir: np.ndarray  # j axis (down a column), unit
    normal: np.ndarray  # row_dir x col_dir
    first_position: np.ndarray  # ImagePositionPatient of the first sorted slice
    offsets_mm: np.ndarray  # sorted positions along the normal, relative to the first slice
    inplane_mm: np.ndarray  # (N, 2) in-plane (row_dir, col_dir) drift of each slice origin
    pixel_spacing: tuple[float, float]  # (dx, dy)
    step_mm: float  # slice step of the output grid
    tilt_deg: float = 0.0
    uneven: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def sheared(self) -> bool:
        """True when slice origins drift in-plane (gantry tilt): stacking them would shear."""
        limit = SHEAR_FRACTION_OF_PIXEL * min(self.pixel_spacing)
        return bool(np.abs(self.inplane_mm).max() > limit)

    @property
    def regular(self) -> bool:
        """True when the slices already lie on a regular orthonormal grid."""
        return not (self.sheared or self.uneven)

    @property
    def direction(self) -> np.ndarray:
        """3x3 matrix with columns i, j, k axis directions (LPS)."""
        return np.column_stack([self.row_dir, self.col_dir, self.normal])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def unit_orientation(iop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit row and column directions of ImageOrientationPatient; StackRefusal if invalid."""
    r, c = np.asarray(iop[:3], float), np.asarray(iop[3:6], float)
    nr, nc = np.linalg.norm(r), np.linalg.norm(c)
    if nr < 1e-6 or nc < 1e-6:
        raise StackRefusal("ImageOrientationPatient has a zero vector")
    r, c = r / nr, c / nc
    if abs(np.dot(r, c)) > 1e-3:
        raise StackRefusal(
            "ImageOrientationPatient is not orthogonal (row and column directions "
            f"at {_angle_deg(r, c):.2f}°)"
        )
    return r, c


def orientation_difference_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Largest angle between the row directions or the column directions of two orientations."""
    ra, ca = unit_orientation(a)
    rb, cb = unit_orientation(b)
    return max(_angle_deg(ra, rb), _angle_deg(ca, cb))


def _slice_label(sorted_index: int, n: int, instance: int | None) -> str:
    text = f"slice {sorted_index + 1} of {n}"
    return text + (f" (InstanceNumber {instance})" if instance is not None else "")


def _local_median(steps: np.ndarray, idx: int) -> float:
    lo, hi = max(0, idx - LOCAL_WINDOW), min(len(steps), idx + LOCAL_WINDOW + 1)
    neighbours = np.concatenate([steps[lo:idx], steps[idx + 1 : hi]])
    return float(np.median(neighbours)) if len(neighbours) else float(steps[idx])


def analyse_stack(slices: Sequence[SlicePlacement], tilt_tag_deg: float | None = None) -> StackGeometry:
    """Sort slices along their normal and check that they form a volume; StackRefusal if not."""
    n = len(slices)
    if n < MIN_SLICES:
        raise StackRefusal(
            f"only {n} image{'s' if n != 1 else ''}; a volume needs at least {MIN_SLICES} slices"
        )
    if any(s.position is None or s.orientation is None for s in slices):
        raise StackRefusal(
            "images without ImagePositionPatient/ImageOrientationPatient: "
            "the slices cannot be placed in space"
        )
    if any(s.pixel_spacing is None for s in slices):
        raise StackRefusal("images without PixelSpacing: their size in mm is unknown")
    if len({(s.rows, s.columns) for s in slices}) > 1:
        raise StackRefusal("images of different sizes")
    spacings = np.array([s.pixel_spacing for s in slices], float)
    if not (np.isfinite(spacings).all() and spacings.min() > 0):  # before comparing: -0.7 = -0.7
        bad = spacings[~(np.isfinite(spacings) & (spacings > 0)).all(axis=1)][0]
        raise StackRefusal(
            f"PixelSpacing is zero or negative ({bad[1]:g} mm between rows, {bad[0]:g} mm between "
            "columns): the size of the images is unknown; export the series again"
        )
    if np.ptp(spacings, axis=0).max() > 1e-4 * spacings.max():
        raise StackRefusal("images with different PixelSpacing")

    ref = slices[0].orientation
    worst = max(orientation_difference_deg(ref, s.orientation) for s in slices)  # type: ignore[arg-type]
    if worst > SAME_ORIENTATION_DEG:
        raise StackRefusal(
            f"mixed orientations: slice planes differ by up to {worst:.2f}°, so "
            "they do not stack into one volume"
        )
    r, c = unit_orientation(ref)  # type: ignore[arg-type]
    normal = np.cross(r, c)
    normal /= np.linalg.norm(normal)
    c = np.cross(normal, r)  # exactly orthonormal

    pos = np.array([s.position for s in slices], float)
    w = pos @ normal
    order = np.argsort(w, kind="stable")
    pos, w = pos[order], w[order]
    first = pos[0]
    rel = pos - first
    offsets = rel @ normal
    inplane = np.column_stack([rel @ r, rel @ c])
    instances = [slices[i].instance_number for i in order]
    steps = np.diff(offsets)

    dup = np.flatnonzero(steps < DUPLICATE_MM)
    if len(dup):
        a = int(dup[0])
        involved = len(set(dup.tolist()) | set((dup + 1).tolist()))
        raise StackRefusal(
            f"{involved} images share slice positions "
            f"(first: {_slice_label(a, n, instances[a])} and "
            f"{_slice_label(a + 1, n, instances[a + 1])} at {offsets[a]:.2f} mm along the normal): "
            "several acquisitions or duplicated files in one series; export each acquisition "
            "as its own series"
        )

    median = float(np.median(steps))
    for idx in np.flatnonzero(steps > GAP_FACTOR * median):
        if steps[idx] > GAP_FACTOR * _local_median(steps, int(idx)):
            a, b = int(idx), int(idx) + 1
            missing = max(1, round(steps[idx] / median) - 1)
            raise StackRefusal(
                f"missing slice: a gap of {steps[idx]:.2f} mm between "
                f"{_slice_label(a, n, instances[a])} and {_slice_label(b, n, instances[b])} "
                f"(from {_fmt(pos[a])} to {_fmt(pos[b])} mm, {offsets[a]:.2f} to "
                f"{offsets[b]:.2f} mm from the first slice) where slices are {median:.2f} mm "
                f"apart; about {missing} slice{'s' if missing > 1 else ''} missing. "
                "Copy or export the complete series again"
            )

    spacing = (float(spacings[0, 0]), float(spacings[0, 1]))
    tolerance = max(UNEVEN_MIN_MM, UNEVEN_FRACTION * median)
    uneven = bool(np.abs(steps - median).max() > tolerance)
    geom = StackGeometry(
        order=order,
        row_dir=r,
        col_dir=c,
        normal=normal,
        first_position=first,
        offsets_mm=offsets,
        inplane_mm=inplane,
        pixel_spacing=spacing,
        step_mm=median if uneven else float(offsets[-1] / (n - 1)),
        uneven=uneven,
    )
    if geom.sheared:
        # Fit drift = offset * g: |g| is tan(tilt) for a gantry-tilted acquisition.
        g = np.linalg.lstsq(offsets[:, None], inplane, rcond=None)[0][0]
        geom.tilt_deg = float(np.degrees(np.arctan(np.linalg.norm(g))))
        tag = f"; the GantryDetectorTilt tag says {tilt_tag_deg:g}°" if tilt_tag_deg else ""
        geom.warnings.append(
            f"gantry tilt: the slices are shifted in-plane along the stack by {geom.tilt_deg:.1f}°"
            f"{tag}; resampled onto a regular grid at the true slice positions (not sheared)"
        )
    if uneven:
        geom.warnings.append(
            f"uneven slice spacing: steps from {steps.min():.2f} to {steps.max():.2f} mm "
            f"(median {median:.2f} mm); resampled onto a regular {median:.2f} mm grid"
        )
    return geom


def _fmt(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in p) + ")"
