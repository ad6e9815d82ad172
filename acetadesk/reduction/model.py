"""The printable models: the fragments in their reduced positions as one model, and the mirror template.

The fragments are resampled (linear, half share) into their reduced positions on a grid of the CT's
spacing covering where they now lie; where two overlap, the voxel stays with the fragment placed
first (the main fragment, then the larger). Then, the user's choice:
- joined: the union, closed by one voxel so that fragments that meet become one body, filtered into
  one shell (the plate is pre-bent on one piece);
- apart: each fragment's voxels closer than the clearance (plus a voxel, the surfaces lying half a
  voxel out) to a fragment placed before it are taken away, and each fragment is filtered into its
  own shell: separate bodies, at least the clearance apart, in their reduced positions.
Every shell goes through the same surface filter as any other model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyvista as pv
import SimpleITK as sitk
from scipy import ndimage

from acetadesk.base.errors import ReductionError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import part
from acetadesk.surface.mesh import extract_surface
from acetadesk.surface.pipeline import FilterParameters, FilterResult, SurfaceFilter

MODES = ("joined", "apart")
CLEARANCE_MM = 0.5
"""Default gap between the bodies of the 'apart' model (the fragments branch's printed default
replaces it once it is measured on CuraEngine's output)."""
MARGIN_MM = 4.0


@dataclass
class ReducedLabels:
    """The fragments in their reduced positions: labels on `grid` (the CT's spacing, its own box)."""

    labels: np.ndarray
    grid: Volume
    order: list[int]


@dataclass
class ReducedModel:
    """The printable reduced model and how it was made."""

    shell: pv.PolyData
    mode: str
    bodies: int
    clearance_mm: float | None
    min_gap_mm: float | None
    results: list[FilterResult] = field(default_factory=list)

    def report(self) -> dict:
        """Plain data for a JSON report."""
        return {
            "mode": self.mode,
            "bodies": self.bodies,
            "clearance_mm": self.clearance_mm,
            "min_gap_mm": None if self.min_gap_mm is None else round(self.min_gap_mm, 3),
            "faces": int(self.shell.n_cells),
            "printable": all(r.checks is not None and r.checks.printable for r in self.results),
        }


def _box_of(mask: np.ndarray) -> tuple[slice, ...]:
    nz = [np.flatnonzero(mask.any(axis=a)) for a in ((1, 2), (0, 2), (0, 1))]
    return tuple(slice(int(n[0]), int(n[-1]) + 1) for n in nz)


def _image(array: np.ndarray, volume: Volume, lo_kji: np.ndarray) -> sitk.Image:
    img = sitk.GetImageFromArray(array)
    img.SetSpacing(volume.spacing)
    img.SetOrigin(tuple(float(v) for v in volume.index_to_physical(np.asarray(lo_kji, dtype=float)[::-1])))
    img.SetDirection(tuple(volume.direction.flatten()))
    return img


def reduced_labels(
    labels: np.ndarray,
    volume: Volume,
    matrices: dict[int, np.ndarray],
    order: list[int],
    task: Task | None = None,
) -> ReducedLabels:
    """Each fragment of `labels` (CT grid) moved by its matrix onto one grid of the CT's spacing."""
    task = task or Task()
    whole = _box_of(labels > 0)
    crop = labels[whole]
    base = np.array([s.start for s in whole])
    boxes, corners = {}, []
    for k in order:
        b = _box_of(crop == k)
        boxes[k] = b
        lo = base + np.array([s.start for s in b]) - 1
        hi = base + np.array([s.stop for s in b])
        cube = np.array(
            [[z, y, x] for z in (lo[0], hi[0]) for y in (lo[1], hi[1]) for x in (lo[2], hi[2])], float
        )
        moved = rigid.apply(matrices[k], volume.index_to_physical(cube[:, ::-1]))
        corners.append(volume.physical_to_index(moved)[:, ::-1])
    allc = np.vstack(corners)
    margin = np.ceil(MARGIN_MM / np.asarray(volume.spacing[::-1]))
    lo_out = np.floor(allc.min(axis=0) - margin).astype(int)
    hi_out = np.ceil(allc.max(axis=0) + margin).astype(int)
    shape = tuple(int(v) for v in hi_out - lo_out)
    if np.prod(shape) > 400e6:
        raise ReductionError(
            "the reduced fragments spread over more than a pelvis; check the fragment labels"
        )
    ref = _image(np.zeros(shape, dtype=np.uint8), volume, lo_out)
    out = np.zeros(shape, dtype=np.int16)
    for i, k in enumerate(order):
        b = boxes[k]
        piece = (crop[b] == k).astype(np.float32)
        img = _image(piece, volume, base + np.array([s.start for s in b]))
        inv = np.linalg.inv(matrices[k])
        t = sitk.AffineTransform(3)
        t.SetMatrix(tuple(float(v) for v in inv[:3, :3].flatten()))
        t.SetTranslation(tuple(float(v) for v in inv[:3, 3]))
        moved = (
            sitk.GetArrayFromImage(sitk.Resample(img, ref, t, sitk.sitkLinear, 0.0, sitk.sitkFloat32)) >= 0.5
        )
        out[moved & (out == 0)] = k
        task.report("reduced model", (i + 1) / len(order))
    grid = Volume(
        out,
        volume.spacing,
        tuple(volume.index_to_physical(lo_out[::-1].astype(float))),
        volume.direction.copy(),
    )
    return ReducedLabels(out, grid, list(order))


def joined_mask(reduced: ReducedLabels) -> np.ndarray:
    """The union of the reduced fragments, closed by one voxel: fragments that meet become one body."""
    mask = reduced.labels > 0
    closed = ndimage.binary_closing(np.pad(mask, 2), ndimage.generate_binary_structure(3, 1))[
        2:-2, 2:-2, 2:-2
    ]
    return closed | mask


def apart_labels(reduced: ReducedLabels, clearance_mm: float) -> np.ndarray:
    """The reduced labels with each fragment kept at least `clearance_mm` from those placed before it."""
    sp = np.asarray(reduced.grid.spacing[::-1], dtype=float)
    out = reduced.labels.copy()
    keep_out = clearance_mm + float(sp.max())
    for i, k in enumerate(reduced.order[1:], start=1):
        earlier = np.isin(out, reduced.order[:i])
        near = ndimage.distance_transform_edt(~earlier, sampling=sp) < keep_out
        out[(out == k) & near] = 0
    return out


def _gap(a: pv.PolyData, b: pv.PolyData) -> float:
    from acetadesk.surface.queries import ClosestPoints

    return float(ClosestPoints(b).distance(np.asarray(a.points)).min())


def reduced_model(
    reduced: ReducedLabels,
    mode: str = "joined",
    clearance_mm: float = CLEARANCE_MM,
    parameters: FilterParameters | None = None,
    task: Task | None = None,
) -> ReducedModel:
    """The printable model of the reduced fragments: one joined shell, or one shell per fragment."""
    task = task or Task()
    if mode not in MODES:
        raise ReductionError(f"the reduced model is 'joined' or 'apart', not {mode!r}")
    if clearance_mm <= 0 or clearance_mm > 5:
        raise ReductionError(f"the clearance must be from 0 to 5 mm (got {clearance_mm:g})")
    parameters = parameters or FilterParameters()
    masks = (
        [joined_mask(reduced)]
        if mode == "joined"
        else [m for m in (apart_labels(reduced, clearance_mm) == k for k in reduced.order) if m.any()]
    )
    results = []
    for i, mask in enumerate(masks):
        sub = part(task, "reduced model", i / len(masks), (i + 1) / len(masks))
        results.append(
            SurfaceFilter(parameters, keep_intermediates=False).run(extract_surface(mask, reduced.grid), sub)
        )
    shells = [r.shell for r in results]
    gap = None
    if len(shells) > 1:
        gap = min(_gap(shells[i], shells[j]) for i in range(len(shells)) for j in range(i + 1, len(shells)))
    shell = shells[0] if len(shells) == 1 else pv.merge(shells, merge_points=False)
    return ReducedModel(shell, mode, len(shells), clearance_mm if mode == "apart" else None, gap, results)


def template_shell(
    model: pv.PolyData, parameters: FilterParameters | None = None, task: Task | None = None
) -> FilterResult:
    """The mirror template's printable shell: its segmented model through the surface filter."""
    return SurfaceFilter(parameters or FilterParameters(), keep_intermediates=False).run(model, task)
