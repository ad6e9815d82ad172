"""Sanity before "kept" (issue 24): one side in view, no pelvis at all, nonsense input.

Each case is made in the test from the shared CTs: a lone hip bone (`001_RI`, `001_LI`), one half of
the TotalSegmentator CT (hip bone with its femoral head, half a sacrum), that CT above the pelvis
(lumbar spine and lower ribs: a stand-in for a chest CT), the head CTs, an all-bone cube, a
threshold of -2000 HU, 50 mm and 0.01 mm voxels. The right side is kept or refused with a sentence
that names the side in view; everything else is one sentence, exit 2, no file written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

from acetadesk.cli import main
from acetadesk.imaging.files import read_volume_file
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.separate import HEMIPELVIS


def _write(volume: Volume, path: Path) -> Path:
    sitk.WriteImage(volume.to_sitk(), str(path))
    return path


def _lone_hip_bone(shared_data: Path, name: str, out: Path) -> Path:
    """`001_RI` or `001_LI` alone (air around it) at 2 mm."""
    img = sitk.ReadImage(str(shared_data / "pelvic-fracture-001" / f"001_{name}.nii.gz"), sitk.sitkInt16)
    arr = sitk.GetArrayFromImage(img)
    arr[arr == 0] = -1000
    hu = sitk.GetImageFromArray(arr)
    hu.CopyInformation(img)
    size = [int(n * s / 2.0) for n, s in zip(img.GetSize(), img.GetSpacing(), strict=True)]
    small = sitk.Resample(
        hu,
        size,
        sitk.Transform(),
        sitk.sitkLinear,
        img.GetOrigin(),
        (2.0, 2.0, 2.0),
        img.GetDirection(),
        -1000,
    )
    sitk.WriteImage(small, str(out))
    return out


@pytest.fixture(scope="module")
def abdomen(shared_data: Path):
    """The TotalSegmentator CT (3 mm, both hips with their femoral heads)."""
    return read_volume_file(shared_data / "totalseg-example" / "example_ct.nii.gz", hu=True)


def _run(capsys, *args: str) -> tuple[int, str, str]:
    status = main(["separate", *args])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _refused(capsys, out: Path, *args: str) -> str:
    status, _, err = _run(capsys, *args, "--out", str(out))
    lines = [line for line in err.strip().splitlines() if line.startswith("acetadesk: ")]
    assert status == 2, err
    assert len(lines) == 1 and "Traceback" not in err
    assert not out.exists()
    return lines[0]


@pytest.mark.slow
@pytest.mark.parametrize(("bone", "in_view"), [("RI", "right"), ("LI", "left")])
def test_lone_hip_bone_keeps_its_own_side_or_names_it(shared_data, tmp_path, capsys, bone, in_view) -> None:
    ct = _lone_hip_bone(shared_data, bone, tmp_path / "lone.nii.gz")
    other = "left" if in_view == "right" else "right"
    message = _refused(capsys, tmp_path / "wrong.nii.gz", str(ct), "--side", other)
    assert f"only the patient's {in_view} hemipelvis" in message and f"choose the {in_view} side" in message
    out = tmp_path / "labels.nii.gz"
    status, printed, err = _run(capsys, str(ct), "--side", in_view, "--out", str(out))
    assert status == 0, err
    assert f"kept the {in_view} hemipelvis" in printed
    labels = read_volume_file(out)
    kept = np.argwhere(labels.array == HEMIPELVIS)
    centroid = labels.index_to_physical(kept[:, ::-1].mean(axis=0))
    truth = read_volume_file(ct, hu=True)
    bone_x = truth.index_to_physical(np.argwhere(truth.array >= 250)[:, ::-1].mean(axis=0))[0]
    assert abs(centroid[0] - bone_x) < 5.0  # the kept bone is the bone in view


@pytest.mark.slow
@pytest.mark.parametrize("in_view", ["right", "left"])
def test_half_a_pelvis_with_its_femur(abdomen, tmp_path, capsys, in_view) -> None:
    """One half of the abdomen CT (cut 6 mm off the midline): the side in view, or a refusal."""
    vol = abdomen
    x = vol.index_to_physical(
        np.stack(
            [np.arange(vol.array.shape[2]), np.zeros(vol.array.shape[2]), np.zeros(vol.array.shape[2])],
            axis=1,
        )
    )[:, 0]
    keep = x < -6.0 if in_view == "right" else x > 6.0  # LPS: the patient's right is -x
    cols = np.flatnonzero(keep)
    half = Volume(
        np.ascontiguousarray(vol.array[:, :, cols[0] : cols[-1] + 1]),
        vol.spacing,
        vol.index_to_physical(np.array([cols[0], 0, 0], dtype=float)),
        vol.direction,
    )
    ct = _write(half, tmp_path / "half.nii.gz")
    other = "left" if in_view == "right" else "right"
    message = _refused(capsys, tmp_path / "wrong.nii.gz", str(ct), "--side", other)
    assert f"only the patient's {in_view} hemipelvis" in message
    status, printed, err = _run(capsys, str(ct), "--side", in_view, "--out", str(tmp_path / "ok.nii.gz"))
    assert status == 0, err
    assert f"kept the {in_view} hemipelvis" in printed


@pytest.mark.slow
def test_abdomen_above_the_pelvis_is_no_pelvis(abdomen, tmp_path, capsys) -> None:
    """Lumbar spine and lower ribs (a stand-in for a chest CT): symmetric bone, no hip joint."""
    vol = abdomen
    top = 64  # slices above the iliac crests (the hip bones end at slice 60)
    part = Volume(
        np.ascontiguousarray(vol.array[top:]),
        vol.spacing,
        vol.index_to_physical(np.array([0, 0, top], dtype=float)),
        vol.direction,
    )
    ct = _write(part, tmp_path / "spine.nii.gz")
    message = _refused(capsys, tmp_path / "labels.nii.gz", str(ct), "--side", "left")
    assert "no pelvis" in message


@pytest.mark.parametrize("series", ["ge-gantry-tilt", "philips-exam/S2010"])
def test_head_cts_are_no_pelvis(shared_data, tmp_path, capsys, series) -> None:
    ct = shared_data / "dicom-quirks" / series
    message = _refused(capsys, tmp_path / "labels.nii.gz", str(ct), "--side", "right")
    assert "no pelvis" in message or "not a pelvis" in message


def test_all_bone_cube(tmp_path, capsys) -> None:
    cube = _write(
        Volume(np.full((60, 60, 60), 800, dtype=np.int16), (2.0, 2.0, 2.0)), tmp_path / "cube.nii.gz"
    )
    assert "solid block" in _refused(capsys, tmp_path / "labels.nii.gz", str(cube), "--side", "left")


def test_threshold_below_air(shared_data, tmp_path, capsys) -> None:
    ct = shared_data / "totalseg-example" / "example_ct.nii.gz"
    message = _refused(capsys, tmp_path / "labels.nii.gz", str(ct), "--side", "left", "--lower", "-2000")
    assert "--lower" in message or "solid block" in message


@pytest.mark.parametrize("spacing", [50.0, 0.01])
def test_absurd_voxel_sizes(abdomen, tmp_path, capsys, spacing: float) -> None:
    vol = abdomen
    odd = Volume(vol.array, (spacing,) * 3, vol.origin, vol.direction)
    ct = _write(odd, tmp_path / "odd.nii.gz")
    message = _refused(capsys, tmp_path / "labels.nii.gz", str(ct), "--side", "left")
    assert f"{spacing:g} x {spacing:g} x {spacing:g} mm" in message
