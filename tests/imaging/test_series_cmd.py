"""`acetadesk series PATH` through the real command line."""

from __future__ import annotations

import pytest

from acetadesk.cli import main

from .conftest import PATIENT, make_volume


def test_lists_series_without_identity(write_series, tmp_path, capsys):
    root = tmp_path / "exam"
    write_series(folder=root / "ct", series_description="Pelvis 1mm", series_number=3)
    _, files = write_series(
        make_volume(shape_kji=(6, 8, 8)), folder=root / "gap", series_description="Broken", series_number=4
    )
    files[2].unlink()
    assert main(["series", str(root)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0] == f"2 series under {root} (1 usable CT volume):"
    assert lines[2].split()[:6] == ["0", "3", "CT", "Pelvis", "1mm", "12"]
    assert "0.800 x 0.900 x 2.00" in lines[2] and lines[2].endswith("yes")
    assert "Broken" in lines[3] and "no: missing slice" in lines[3] and "gap" in lines[3]
    for secret in (PATIENT.name, PATIENT.patient_id):
        assert secret not in out

    assert main(["series", str(root), "--show-patient"]) == 0
    out = capsys.readouterr().out
    assert f"patient: {PATIENT.name}  ID: {PATIENT.patient_id}" in out


@pytest.mark.parametrize("make", ["missing", "empty"])
def test_bad_folder_is_one_line_error(tmp_path, capsys, make):
    target = tmp_path / make
    if make == "empty":
        target.mkdir()
    assert main(["series", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("acetadesk: ") and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize("name", ["ct.nii.gz", "ct.nii", "ct.nrrd", "ct.mha"])
def test_a_volume_file_is_sent_to_filter(tmp_path, capsys, name):
    volume = tmp_path / name
    volume.write_bytes(b"not read: the name says what it is")
    assert main(["series", str(volume)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"acetadesk: {name} is a volume file, not a DICOM folder")
    assert f"acetadesk filter {volume}" in err and "window" in err


def test_another_file_asks_for_its_folder(write_series, tmp_path, capsys):
    _, files = write_series(folder=tmp_path / "ct")  # a real DICOM file: its folder is not scanned
    assert main(["series", str(files[0])]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == (
        f"acetadesk: {files[0].name} is a file: give the folder that holds the "
        f"DICOM series (e.g. {files[0].resolve().parent}).\n"
    )
