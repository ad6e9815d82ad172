"""Separating one hemipelvis from femur, sacrum and the other side (issue 10).

Phantom cases build a smaller phantom (1 mm, the hip and sacrum region) with analytic truth; real
cases use ../shared/data. All of them take tens of seconds on a loaded 2-core machine: `slow`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.sample.phantom import PhantomGeometry, PhantomSpec, phantom_with_truth
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.segmentation.separate import (
    FEMUR,
    HEMIPELVIS,
    OTHER,
    OTHER_HEMIPELVIS,
    SACRUM,
    apply_separation,
    separate_hemipelvis,
    take_back,
)

LOWER_HU = 250.0


def _phantom(geometry: PhantomGeometry, screw: bool = False) -> tuple[Volume, np.ndarray]:
    spec = PhantomSpec(spacing=(1.0, 1.0, 1.0), z_range=(-70.0, 112.0), geometry=geometry, screw=screw)
    vol, parts, _ = phantom_with_truth(spec)
    return vol, parts


def _shares(result, truth: np.ndarray, mask: np.ndarray) -> dict[int, float]:
    """Share of each true part's segmented voxels that ended up in the kept hemipelvis."""
    kept = result.hemipelvis
    return {
        lab: float((kept & (truth == lab) & mask).sum() / ((truth == lab) & mask).sum()) for lab in (1, 2, 3)
    }


@pytest.mark.slow
@pytest.mark.parametrize("gap_mm", [1.5, 2.0, 3.0])
def test_phantom_joint_gaps(gap_mm: float) -> None:
    geo = PhantomGeometry(head_radius=28.0 - gap_mm, si_gap_mm=gap_mm)
    vol, truth = _phantom(geo)
    mask = vol.array >= LOWER_HU
    result = separate_hemipelvis(vol, mask, "right")
    share = _shares(result, truth, mask)
    assert share[HEMIPELVIS] > 0.99
    assert share[2] < 0.01  # femoral head left in the hemipelvis
    assert share[3] < 0.01  # sacrum left in the hemipelvis
    assert result.femoral_head_mm is not None
    assert abs(result.femoral_head_mm[3] - geo.head_radius) < 1.5
    assert result.part(FEMUR).volume_cm3 > 50 and result.part(SACRUM).volume_cm3 > 30


@pytest.mark.slow
def test_phantom_head_pushed_into_fractured_cup() -> None:
    """The head touches the cup over a patch (pushed 1 mm past the 2.5 mm cartilage gap)."""
    geo = PhantomGeometry(head_shift_mm=3.5)
    vol, truth = _phantom(geo)
    mask = vol.array >= LOWER_HU
    result = separate_hemipelvis(vol, mask, "right")
    share = _shares(result, truth, mask)
    assert share[HEMIPELVIS] > 0.99
    assert share[2] < 0.01 and share[3] < 0.01


@pytest.mark.slow
def test_phantom_screw_in_the_neck() -> None:
    vol, truth = _phantom(PhantomGeometry(), screw=True)
    mask = vol.array >= LOWER_HU
    result = separate_hemipelvis(vol, mask, "right")
    share = _shares(result, truth, mask)
    assert share[HEMIPELVIS] > 0.99
    assert share[2] < 0.01 and share[3] < 0.01
    assert (result.labels[vol.array > 2500] == OTHER).all()
    assert any("metal" in w and "femoral head" in w for w in result.warnings)


@pytest.mark.slow
def test_phantom_wrong_side_is_refused() -> None:
    vol, _ = _phantom(PhantomGeometry())
    with pytest.raises(SegmentationError, match="only the patient's right hemipelvis"):
        separate_hemipelvis(vol, vol.array >= LOWER_HU, "left")


def test_empty_segmentation_is_refused() -> None:
    vol = Volume(np.zeros((8, 8, 8), dtype=np.int16), spacing=(1.0, 1.0, 1.0))
    with pytest.raises(SegmentationError, match="empty"):
        separate_hemipelvis(vol, np.zeros((8, 8, 8), dtype=bool), "left")


