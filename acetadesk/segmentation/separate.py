"""Separate one hemipelvis from the femur, the sacrum and the other side, by classical image analysis.

The route: on a coarse working grid (about 1.6 mm) in patient axes, find the mid-sagittal plane by
mirror symmetry and the femoral heads as spheres inside their joint space; put markers on each
bone from the anatomy (femoral head and shaft; sacrum on the midline behind the pubis; each ilium
above its hip); flood the bone from the markers along the distance map (marker-based watershed),
so that parts meet in the thin or empty valleys of the joints; a ridge on the fitted joint sphere
keeps a femoral head that touches its cup out of the hemipelvis. Pieces no marker reached (loose
fragments) go to the nearest bone, so a fracture gap never drops a fragment. Metal is set apart.
The result carries every part, named, with its volume, so that a user can take any part back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from acetadesk.base.errors import SegmentationError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.pelvis_anatomy import (
    FemoralHead,
    Midline,
    find_femoral_head,
    find_midline,
    solid_bone_edt,
)
from acetadesk.segmentation.pelvis_checks import (
    Cup,
    check_grid,
    check_kept,
    check_solid_block,
    find_empty_cup,
    looks_like_skull,
    refuse_other_side,
    side_in_view,
)
from acetadesk.segmentation.pelvis_frame import patient_frame
from acetadesk.segmentation.pelvis_grid import labels_back, splat_share, turned_grid
from acetadesk.segmentation.pelvis_symmetry import SAME_FRAME_DEG, find_symmetry_plane, frame_rotation
from acetadesk.segmentation.separation_flood import (
    FEMUR,
    HEMIPELVIS,
    ILIUM_MIN_LATERAL_MM,
    OTHER,
    OTHER_HEMIPELVIS,
    SACRUM,
    assign_loose_pieces,
    ball,
    flood,
    lateral_mm,
    place_markers,
)
from acetadesk.segmentation.threshold import nan_sentence, nan_share

PART_NAMES = {  # the one vocabulary of the parts: the CLI, the report and the window use these
    HEMIPELVIS: "hemipelvis",
    FEMUR: "femoral head",
    SACRUM: "sacrum/spine",
    OTHER_HEMIPELVIS: "other hemipelvis",
    OTHER: "other (table, metal, calcifications)",
}
METAL_HU = 2500.0
WORKING_SPACING_MM = 1.6
"""Target voxel size of the working grid (integer subsampling of the CT's grid)."""
METAL_NEAR_HIP_MM = 40.0
MAX_NAN_SHARE = 0.01
"""A CT with more NaN voxels than this is damaged: refused (a little NaN padding is not)."""
LOOSE_HEAD_GAP_SHARE = 0.1
"""Share of rays across a joint space that is evidence of a hip (not enough to remove the head)."""
CUP_MIN_DOME_UP = 0.2
"""An empty cup counts as an acetabulum when its dome points this much upwards (a skull's fossae: down)."""
DENSITY_LOW_HU, DENSITY_HIGH_HU = 250.0, 1000.0
MARROW_HU = 100.0
"""Cancellous bone of a femoral head counts as bone when the head is looked for, even below the threshold."""


@dataclass(frozen=True)
class SeparatedPart:
    """One named part of the segmentation, with its size."""

    label: int
    name: str
    voxels: int
    volume_cm3: float


@dataclass
class SeparationResult:
    """Labels on the CT grid (uint8, [k, j, i]): 1 the kept hemipelvis, 2 femur, 3 sacrum/spine,
    4 other hemipelvis, 5 other; 0 not segmented."""

    labels: np.ndarray
    side: str
    parts: list[SeparatedPart]
    warnings: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    midline_x_mm: float = 0.0
    femoral_head_mm: tuple[float, float, float, float] | None = None
    """Centre x, y, z and radius (mm) of the kept side's femoral head, when one was found."""

    @property
    def hemipelvis(self) -> np.ndarray:
        """The kept hemipelvis as a bool mask on the CT grid."""
        return self.labels == HEMIPELVIS

    def part(self, label: int) -> SeparatedPart:
        """The part with this label."""
        return next(p for p in self.parts if p.label == label)

    def removed(self) -> list[SeparatedPart]:
        """The parts that were taken away (non-empty ones), largest first."""
        return sorted((p for p in self.parts if p.label != HEMIPELVIS and p.voxels), key=lambda p: -p.voxels)

    def summary(self) -> str:
        """One line: what was kept and what was removed, in cm3."""
        kept = self.part(HEMIPELVIS)
        gone = ", ".join(f"{p.name} {p.volume_cm3:.0f} cm3" for p in self.removed()) or "nothing"
        return f"kept the {self.side} hemipelvis ({kept.volume_cm3:.0f} cm3); removed {gone}"

    def report(self) -> dict:
        """The result as plain data for a JSON report (no patient data)."""
        return {
            "side": self.side,
            "parts": {p.name: {"label": p.label, "volume_cm3": round(p.volume_cm3, 2)} for p in self.parts},
            "midline_x_mm": round(self.midline_x_mm, 1),
            "femoral_head_mm": None
            if self.femoral_head_mm is None
            else [round(v, 1) for v in self.femoral_head_mm],
            "warnings": list(self.warnings),
            "timings_s": {k: round(v, 3) for k, v in self.timings_s.items()},
        }


def _factors(spacing_zyx: tuple[float, float, float]) -> tuple[int, int, int]:
    # 1 mm stays 1 mm (a 1.5 mm joint must stay visible); 0.75-0.9 mm go to two voxels
    return tuple(max(1, int(WORKING_SPACING_MM / s + 0.25)) for s in spacing_zyx)  # type: ignore[return-value]


def _pool(array: np.ndarray, f: tuple[int, int, int], how: str) -> np.ndarray:
    """Block mean or max over f-sized blocks (the array is padded at its far ends)."""
    pad = [(0, (-n) % k) for n, k in zip(array.shape, f, strict=True)]
    if any(p[1] for p in pad):
        array = np.pad(array, pad, mode="edge")
    z, y, x = (n // k for n, k in zip(array.shape, f, strict=True))
    blocks = array.reshape(z, f[0], y, f[1], x, f[2])
    if how == "max":
        return blocks.max(axis=(1, 3, 5))
    return blocks.mean(axis=(1, 3, 5), dtype=np.float32)


def _check_side(side: str | None) -> str | None:
    if side is None:
        return None
    side = side.lower()
    if side not in ("left", "right"):
        raise SegmentationError(f"side must be 'left' or 'right', not {side!r}")
    return side


def separate_hemipelvis(
    volume: Volume,
    mask: np.ndarray,
    side: str | None = None,
    seed_mm: tuple[float, float, float] | None = None,
    task: Task | None = None,
) -> SeparationResult:
    """Split the thresholded bone `mask` into the `side` hemipelvis (or the one at `seed_mm`) and the rest."""
    task = task or Task()
    timings: dict[str, float] = {}
    t_all = t0 = time.perf_counter()
    side = _check_side(side)
    if side is None and seed_mm is None:
        raise SegmentationError("say which hemipelvis to keep: a side (left or right) or a seed point")
    if mask.shape != volume.array.shape:
        raise SegmentationError(
            f"the segmentation grid {mask.shape} differs from the CT {volume.array.shape}; threshold this CT"
        )
    if not mask.any():
        raise SegmentationError("the segmentation is empty; threshold the CT first (lower the threshold?)")
    check_grid(volume.spacing)
    if nan_share(volume) > MAX_NAN_SHARE:
        raise SegmentationError("cannot separate: " + nan_sentence(nan_share(volume)))
    check_solid_block(mask)
    frame = patient_frame(volume)
    m_full = frame.to_patient(mask)
    ct_full = frame.to_patient(volume.array)
    nz = [np.flatnonzero(m_full.any(axis=a)) for a in ((1, 2), (0, 2), (0, 1))]
    box = tuple(slice(int(n[0]), int(n[-1]) + 1) for n in nz)
    m_crop = np.ascontiguousarray(m_full[box])
    ct_crop = ct_full[box]
    f = _factors(frame.spacing_zyx)
    spacing = np.asarray(frame.spacing_zyx) * np.asarray(f)
    metal_crop = m_crop & (ct_crop > METAL_HU)
    bone_share = _pool(m_crop, f, "mean")
    metal = _pool(metal_crop, f, "max") if metal_crop.any() else np.zeros(bone_share.shape, dtype=bool)
    bone = (bone_share >= 0.5) & ~metal
    if not bone.any():
        raise SegmentationError(
            "the segmented bone is thinner than the separation's working voxels: no pelvis to separate; "
            "check the threshold and the CT's spacing"
        )
    mean_hu = _pool(ct_crop, f, "mean")
    timings["prepare"] = time.perf_counter() - t0
    task.report("separate", 0.1)

    t0 = time.perf_counter()
    grid, midline = None, None
    plane = find_symmetry_plane(bone, spacing)
    if plane is not None and plane.tilt_deg > SAME_FRAME_DEG:  # turned: work in the pelvis's frame
        grid = turned_grid(bone, spacing, frame_rotation(plane))
        t_metal = (
            grid.resample(metal.astype(np.float32)) >= 0.5 if metal.any() else np.zeros(grid.shape, bool)
        )
        # a fine CT: trilinear from its pooled shares; a CT as coarse as the working grid: each of
        # its voxels spread over the working voxels it overlaps (sharper than interpolating it)
        share = grid.resample(bone_share) if max(f) > 1 else splat_share(grid, m_crop, f)
        t_bone = (share >= 0.5) & ~t_metal
        midline = find_midline(t_bone, spacing)
        if midline.bilateral:
            bone, metal, mean_hu = t_bone, t_metal, grid.resample(mean_hu, cval=-1000.0)
        else:  # no mirror image of a whole pelvis: one side in view, reasoned on the CT's own axes
            grid, midline = None, None
    del bone_share
    if midline is None:
        midline = find_midline(bone, spacing)
    density = np.clip((mean_hu - DENSITY_LOW_HU) / (DENSITY_HIGH_HU - DENSITY_LOW_HU), 0, 1)
    # the femoral head's marrow is often below the bone threshold: look for the head in all bone
    marrow = (mean_hu >= MARROW_HU) & ~metal
    del mean_hu
    voxel_cm3 = float(np.prod(frame.spacing_zyx)) / 1000.0
    offset_zyx = np.asarray([s.start for s in box], dtype=float)

    def to_mm(zyx_work: np.ndarray) -> np.ndarray:
        pooled = np.asarray(zyx_work, dtype=float)
        if grid is not None:
            pooled = grid.pooled_mm(pooled) / grid.pooled_spacing
        return frame.point_mm(offset_zyx + (pooled + 0.5) * np.asarray(f) - 0.5)

    seed_work = None
    if seed_mm is not None:
        seed_work = (frame.index_of(seed_mm) - offset_zyx + 0.5) / np.asarray(f) - 0.5
        if grid is not None:
            seed_work = grid.work_index(seed_work * grid.pooled_spacing)
        seed_side = "left" if seed_work[2] > midline.x_index else "right"
        if side is None:
            side = seed_side if midline.bilateral else "right"
    assert side is not None
    if not midline.bilateral:  # one side in view: its medial edge stands for the midline
        cols = np.flatnonzero(bone.any(axis=(0, 1)))
        midline = Midline(float(cols[-1] if side == "right" else cols[0]), midline.symmetry, False)
    _check_pelvis(bone, spacing, midline, side)
    timings["midline"] = time.perf_counter() - t0
    task.report("separate", 0.3)

    t0 = time.perf_counter()
    markers, heads = place_markers(bone, marrow, spacing, midline, side, seed_work)
    cup = None
    if heads.get(side) is None and (not midline.bilateral or not any(heads.values())):
        cup = find_empty_cup(bone, spacing)
        if cup is not None and cup.dome_zyx[0] < CUP_MIN_DOME_UP:  # an acetabulum's roof is above it
            cup = None
    if not midline.bilateral:
        _check_lone_side(bone, spacing, heads.get(side), side, cup)
    elif not any(heads.values()) and cup is None and not _hip_in_view(bone, marrow, spacing, midline):
        raise SegmentationError(
            "this CT shows no hip joint (no femoral head in its cup, no empty acetabulum): it holds no "
            "pelvis; load a CT of the pelvis"
        )
    timings["landmarks"] = time.perf_counter() - t0
    task.report("separate", 0.5)

    t0 = time.perf_counter()
    labels = flood(bone, density, spacing, markers, heads, side)
    labels = assign_loose_pieces(bone, labels, markers, spacing)
    labels = _favour_hemipelvis(labels)
    timings["watershed"] = time.perf_counter() - t0
    task.report("separate", 0.8)

    t0 = time.perf_counter()
    full = _to_ct_grid(labels, m_crop, metal_crop, f, frame, box, m_full.shape, grid)
    timings["labels"] = time.perf_counter() - t0

    counts = np.bincount(full.ravel(), minlength=6)
    parts = [
        SeparatedPart(lab, PART_NAMES[lab], int(counts[lab]), counts[lab] * voxel_cm3) for lab in PART_NAMES
    ]
    kept_work = labels == HEMIPELVIS
    lateral = None
    if midline.bilateral and kept_work.any():
        cx = _mean_column(kept_work)
        lateral = (cx - midline.x_index) * spacing[2] * (1.0 if side == "left" else -1.0)
    check_kept(counts[HEMIPELVIS] * voxel_cm3, lateral, side)
    warnings = _metal_warnings(metal, heads.get(side), spacing, side)
    if not midline.bilateral:
        warnings.append(
            "only one side of the pelvis is in view: the midline is taken at the bone's medial edge"
        )
    if heads.get(side) is None:
        warnings.append(f"no femoral head found in the {side} acetabulum: nothing was removed as femur there")
    head = heads.get(side)
    head_mm = None
    if head is not None:
        c = to_mm(head.centre_zyx)
        head_mm = (float(c[0]), float(c[1]), float(c[2]), head.radius_mm)
    mid_zy = [0.5 * (n - 1) for n in bone.shape[:2]]
    midline_mm = float(to_mm(np.array([mid_zy[0], mid_zy[1], midline.x_index]))[0])
    timings["total"] = time.perf_counter() - t_all
    task.report("separate", 1.0)
    return SeparationResult(full, side, parts, warnings, timings, midline_mm, head_mm)


def _check_pelvis(bone: np.ndarray, spacing: np.ndarray, midline: Midline, side: str) -> None:
    """Refuse a CT that holds no pelvis (a head, a limb) before any work."""
    cols = np.flatnonzero(bone.any(axis=(0, 1)))
    if cols.size == 0:
        raise SegmentationError("the segmentation is empty; threshold the CT first")
    width_mm = (cols[-1] - cols[0] + 1) * spacing[2]
    slices = np.flatnonzero(bone.any(axis=(1, 2)))
    height_mm = (slices[-1] - slices[0] + 1) * spacing[0]
    if width_mm < 90.0 or height_mm < 60.0:
        raise SegmentationError(
            f"the bone in this CT is {width_mm:.0f} x {height_mm:.0f} mm (width x height): too small for a "
            "pelvis; load a CT of the pelvis"
        )
    if midline.bilateral:
        x = (np.arange(bone.shape[2]) - midline.x_index) * spacing[2]
        own = x > 0 if side == "left" else x < 0
        lateral = np.abs(x[own & bone.any(axis=(0, 1))])
        reach = float(lateral.max()) if lateral.size else 0.0
        if reach < ILIUM_MIN_LATERAL_MM:
            raise SegmentationError(
                f"there is no bone on the {side} side beyond {reach:.0f} mm from the midline; "
                "choose the other side or check the CT"
            )
        if width_mm < 190.0:
            raise SegmentationError(
                f"this CT shows no pelvis (its bone is {width_mm:.0f} mm wide); load a CT of the pelvis"
            )
    if looks_like_skull(bone, spacing):
        raise SegmentationError(
            "this CT shows no pelvis (the bone is a closed shell: a skull); load a CT of the pelvis"
        )


def _hip_in_view(bone: np.ndarray, marrow: np.ndarray, spacing: np.ndarray, midline: Midline) -> bool:
    """A femoral head in a cup on either side, by a looser joint-space test than the one that
    removes it (a coarse or turned CT blurs the joint space): evidence of a pelvis, nothing more."""
    head_bone = bone | marrow
    solid = solid_bone_edt(head_bone, spacing)
    for s in ("left", "right"):
        lat = lateral_mm(bone.shape, spacing, midline, s)[None, None, :]
        region = np.broadcast_to(lat > 45.0, bone.shape)
        medial = 1.0 if s == "right" else -1.0
        if find_femoral_head(head_bone, solid, spacing, region, medial, LOOSE_HEAD_GAP_SHARE) is not None:
            return True
    return False


def _mean_column(mask: np.ndarray) -> float:
    """The mean x index of a mask's voxels."""
    per_column = np.count_nonzero(mask, axis=(0, 1))
    return float((per_column * np.arange(mask.shape[2])).sum() / max(per_column.sum(), 1))


def _check_lone_side(
    bone: np.ndarray, spacing: np.ndarray, head: FemoralHead | None, side: str, cup: Cup | None
) -> None:
    """With one hemipelvis in view, refuse the other side: told by the hip (its ilium and sacrum lie
    medial of the femoral head; an empty acetabulum's dome points medially)."""
    if head is None:
        if cup is None:
            raise SegmentationError(
                "one hemipelvis is in view but no hip joint was found in it, so its side cannot be told; "
                "load a CT with both sides of the pelvis (or its femoral head)"
            )
        refuse_other_side(side_in_view(float(cup.dome_zyx[2])), side, "told by its acetabulum")
        return
    above = bone.copy()
    above[: int(head.centre_zyx[0]) + 1] = False
    above &= ~ball(bone.shape, head.centre_zyx, spacing, head.split_radius_mm + 15.0)
    if not above.any():
        return
    medial_x = float(np.argwhere(above)[:, 2].mean())
    lone = "right" if medial_x > head.centre_zyx[2] else "left"
    refuse_other_side(lone, side, "told by its femoral head and ilium")


def _favour_hemipelvis(labels: np.ndarray) -> np.ndarray:
    """Bone one working voxel across the hemipelvis' border with the sacrum goes to the hemipelvis.

    The working grid is coarser than the CT: a voxel in doubt at the sacroiliac joint is kept, as a
    fragment's edge lost is worse for the shell than a thin layer of joint surface (easy to cut).
    """
    grown = ndimage.binary_dilation(labels == HEMIPELVIS, ndimage.generate_binary_structure(3, 1))
    out = labels.copy()
    out[grown & (labels == SACRUM)] = HEMIPELVIS
    return out


def _favour_hemipelvis_fine(crop: np.ndarray, layers: int) -> None:
    """The same at the CT's resolution, over as many voxels as one working voxel spans (in place)."""
    if layers < 1:
        return
    sac = crop == SACRUM
    hemi = crop == HEMIPELVIS
    if not (sac.any() and hemi.any()):
        return
    lo = [
        max(0, int(min(np.flatnonzero(a.any(axis=o))[0] for a in (sac,))) - layers)
        for o in ((1, 2), (0, 2), (0, 1))
    ]
    hi = [int(np.flatnonzero(sac.any(axis=o))[-1]) + layers + 1 for o in ((1, 2), (0, 2), (0, 1))]
    box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    grown = ndimage.binary_dilation(hemi[box], ndimage.generate_binary_structure(3, 1), iterations=layers)
    sub = crop[box]
    sub[grown & sac[box]] = HEMIPELVIS


def _to_ct_grid(labels, m_crop, metal_crop, f, frame, box, full_shape, grid=None) -> np.ndarray:
    """Working labels back onto every segmented voxel of the CT grid, metal as 'other'."""
    labelled = labels > 0
    if labelled.any() and not labelled.all():
        _, idx = ndimage.distance_transform_edt(~labelled, return_indices=True)
        labels = labels[idx[0], idx[1], idx[2]]
    if grid is not None:
        crop = labels_back(grid, labels, m_crop, f)
    else:
        up = labels
        for axis, k in enumerate(f):
            if k > 1:
                up = np.repeat(up, k, axis=axis)
        up = up[: m_crop.shape[0], : m_crop.shape[1], : m_crop.shape[2]]
        crop = np.where(m_crop, up, 0).astype(np.uint8)
    _favour_hemipelvis_fine(crop, max(f))
    crop[metal_crop] = OTHER
    full = np.zeros(full_shape, dtype=np.uint8)
    full[box] = crop
    return frame.from_patient(full)


def _metal_warnings(metal: np.ndarray, head: FemoralHead | None, spacing: np.ndarray, side: str) -> list[str]:
    if not metal.any():
        return []
    if head is not None:
        pts = np.argwhere(metal) * spacing
        d = np.linalg.norm(pts - head.centre_zyx * spacing, axis=1).min() - head.radius_mm
        if d <= METAL_NEAR_HIP_MM:
            return [
                (
                    f"metal (> {METAL_HU:g} HU) {max(d, 0):.0f} mm from the {side} femoral head: it is set "
                    "apart as 'other'; check the cup where its streaks fall"
                )
            ]
    return [f"metal (> {METAL_HU:g} HU) found and set apart as 'other'"]


def apply_separation(labelmap, result: SeparationResult) -> int:
    """Keep the separated hemipelvis in `labelmap` as one undo step; returns its voxel count."""
    kept = result.hemipelvis
    labelmap.set_mask(kept, f"Separate the {result.side} hemipelvis")
    return int(np.count_nonzero(kept))


def take_back(labelmap, result: SeparationResult, label: int) -> int:
    """Add a removed part back to the segmentation (one undo step); returns the voxels added."""
    part = result.labels == label
    added = int(np.count_nonzero(part & ~labelmap.mask))
    labelmap.set_mask(labelmap.mask | part, f"Take back the {PART_NAMES[label]}")
    return added
