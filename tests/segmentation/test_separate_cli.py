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
