"""The printable models: the fragments in their reduced positions as one model, and the mirror template.

The fragments are resampled (linear, half share) into their reduced positions on a grid of the CT's
spacing covering where they now lie; where two overlap, the voxel stays with the fragment placed
first (the main fragment, then the larger). Then, the user's choice:
- joined: the union, closed by one voxel so that fragments that meet become one body, filtered into
  one shell (the plate is pre-bent on one piece);
- apart: the Filter step's per-fragment shells (`surface/fragment_shells`): each fragment's surface
  cut back from the bisector with its neighbours (in their reduced places) by half the clearance,
  each filtered into its own shell: separate bodies, the clearance apart (0.4 mm by default, what
  CuraEngine keeps apart), their smallest gaps measured. A shell made before (by the Filter step in
  the CT position, or by an earlier reduced model) is moved into its new place and reused when it
  stays clear of every other fragment there by the clearance and a voxel; else it is made again.
Every shell goes through the same surface filter as any other model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyvista as pv
import SimpleITK as sitk
from scipy import ndimage

from acetadesk.base.errors import AcetaDeskError, ReductionError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import part
from acetadesk.surface.fragment_shells import (
    DEFAULT_CLEARANCE_MM,
    MAX_CLEARANCE_MM,
    FragmentBody,
    FragmentShells,
    body_gaps,
    check_clearance,
    fragment_surface,
)
from acetadesk.surface.mesh import extract_surface
from acetadesk.surface.pipeline import FilterParameters, FilterResult, SurfaceFilter

MODES = ("joined", "apart")
CLEARANCE_MM = DEFAULT_CLEARANCE_MM
"""Default gap between the bodies of the 'apart' model: the Filter step's, measured on CuraEngine."""
MARGIN_MM = 4.0
MAX_RECUTS = 2
RECUT_EXTRA_MM = 0.05
RECUT_MIN_MM = 0.2
"""When two bodies come out closer than the clearance, both are cut deeper by the shortfall and
RECUT_EXTRA_MM, at least RECUT_MIN_MM, and filtered again (at most MAX_RECUTS times; the widest
try is kept). Measured on 001_LI reduced (0.86 mm voxels): M_k already 0.31 mm apart at a 0.4 mm
cut (voxel-quantised distances, the smoothing), the shells 0.30; cut at 0.6 mm: 0.59 / 0.64; at
0.9 mm: 0.93 / 0.10, where the filter's shell leaves M_k by 1.7 mm at the contact; cutting only
the shortfall deeper (0.55 mm) gave 0.345 mm, at least 0.2 mm deeper (0.6 mm) 0.638 mm (75 s wall for
the two bodies, load 25-40). So the gap is measured and reported, never assumed."""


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
    shells: FragmentShells | None = None
    """The apart model's bodies (one per fragment, named and coloured: a 3MF of objects)."""
    reused: list[int] = field(default_factory=list)
    """Labels whose shell was made before and only moved (apart)."""

    def report(self) -> dict:
        """Plain data for a JSON report."""
        return {
            "mode": self.mode,
            "bodies": self.bodies,
            "clearance_mm": self.clearance_mm,
            "min_gap_mm": None if self.min_gap_mm is None else round(self.min_gap_mm, 3),
            "gaps_mm": None
            if self.shells is None
            else {k: round(v, 3) for k, v in self.shells.gaps_mm.items()},
            "gap_definition": None
            if self.mode == "joined"
            else "smallest distance between the surfaces of two bodies, mm (pairs within 5 mm)",
            "clearance_met": None
            if self.min_gap_mm is None or self.clearance_mm is None
            else bool(self.min_gap_mm >= self.clearance_mm - 1e-3),
            "reused_shells": list(self.reused),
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


Made = dict[int, pv.PolyData]
"""Shells made before, by label, already moved into their reduced places."""


def reduced_model(
    reduced: ReducedLabels,
    mode: str = "joined",
    clearance_mm: float = CLEARANCE_MM,
    parameters: FilterParameters | None = None,
    task: Task | None = None,
    made: Made | None = None,
    table: dict[int, tuple[str, tuple[int, int, int]]] | None = None,
) -> ReducedModel:
    """The printable model of the reduced fragments: one joined shell, or one shell per fragment
    (`made`: shells to reuse where they stay clear; `table`: label -> name, colour)."""
    task = task or Task()
    if mode not in MODES:
        raise ReductionError(f"the reduced model is 'joined' or 'apart', not {mode!r}")
    try:
        check_clearance(clearance_mm)
    except AcetaDeskError as exc:
        raise ReductionError(str(exc).replace("--clearance", "the clearance")) from exc
    parameters = parameters or FilterParameters()
    if mode == "apart":
        shells, reused = apart_shells(reduced, clearance_mm, parameters, task, made, table)
        results = [b.result for b in shells.bodies]
        gap = None if not shells.gaps_mm else shells.min_gap_mm
        return ReducedModel(
            shells.combined(), mode, len(shells.bodies), clearance_mm, gap, results, shells, reused
        )
    result = SurfaceFilter(parameters, keep_intermediates=False).run(
        extract_surface(joined_mask(reduced), reduced.grid), part(task, "reduced model", 0.0, 1.0)
    )
    return ReducedModel(result.shell, mode, 1, None, None, [result])


def clear_of_others(
    shell: pv.PolyData, labels: np.ndarray, label: int, grid: Volume, clearance_mm: float
) -> bool:
    """True when every point of `shell` lies at least the clearance and a voxel from every other
    fragment's voxels on `grid` (whatever their own shells become, they stay within half a voxel)."""
    others = (labels > 0) & (labels != label)
    if not others.any():
        return True
    sp = np.asarray(grid.spacing[::-1], dtype=float)
    far = ndimage.distance_transform_edt(~others, sampling=sp)
    kji = np.round(grid.physical_to_index(np.asarray(shell.points))[:, ::-1]).astype(int)
    inside = np.all((kji >= 0) & (kji < np.asarray(labels.shape)), axis=1)
    if not inside.all():
        return False
    return bool(far[tuple(kji.T)].min() >= clearance_mm + float(sp.max()))


def apart_shells(
    reduced: ReducedLabels,
    clearance_mm: float,
    parameters: FilterParameters,
    task: Task,
    made: Made | None = None,
    table: dict[int, tuple[str, tuple[int, int, int]]] | None = None,
) -> tuple[FragmentShells, list[int]]:
    """One shell per reduced fragment, the clearance apart (`fragment_shells`); shells in `made`
    reused where they stay clear. Returns the shells and the labels reused."""
    from acetadesk.segmentation.fragments import fragment_colour
    from acetadesk.segmentation.fragments import fragment_name as default_name

    labels = reduced.labels.astype(np.uint8)
    order = [k for k in reduced.order if (labels == k).any()]
    bodies: dict[int, FragmentBody] = {}
    reused = []
    for i, k in enumerate(order):
        name, colour = (table or {}).get(k, (default_name(k), fragment_colour(k)))
        old = (made or {}).get(k)
        if old is not None and clear_of_others(old, labels, k, reduced.grid, clearance_mm):
            from acetadesk.surface.checks import check_shell

            result = FilterResult(old, old, parameters, checks=check_shell(old))  # moved: checked again
            bodies[k] = FragmentBody(k, name, colour, old, result)
            reused.append(k)
            continue
        sub = part(task, "reduced model", i / len(order), (i + 1) / len(order))
        bodies[k] = _body(labels, k, reduced.grid, clearance_mm, parameters, name, colour, sub)
    cut = dict.fromkeys(order, clearance_mm)
    gaps = body_gaps([bodies[k].shell for k in order], order)
    best = (min(gaps.values(), default=np.inf), dict(bodies), gaps, list(reused))
    for _ in range(MAX_RECUTS):
        short = {pair: g for pair, g in gaps.items() if g < clearance_mm}
        if not short:
            break
        deeper: dict[int, float] = {}
        for pair, g in short.items():  # the filter moved a surface towards the other: cut deeper
            for k in (int(v) for v in pair.split("-")):
                deeper[k] = max(deeper.get(k, 0.0), clearance_mm - g + RECUT_EXTRA_MM, RECUT_MIN_MM)
        for k, more in deeper.items():
            if k in reused:
                reused.remove(k)
            cut[k] += more
            b = bodies[k]
            sub = part(task, "reduced model", 1.0, 1.0)
            bodies[k] = _body(labels, k, reduced.grid, cut[k], parameters, b.name, b.colour, sub)
        gaps = body_gaps([bodies[k].shell for k in order], order)
        if min(gaps.values(), default=np.inf) > best[0]:
            best = (min(gaps.values(), default=np.inf), dict(bodies), gaps, list(reused))
    _, bodies, gaps, reused = best  # not monotonic in the cut: the widest of the tries
    return FragmentShells([bodies[k] for k in order], clearance_mm, gaps), reused


def _body(labels, k, grid, cut_mm, parameters, name, colour, task) -> FragmentBody:
    m = fragment_surface(labels, k, grid, min(cut_mm, MAX_CLEARANCE_MM))
    result = SurfaceFilter(parameters, keep_intermediates=False).run(m, task)
    return FragmentBody(k, name, colour, m, result)


def template_shell(
    model: pv.PolyData, parameters: FilterParameters | None = None, task: Task | None = None
) -> FilterResult:
    """The mirror template's printable shell: its segmented model through the surface filter."""
    return SurfaceFilter(parameters or FilterParameters(), keep_intermediates=False).run(model, task)
