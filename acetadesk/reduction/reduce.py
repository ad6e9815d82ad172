"""The virtual reduction: every fragment registered onto the template, main fragment first.

Input: a fragment label volume on the CT grid (label 1 the main fragment, 2..n the others, 0 no
bone: what `acetadesk fragments` writes) and a template: a mask of bone that stands for the
unbroken side (the other hemipelvis, mirrored by `mirror`, or in the tests the unbroken bone
itself), with the motion that puts it in place. The main fragment (label 1, else the lowest label)
is registered first onto the whole template; the others follow, largest first, each onto the part
of the template no placed fragment covers, kept out of the placed ones (`register`).

The result is expressed with the main fragment where the CT shows it (its matrix is the identity):
the template moves onto it instead, so the reduced model and the template overlay the CT's main
fragment and every other matrix is that fragment's motion relative to the main one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pyvista as pv

from acetadesk.base.errors import ReductionError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.register import RegistrationSettings, claimed, register_fragment
from acetadesk.reduction.surfaces import (
    POOL_SHARE,
    WORKING_SPACING_MM,
    Surface,
    Target,
    coarse_volume,
    fragment_surfaces,
    pool,
    working_grid,
)
from acetadesk.surface.mesh import make_mesh
from acetadesk.surface.queries import ClosestPoints
from acetadesk.surface.topology import faces_of

MAX_FRAGMENTS = 20
MIN_FRAGMENT_MM3 = 200.0
BONE_SAMPLE = 4000
"""Bone voxels kept per fragment to measure its displacement over its bone."""


def part(task: Task, stage: str, lo: float, hi: float) -> Task:
    """A Task whose fractions 0..1 reach `task` as `lo`..`hi` of `stage` (same cancel token)."""

    def progress(_stage: str, fraction: float) -> None:
        task.report(stage, lo + (hi - lo) * fraction)

    return Task(progress, task.cancel)


def fragment_name(label: int) -> str:
    """'main fragment' for label 1, 'fragment k' otherwise (the fragments' own vocabulary)."""
    return "main fragment" if label == 1 else f"fragment {label}"


@dataclass
class FragmentMotion:
    """One fragment: its motion from the CT position to the reduced position, and how well it fits."""

    label: int
    matrix: np.ndarray
    voxels: int
    volume_cm3: float
    bone_mm: np.ndarray
    """A sample of its bone voxels' centres (CT position), for displacements over its bone."""
    surface_points: np.ndarray
    surface_faces: np.ndarray
    surface_fit: np.ndarray
    residual_before_mm: float
    residual_mm: float
    inlier_fraction: float = 0.0
    penetration_mm: float = 0.0
    start: str = ""

    @property
    def name(self) -> str:
        """The fragment's name."""
        return fragment_name(self.label)

    @property
    def centre_mm(self) -> np.ndarray:
        """Centre of its bone in the CT."""
        return self.bone_mm.mean(axis=0)

    @property
    def translation_mm(self) -> float:
        """How far its centre moves."""
        c = self.centre_mm
        return float(np.linalg.norm(rigid.apply(self.matrix, c[None])[0] - c))

    @property
    def rotation_deg(self) -> float:
        """How far it turns."""
        return rigid.angle_deg(self.matrix)

    @property
    def mean_displacement_mm(self) -> float:
        """Mean distance its bone moves."""
        return rigid.displacement_mm(self.matrix, self.bone_mm)

    def surface(self, reduced: bool = True) -> pv.PolyData:
        """Its working surface in the CT position or (default) in the reduced position."""
        pts = rigid.apply(self.matrix, self.surface_points) if reduced else self.surface_points
        return make_mesh(pts, self.surface_faces)


@dataclass
class Reduction:
    """Every fragment's motion onto the template, and the template (in the main fragment's frame)."""

    fragments: list[FragmentMotion]
    template_points: np.ndarray
    template_faces: np.ndarray
    template_matrix: np.ndarray
    """Motion from the template mask's CT position to where it lies here (a reflection for a mirror)."""
    timings_s: dict[str, float] = field(default_factory=dict)
    plane: dict | None = None

    def fragment(self, label: int) -> FragmentMotion:
        """The fragment with this label."""
        return next(f for f in self.fragments if f.label == label)

    def template_mesh(self) -> pv.PolyData:
        """The template's working surface where it lies."""
        return make_mesh(self.template_points, self.template_faces)

    def order(self) -> list[int]:
        """The labels in the order they were placed: the main fragment, then the larger first."""
        main = min(f.label for f in self.fragments)
        return [f.label for f in sorted(self.fragments, key=lambda f: (f.label != main, -f.voxels))]

    def matrices(self) -> dict[int, np.ndarray]:
        """Label to 4x4 matrix (CT position to reduced position)."""
        return {f.label: f.matrix for f in self.fragments}


def fragment_labels(labels: np.ndarray) -> dict[int, int]:
    """The labels present (> 0) and their voxel counts, checked: whole numbers, at most MAX_FRAGMENTS."""
    if labels.dtype.kind == "f":
        if not np.array_equal(labels, np.round(labels)):
            raise ReductionError(
                "the fragment file holds fractional values; give a label volume (whole numbers)"
            )
        labels = labels.astype(np.int32)
    values, n = np.unique(labels[labels != 0], return_counts=True)
    if len(values) and values.min() < 0:
        raise ReductionError("the fragment file holds negative values; give a label volume (0 and 1..n)")
    present = {int(v): int(c) for v, c in zip(values, n, strict=True)}
    if not present:
        raise ReductionError(
            "the fragment file holds no fragment (every voxel is 0); make one with `acetadesk fragments`"
        )
    if len(present) > MAX_FRAGMENTS:
        raise ReductionError(
            f"the fragment file holds {len(present)} labels; at most {MAX_FRAGMENTS} fragments"
        )
    return present


def check_inputs(labels: np.ndarray, template: np.ndarray, volume: Volume) -> dict[int, int]:
    """Refuse what cannot be reduced, with one sentence each; returns the fragment labels' voxel counts."""
    if labels.shape != volume.array.shape:
        raise ReductionError(
            f"the fragment file's grid {labels.shape[::-1]} is not the CT's {volume.array.shape[::-1]}; "
            "make the fragments on this CT"
        )
    present = fragment_labels(labels)
    vox = volume.voxel_volume_mm3
    for k, n in present.items():
        if n * vox < MIN_FRAGMENT_MM3:
            raise ReductionError(
                f"fragment {k} holds less than {MIN_FRAGMENT_MM3:g} mm3 of bone; merge it into a neighbour"
            )
    if template.shape != volume.array.shape or np.count_nonzero(template) * vox < 20_000:
        raise ReductionError(
            "the template holds no hemipelvis (under 20 cm3 of bone); the other side must be in view"
        )
    return present


def _bone_sample(mask: np.ndarray, volume: Volume, seed: int, box: tuple[slice, ...]) -> np.ndarray:
    """Up to BONE_SAMPLE voxel centres (mm) of a mask cropped to `box`."""
    kji = np.argwhere(mask) + np.array([b.start for b in box])
    if len(kji) > BONE_SAMPLE:
        kji = kji[np.sort(np.random.default_rng(seed).choice(len(kji), BONE_SAMPLE, replace=False))]
    return volume.index_to_physical(kji[:, ::-1].astype(float))


def residual(surface: Surface, template: ClosestPoints, m: np.ndarray, fraction: float = 0.75) -> float:
    """Mean distance to the template of the fragment's outer-surface vertices moved by `m`,
    over the closest `fraction` of them (its fracture surfaces have no counterpart)."""
    pts = rigid.apply(m, surface.points[surface.fit] if surface.fit.any() else surface.points)
    d = np.sort(template.distance(pts))
    return float(d[: max(1, int(len(d) * fraction))].mean())


def reduce_fragments(
    labels: np.ndarray,
    volume: Volume,
    template: np.ndarray,
    template_matrix: np.ndarray | None = None,
    settings: RegistrationSettings | None = None,
    spacing_mm: float = WORKING_SPACING_MM,
    task: Task | None = None,
    template_surface: Surface | None = None,
) -> Reduction:
    """Register every fragment of `labels` onto the template mask (moved by `template_matrix`).

    `template_surface` (already in place) skips making the template's working surface.
    """
    task = task or Task()
    settings = settings or RegistrationSettings()
    sizes = check_inputs(labels, template, volume)
    present = list(sizes)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    tm = np.eye(4) if template_matrix is None else np.asarray(template_matrix, dtype=float)
    if template_surface is None:
        from acetadesk.reduction.surfaces import filled, surface_of

        tbox, tf = working_grid([template], volume, spacing_mm)
        tmask = filled(pool(template, tbox, tf) >= POOL_SHARE)
        template_surface = surface_of(tmask, coarse_volume(volume, tbox, tf, tmask)).moved(tm)
    box, factors = working_grid([labels > 0], volume, spacing_mm)
    crop = labels[box]
    whole = tuple(slice(None) for _ in box)
    shares = np.stack([pool(crop == k, whole, factors) for k in present])
    best = np.argmax(shares, axis=0)
    coarse = np.where(shares.sum(axis=0) >= POOL_SHARE, np.asarray(present)[best], 0).astype(np.int16)
    del shares, best
    grid = coarse_volume(volume, box, factors, coarse)
    surfaces = fragment_surfaces(coarse, grid, contact_mm=1.0 * max(grid.spacing))
    missing = [k for k in present if k not in surfaces]
    if missing:
        raise ReductionError(f"fragment {missing[0]} is too thin to register; merge it into a neighbour")
    timings["surfaces"] = time.perf_counter() - t0
    task.report("reduce", 0.1)

    t0 = time.perf_counter()
    tmesh = template_surface.mesh
    full = Target.of(template_surface)
    main = min(present)
    vox = volume.voxel_volume_mm3
    order = [main, *sorted((k for k in present if k != main), key=lambda k: -sizes[k])]
    taken = np.zeros(len(template_surface.points), dtype=bool)
    fits = {}
    placed: list[Surface] = []
    for i, k in enumerate(order):
        sub = part(task, "reduce", 0.1 + 0.85 * i / len(order), 0.1 + 0.85 * (i + 1) / len(order))
        target = full if not taken.any() else Target.of(template_surface, ~taken)
        solids = [p.solid for p in placed if p.solid is not None]
        fit = register_fragment(surfaces[k], target, solids, settings, task=sub, seed=k)
        fits[k] = fit
        moved = surfaces[k].moved(fit.matrix)
        taken |= claimed(template_surface, moved, settings.claim_mm, settings.normal_cos)
        placed.append(moved)
    timings["registration"] = time.perf_counter() - t0

    to_main = np.linalg.inv(fits[main].matrix)
    exact = ClosestPoints(tmesh)
    frags = []
    for k in present:
        m = to_main @ fits[k].matrix
        surf = surfaces[k]
        frags.append(
            FragmentMotion(
                label=k,
                matrix=rigid.nearest_rigid(m) if k != main else np.eye(4),
                voxels=sizes[k],
                volume_cm3=sizes[k] * vox / 1000.0,
                bone_mm=_bone_sample(crop == k, volume, k, box),
                surface_points=surf.points,
                surface_faces=faces_of(surf.mesh),
                surface_fit=surf.fit,
                residual_before_mm=residual(surf, exact, fits[main].matrix),
                residual_mm=residual(surf, exact, fits[k].matrix),
                inlier_fraction=fits[k].inlier_fraction,
                penetration_mm=fits[k].penetration_mm,
                start=fits[k].start,
            )
        )
    tpts = rigid.apply(to_main, template_surface.points)
    task.report("reduce", 1.0)
    return Reduction(frags, tpts, faces_of(tmesh), to_main @ tm, timings)
