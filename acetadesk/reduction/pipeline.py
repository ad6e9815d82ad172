"""A CT's reduction end to end: separate the sides, find the symmetry plane, mirror, register.

Used by `acetadesk reduce`, the window's Reduce step (through `tasks/reduce_task.py`) and the bench.
The fragments are taken at the same threshold as the template (fragment voxels below `lower_hu`
are dropped), so that both surfaces are the bone's surface at one HU.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from acetadesk.base.errors import ReductionError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import mirror
from acetadesk.reduction.reduce import Reduction, fragment_labels, part, reduce_fragments
from acetadesk.reduction.surfaces import WORKING_SPACING_MM
from acetadesk.segmentation.separate import HEMIPELVIS, OTHER_HEMIPELVIS, SACRUM, separate_hemipelvis
from acetadesk.segmentation.threshold import BONE_LOWER_HU, threshold_mask

MIN_OTHER_SIDE_CM3 = 50.0


@dataclass
class CtReduction:
    """The reduction of one CT: the fragments (at the threshold), the other side, the plane, the result."""

    fragments: np.ndarray
    other: np.ndarray
    plane: mirror.Plane
    symmetry_score_mm: float
    reduction: Reduction
    side: str
    lower_hu: float
    timings_s: dict[str, float] = field(default_factory=dict)


def check_fragment_file(fragments: Volume, ct: Volume) -> np.ndarray:
    """The fragment labels, if they lie on the CT's grid and hold a fragment; one sentence otherwise."""
    if not fragments.same_grid(ct, tol=1e-3):
        raise ReductionError(
            f"the fragment file's grid ({' x '.join(str(n) for n in fragments.shape_ijk)} voxels) is not the "
            f"CT's ({' x '.join(str(n) for n in ct.shape_ijk)}); make the fragments on this CT"
        )
    fragment_labels(fragments.array)
    return fragments.array


def reduce_ct(
    ct: Volume,
    fragments: np.ndarray,
    side: str,
    lower_hu: float = BONE_LOWER_HU,
    task: Task | None = None,
    separation: tuple[np.ndarray, float] | None = None,
) -> CtReduction:
    """Separate both hemipelves, mirror the other one across the symmetry plane, register the fragments.

    `separation`: the labels (`segmentation.separate`'s 1-5 on the CT grid) and midline (x, mm) of a
    separation made already (the window's Segment step) for this side: not made again."""
    task = task or Task()
    timings: dict[str, float] = {}
    if fragments.shape != ct.array.shape:
        raise ReductionError("the fragment labels do not lie on the CT's grid; make the fragments on this CT")
    present = fragment_labels(fragments)
    t0 = time.perf_counter()
    bone = threshold_mask(ct, lower_hu)
    if separation is None:
        sep = separate_hemipelvis(ct, bone, side, task=part(task, "separate", 0.0, 1.0))
        sep_labels, midline_x_mm = sep.labels, sep.midline_x_mm
    else:
        sep_labels, midline_x_mm = separation
        if sep_labels.shape != ct.array.shape:
            raise ReductionError("the separation does not lie on the CT's grid; separate the sides again")
        task.report("separate", 1.0)
    timings["separation"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    frag = np.where(bone, fragments, 0).astype(np.int16)
    in_frag = fragments > 0
    other = (sep_labels == OTHER_HEMIPELVIS) & ~in_frag
    vox_cm3 = ct.voxel_volume_mm3 / 1000.0
    if np.count_nonzero(other) * vox_cm3 < MIN_OTHER_SIDE_CM3:
        raise ReductionError(
            f"there is no other hemipelvis in view to mirror (the {side} side is the only one); "
            "the mirror template needs a CT with both sides of the pelvis"
        )
    on_other = np.count_nonzero(in_frag & (sep_labels == OTHER_HEMIPELVIS))
    if on_other > 0.5 * np.count_nonzero(in_frag):
        wrong = "left" if side == "right" else "right"
        raise ReductionError(f"the fragments lie on the patient's {wrong} side; give --side {wrong}")
    for k in present:
        if not (frag == k).any():
            raise ReductionError(
                f"fragment {k} holds no bone above {lower_hu:g} HU; lower --lower or merge it"
            )
    both = np.isin(sep_labels, (HEMIPELVIS, SACRUM, OTHER_HEMIPELVIS)) | (frag > 0)
    task.report("symmetry", 0.0)
    plane, score = mirror.symmetry_plane(both, ct, mirror.midline_plane(midline_x_mm))
    del both
    timings["symmetry"] = time.perf_counter() - t0
    task.report("symmetry", 1.0)
    t0 = time.perf_counter()
    template = mirror.template_surface(other, ct, plane, WORKING_SPACING_MM)
    sub = part(task, "reduce", 0.0, 1.0)
    result = reduce_fragments(frag, ct, other, plane.reflection(), task=sub, template_surface=template)
    result.plane = plane.report()
    timings["reduction"] = time.perf_counter() - t0
    return CtReduction(frag, other, plane, score, result, side, lower_hu, timings)
