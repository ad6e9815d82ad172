"""`acetadesk series PATH` through the real command line."""

from __future__ import annotations

import pydicom
import pytest
from pydicom.uid import MRImageStorage, PositronEmissionTomographyImageStorage

from acetadesk.base.errors import LoadError
from acetadesk.cli import main
from acetadesk.imaging.load import load_ct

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


def _retag(files: list, modality: str, sop_class: str) -> None:
    """Make a written CT series another modality, as a PET/CT or MR scanner would store it."""
    for path in files:
        ds = pydicom.dcmread(path)
        ds.Modality = modality
        ds.SOPClassUID = ds.file_meta.MediaStorageSOPClassUID = sop_class
        ds.save_as(path)


def test_pet_and_mr_are_listed_as_not_ct_and_never_chosen(write_series, tmp_path, capsys):
    root = tmp_path / "petct"
    ct, _ = write_series(make_volume(shape_kji=(6, 8, 8)), folder=root / "ct", series_number=1)
    _, pet = write_series(
        make_volume(shape_kji=(20, 8, 8)), folder=root / "pet", series_description="PET AC", series_number=2
    )
    _retag(pet, "PT", PositronEmissionTomographyImageStorage)
    _, mr = write_series(
        make_volume(shape_kji=(16, 8, 8)), folder=root / "mr", series_description="T1", series_number=3
    )
    _retag(mr, "MR", MRImageStorage)

    assert main(["series", str(root)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"3 series under {root} (1 usable CT volume):"
    assert lines[2].split()[2] == "CT" and lines[2].endswith("  yes")
    assert lines[3].split()[2] == "PT" and lines[3].endswith("  no: PT, not a CT")
    assert lines[4].split()[2] == "MR" and lines[4].endswith("  no: MR, not a CT")

    vol = load_ct(root)  # the CT, though the PET and the MR have more slices
    assert vol.same_grid(ct) and not any("usable CT series" in w for w in vol.warnings)

    (root / "ct").rename(tmp_path / "ct-elsewhere")
    with pytest.raises(LoadError) as exc:
        load_ct(root)
    assert str(exc.value).startswith(f"No usable CT series in {root}.")
    assert '"PET AC", 20 images: refused: PT, not a CT' in str(exc.value)


def test_shared_petct_example_is_its_ct_part(shared_data, capsys):
    folder = shared_data / "totalseg-example/example_ct_dicom"  # the CT of a Siemens PET/CT
    modalities = {pydicom.dcmread(p, stop_before_pixels=True).Modality for p in folder.iterdir()}
    assert modalities == {"CT"}
    assert main(["series", str(folder)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("(1 usable CT volume):") and lines[2].endswith("  yes")