def test_small_bone_is_no_pelvis() -> None:
    arr = np.full((40, 40, 40), -1000, dtype=np.int16)
    arr[10:30, 10:30, 10:30] = 800
    arr[12:28, 12:28, 12:28] = 0  # a hollow box: no solid block, and too small
    vol = Volume(arr, spacing=(1.0, 1.0, 1.0))
    with pytest.raises(SegmentationError, match="too small for a pelvis"):
        separate_hemipelvis(vol, arr >= LOWER_HU, "left")


def test_side_must_be_left_or_right() -> None:
    vol = Volume(np.zeros((8, 8, 8), dtype=np.int16), spacing=(1.0, 1.0, 1.0))
    with pytest.raises(SegmentationError, match="left' or 'right"):
        separate_hemipelvis(vol, np.ones((8, 8, 8), dtype=bool), "up")


def _read(path: Path):
    from acetadesk.imaging.files import read_volume_file

    return read_volume_file(path, hu=True)


@pytest.fixture(scope="module")
def fractured_pelvis(shared_data: Path):
    import SimpleITK as sitk

    folder = shared_data / "pelvic-fracture-001"
    vol = _read(folder / "001_pelvis_bone_only.nii.gz")
    truth = {
        n: sitk.GetArrayFromImage(sitk.ReadImage(str(folder / f"001_{n}.nii.gz"))) != 0
        for n in ("LI", "RI", "SA")
    }
    fragments = sitk.GetArrayFromImage(sitk.ReadImage(str(folder / "001_LI_mask.nii.gz")))
    return vol, truth, fragments


@pytest.mark.slow
@pytest.mark.parametrize(("side", "bone"), [("left", "LI"), ("right", "RI")])
def test_real_fractured_pelvis(fractured_pelvis, side: str, bone: str) -> None:
    """Dice >= 0.98 against the thresholded hip bone; every fragment of the broken left one kept whole."""
    vol, truth, fragments = fractured_pelvis
    mask = vol.array >= LOWER_HU
    result = separate_hemipelvis(vol, mask, side)
    kept = result.hemipelvis
    hip = truth[bone] & mask
    dice = 2 * (kept & hip).sum() / (kept.sum() + hip.sum())
    assert dice >= 0.98
    other = truth["RI" if bone == "LI" else "LI"] & mask
    assert (result.labels[other] == OTHER_HEMIPELVIS).mean() > 0.98
    assert (result.labels[truth["SA"] & mask] == SACRUM).mean() > 0.95
    if bone == "LI":
        for label in (1, 3):
            fragment = (fragments == label) & mask
            assert fragment.sum() > 10_000
            assert kept[fragment].all(), f"fragment {label} not kept whole"


@pytest.mark.slow
def test_real_fractured_pelvis_one_undo_step(fractured_pelvis) -> None:
    vol, _, _ = fractured_pelvis
    labelmap = LabelMap(vol, vol.array >= LOWER_HU)
    before = labelmap.voxel_count
    result = separate_hemipelvis(vol, labelmap.mask, "left")
    apply_separation(labelmap, result)
    assert labelmap.voxel_count == result.part(HEMIPELVIS).voxels < before
    added = take_back(labelmap, result, SACRUM)
    assert added == result.part(SACRUM).voxels
    labelmap.undo()
    labelmap.undo()
    assert labelmap.voxel_count == before


@pytest.mark.slow
@pytest.mark.parametrize("side", ["left", "right"])
def test_real_abdomen_pelvis_ct(shared_data: Path, side: str) -> None:
    """The whole abdomen and pelvis at 3 mm: a hemipelvis of plausible size, sacrum and spine apart."""
    vol = _read(shared_data / "totalseg-example" / "example_ct.nii.gz")
    mask = vol.array >= LOWER_HU
    result = separate_hemipelvis(vol, mask, side)
    assert 100 < result.part(HEMIPELVIS).volume_cm3 < 250
    assert result.femoral_head_mm is not None  # the head in its cup was found and removed
    head = np.asarray(result.femoral_head_mm[:3])
    assert (head[0] > 0) == (side == "left")
    assert 17 <= result.femoral_head_mm[3] <= 30
    assert result.part(FEMUR).volume_cm3 > 40
    assert result.part(SACRUM).volume_cm3 > 80
    assert result.part(OTHER_HEMIPELVIS).volume_cm3 > 100
    assert (result.labels[vol.array > 2500] == OTHER).all()
    if side == "left":
        assert any("metal" in w for w in result.warnings)
