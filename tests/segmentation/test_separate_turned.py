"""Separation that does not depend on how the patient lies or how the CT is stored (issue 24).

The real fractured pelvis (`001_pelvis_bone_only`) is turned by -15..+15 degrees about each patient
axis in 5 degree steps, and stored on oblique or flipped grids, resampled in the test at 2 mm (the
separation's own working grid is 1.6-2 mm, so the checks mean what they mean at full resolution).
Truth: the turned `001_LI` / `001_RI`. Each case keeps one side (the sides alternate) and checks
both: the kept hemipelvis (label 1) and the other one (label 4) each have Dice >= 0.98 against their
bone, and both fragments of the broken left hip bone stay with it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.separate import HEMIPELVIS, OTHER_HEMIPELVIS, SACRUM, separate_hemipelvis
from tests.segmentation.turned_pelvis import LEFT, RIGHT, dice, rotation_matrix, turned_case
from tests.segmentation.turned_pelvis import SACRUM as TRUE_SACRUM

SPACING_MM = 2.0
LOWER_HU = 250.0

ROTATIONS = [(axis, deg) for axis in "xyz" for deg in range(-15, 20, 5) if deg or axis == "x"]
GRIDS = {
    "oblique 10 deg about z": rotation_matrix("z", 10),
    "oblique 30 deg about z": rotation_matrix("z", 30),
    "oblique about x, y and z": rotation_matrix("x", 12)
    @ rotation_matrix("y", -9)
    @ rotation_matrix("z", 20),
    "flipped left-right and front-back": np.diag([-1.0, -1.0, 1.0]),
}


def _check(case, side: str) -> None:
    mask = case.volume.array >= LOWER_HU
    result = separate_hemipelvis(case.volume, mask, side)
    kept_bone, other_bone = (LEFT, RIGHT) if side == "left" else (RIGHT, LEFT)
    kept = dice(result.labels == HEMIPELVIS, (case.truth == kept_bone) & mask)
    other = dice(result.labels == OTHER_HEMIPELVIS, (case.truth == other_bone) & mask)
    assert kept >= 0.98, f"kept {side} hemipelvis: Dice {kept:.3f}"
    assert other >= 0.98, f"other hemipelvis: Dice {other:.3f}"
    assert (result.labels[(case.truth == TRUE_SACRUM) & mask] == SACRUM).mean() > 0.9
    left_label = HEMIPELVIS if side == "left" else OTHER_HEMIPELVIS
    for fragment in (1, 3):
        voxels = (case.fragments == fragment) & mask
        assert voxels.sum() > 2_000
        share = float((result.labels[voxels] == left_label).mean())
        assert share >= 0.99, f"fragment {fragment} of the left hip bone: {share:.3f} kept with it"
    assert not any("one side" in w for w in result.warnings)


@pytest.mark.slow
@pytest.mark.parametrize(("axis", "deg"), ROTATIONS, ids=[f"{a}{d:+d}" for a, d in ROTATIONS])
def test_turned_patient(shared_data: Path, axis: str, deg: int) -> None:
    """The anatomy turned about the patient's x (left), y (posterior) or z (superior) axis."""
    case = turned_case(shared_data / "pelvic-fracture-001", SPACING_MM, rotation_matrix(axis, deg))
    _check(case, "left" if (deg // 5) % 2 == 0 else "right")


@pytest.mark.slow
@pytest.mark.parametrize("grid", list(GRIDS))
def test_oblique_grid(shared_data: Path, grid: str) -> None:
    """The same anatomy stored on an oblique (or flipped) grid: the voxels turn, the patient does not."""
    case = turned_case(shared_data / "pelvic-fracture-001", SPACING_MM, grid_direction=GRIDS[grid])
    _check(case, "left" if list(GRIDS).index(grid) % 2 == 0 else "right")


@pytest.mark.slow
def test_voxels_as_stored_on_an_oblique_grid(shared_data: Path) -> None:
    """The straight voxels with a 30 degree direction matrix: the patient turned in LPS."""
    case = turned_case(shared_data / "pelvic-fracture-001", SPACING_MM)
    v = case.volume
    case.volume = Volume(v.array, v.spacing, v.origin, rotation_matrix("z", 30))
    _check(case, "right")
