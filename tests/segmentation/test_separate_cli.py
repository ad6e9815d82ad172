"""`acetadesk separate` and `filter --side`: bad input is one sentence, exit 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from acetadesk.cli import main


def test_head_ct_is_no_pelvis(shared_data: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "labels.nii.gz"
    status = main(
        [
            "separate",
            str(shared_data / "dicom-quirks" / "ge-gantry-tilt"),
            "--side",
            "left",
            "--out",
            str(out),
        ]
    )
    assert status == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no pelvis" in err and err.startswith("acetadesk: ")
    assert not out.exists()


def test_nothing_above_threshold(shared_data: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "labels.nii.gz"
    ct = shared_data / "pelvic-fracture-001" / "001_pelvis_bone_only.nii.gz"
    status = main(["separate", str(ct), "--side", "left", "--lower", "3000", "--out", str(out)])
    assert status == 2
    assert "--lower 3000 HU is no bone threshold" in capsys.readouterr().err
    assert not out.exists()


def test_wrong_label_suffix(tmp_path: Path, capsys) -> None:
    status = main(["separate", str(tmp_path), "--side", "left", "--out", str(tmp_path / "labels.stl")])
    assert status == 2
    assert "cannot write labels.stl" in capsys.readouterr().err


@pytest.mark.slow
def test_separate_writes_labels(shared_data: Path, tmp_path: Path, capsys) -> None:
    from acetadesk.imaging.files import read_volume_file

    out = tmp_path / "labels.nii.gz"
    ct = shared_data / "pelvic-fracture-001" / "001_pelvis_bone_only.nii.gz"
    assert main(["separate", str(ct), "--side", "left", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "kept the left hemipelvis" in printed and "sacrum/spine" in printed
    labels = read_volume_file(out).array
    assert set(map(int, set(labels.ravel().tolist()))) >= {0, 1, 3, 4}


def test_outputs_are_checked_before_the_work(shared_data: Path, tmp_path: Path, capsys, monkeypatch) -> None:
    """--report on a folder, --out in a folder this user may not write: one sentence, nothing written
    (issue 24: the label file was written before --report failed with a traceback)."""
    import acetadesk.segmentation.separate as separate_module

    def no_work(*args, **kwargs):
        raise AssertionError("the separation ran before the outputs were checked")

    monkeypatch.setattr(separate_module, "separate_hemipelvis", no_work)
    ct = shared_data / "totalseg-example" / "example_ct.nii.gz"
    out = tmp_path / "labels.nii.gz"
    report_dir = tmp_path / "a-folder"
    report_dir.mkdir()
    status = main(["separate", str(ct), "--side", "left", "--out", str(out), "--report", str(report_dir)])
    err = capsys.readouterr().err
    assert status == 2 and "--report" in err and "Traceback" not in err and err.count("\n") == 1, err
    assert not out.exists()
    assert main(["separate", str(ct), "--side", "left", "--out", str(out), "--report", str(out)]) == 2
    assert "different files" in capsys.readouterr().err
    assert main(["separate", str(ct), "--side", "left", "--out", str(ct)]) == 2
    assert "is the input" in capsys.readouterr().err


def test_an_unwritable_out_folder_is_said_first(
    shared_data: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    from tests.unprivileged import as_nobody

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    ct = shared_data / "totalseg-example" / "example_ct.nii.gz"
    with as_nobody(tmp_path, monkeypatch):
        status = main(["separate", str(ct), "--side", "left", "--out", str(locked / "labels.nii.gz")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "Permission denied" in err and str(locked) in err, err
    assert ".acetadesk-tmp" not in err and list(locked.iterdir()) == []


@pytest.mark.parametrize("command", ["separate", "filter"])
def test_hundredth_of_a_millimetre_voxels(shared_data: Path, tmp_path: Path, capsys, command: str) -> None:
    """0.01 mm voxels gave an IndexError in `separate` and `filter --side`."""
    import numpy as np
    import SimpleITK as sitk

    from acetadesk.imaging.files import read_volume_file
    from acetadesk.imaging.volume import Volume

    vol = read_volume_file(shared_data / "totalseg-example" / "example_ct.nii.gz", hu=True)
    tiny = Volume(np.ascontiguousarray(vol.array), (0.01, 0.01, 0.01), vol.origin, vol.direction)
    ct = tmp_path / "tiny.nii.gz"
    sitk.WriteImage(tiny.to_sitk(), str(ct))
    out = tmp_path / ("labels.nii.gz" if command == "separate" else "shell.stl")
    status = main([command, str(ct), "--side", "left", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2 and "Traceback" not in err, err
    assert "0.01 x 0.01 x 0.01 mm" in err.strip().splitlines()[-1]


@pytest.mark.parametrize("command", ["separate", "filter"])
def test_nan_bone_is_said_as_nan(shared_data: Path, tmp_path: Path, capsys, command: str) -> None:
    import numpy as np
    import SimpleITK as sitk

    from acetadesk.imaging.files import read_volume_file

    vol = read_volume_file(shared_data / "totalseg-example" / "example_ct.nii.gz", hu=True)
    arr = vol.array.astype(np.float32)
    arr[arr >= 250] = np.nan
    ct = tmp_path / "nan.mha"  # NIfTI stores NaN as 0; MetaImage keeps it
    sitk.WriteImage(vol.with_array(arr).to_sitk(), str(ct))
    out = tmp_path / ("labels.nii.gz" if command == "separate" else "shell.stl")
    status = main([command, str(ct), "--side", "left", "--out", str(out)])
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert status == 2 and "NaN (not a number)" in last, last
