"""Checks that a printed model and a plan belong together, before and after registration.

Distances are measured from the plan to the print, so a plan that is a small part of the print (a
1 micrometre cube against a 40 mm sphere) lies on the print everywhere and would "pass". Two checks
refuse such a pairing in one sentence:
- before registration, the sizes must agree (principal extents within `SIZE_RATIO_LIMIT`): a factor
  of 25.4 or 1000 is a unit mix-up, anything larger a wrong file;
- after registration, most of the printed surface must lie near the plan (`MIN_PRINTED_NEAR_SHARE`
  of its area within `near_distance_mm`), else the print holds much that the plan does not.
"""

from __future__ import annotations

import numpy as np

from acetadesk.base.errors import ValidationError
from acetadesk.validation.closest import SurfaceLocator
from acetadesk.validation.geometry import TriangleMesh, apply_matrix

SIZE_RATIO_LIMIT = 1.5
"""Largest ratio of the printed model's principal extents to the plan's (either way) for one pair."""

MIN_PRINTED_NEAR_SHARE = 0.5
"""Share of the printed surface (by area) that must lie near the plan after registration."""

NEAR_DISTANCE_FACTOR = 3.0
"""'Near' is this many times the tolerance (and at least `MIN_NEAR_MM`)."""

MIN_NEAR_MM = 2.0


def principal_extents(mesh: TriangleMesh) -> np.ndarray:
    """The model's extents along its principal axes, largest first (independent of its pose), mm."""
    v = mesh.vertices - mesh.vertices.mean(axis=0)
    if len(v) < 3:
        return np.zeros(3)
    _, vecs = np.linalg.eigh(np.cov(v.T))
    proj = v @ vecs
    return np.sort(proj.max(axis=0) - proj.min(axis=0))[::-1]


def check_sizes_match(planned: TriangleMesh, printed: TriangleMesh) -> None:
    """Refuse a pair whose sizes differ by more than `SIZE_RATIO_LIMIT` (ValidationError)."""
    a, b = principal_extents(planned), principal_extents(printed)
    if a[0] <= 0 or b[0] <= 0:
        raise ValidationError("The planned or the printed model has no extent; check the files.")
    ratio = b[0] / a[0]
    if not (1 / SIZE_RATIO_LIMIT <= ratio <= SIZE_RATIO_LIMIT):
        hint = (
            " (a factor near 25.4 or 1000: one file is in inches or metres, not mm)"
            if any(abs(r / f - 1) < 0.05 for r in (ratio, 1 / ratio) for f in (25.4, 1000.0, 10.0))
            else ""
        )
        raise ValidationError(
            f"The printed model ({_size(b)} mm) and the plan ({_size(a)} mm) differ in size by a factor "
            f"of {max(ratio, 1 / ratio):.3g}{hint}: they are not a print and its plan. Check that "
            "--planned and --printed name the same case, in mm."
        )


def check_printed_near_plan(
    planned: TriangleMesh, printed: TriangleMesh, to_printed: np.ndarray, tolerance_mm: float
) -> float:
    """Share of the printed surface near the registered plan; ValidationError when it is too small."""
    plan_in_print = TriangleMesh(apply_matrix(to_printed, planned.vertices), planned.faces)
    near = max(NEAR_DISTANCE_FACTOR * tolerance_mm, MIN_NEAR_MM)
    d = SurfaceLocator(plan_in_print).query(printed.vertices).distances
    area = printed.vertex_areas()
    share = float(area[d <= near].sum() / max(area.sum(), 1e-12))
    if share < MIN_PRINTED_NEAR_SHARE:
        raise ValidationError(
            f"Only {100 * share:.0f}% of the printed surface lies within {near:g} mm of the plan after "
            "alignment: the print holds much that the plan does not, so they are not a print and its "
            "plan. Check that --planned and --printed name the same case."
        )
    return share


def _size(extents: np.ndarray) -> str:
    return " x ".join(f"{e:.3g}" for e in extents)
