"""`load_ct`: choosing a series, and clear errors for paths that hold no usable CT."""

from __future__ import annotations

import pydicom
import pytest

from acetadesk.base.errors import LoadError
from acetadesk.imaging.load import load_ct

from .conftest import make_volume


def test_missing_path_and_empty_folder(tmp_path):
    with pytest.raises(LoadError, match="No such file or folder"):
        load_ct(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(LoadError, match="is empty"):
        load_ct(tmp_path / "empty")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "report.pdf").write_bytes(b"%PDF-1.4 nothing here")
    with pytest.raises(LoadError, match=r"No DICOM images .*1 files: 1 not DICOM"):
        load_ct(tmp_path / "docs")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(LoadError, match="neither a DICOM file nor"):
        load_ct(tmp_path / "notes.txt")


def test_no_usable_series_lists_what_was_found(write_series, tmp_path):
    root = tmp_path / "exam"
    write_series(make_volume(shape_kji=(2, 8, 8)), folder=root / "short", series_description="Two slices")
    _, files = write_series(folder=root / "gap", series_description="Gappy", series_number=2)
    files[4].unlink()
    with pytest.raises(LoadError) as exc:
        load_ct(root)
    msg = str(exc.value)
    assert msg.startswith(f"No usable CT series in {root}.")
    assert '[0] CT "Two slices", 2 images: refused: only 2 images' in msg
    assert '[1] CT "Gappy", 11 images: refused: missing slice' in msg


def test_choose_by_slices_uid_or_index(write_series, tmp_path):
    root = tmp_path / "exam"
    small, _ = write_series(make_volume(shape_kji=(4, 8, 8)), folder=root / "a", series_number=1)
    big, files = write_series(make_volume(shape_kji=(9, 8, 8)), folder=root / "b", series_number=2)
    _, mr = write_series(make_volume(shape_kji=(20, 8, 8)), folder=root / "c", series_number=3)
    for path in mr:
        ds = pydicom.dcmread(path)
        ds.Modality = "MR"
        ds.save_as(path)
    vol = load_ct(root)
    assert vol.same_grid(big)  # the CT with most slices, not the larger MR
    assert any("2 usable CT series" in w for w in vol.warnings)
    assert load_ct(root, series_uid="0").same_grid(small)
    uid = pydicom.dcmread(files[0]).SeriesInstanceUID
    assert load_ct(root, series_uid=uid).same_grid(big)
    named_mr = load_ct(root, series_uid="2")
    assert any("modality is MR" in w for w in named_mr.warnings)
    with pytest.raises(LoadError, match=r"No series '1\.2\.3' .*\[1\] CT"):
        load_ct(root, series_uid="1.2.3")


def test_single_dicom_file_loads_its_series(write_series, tmp_path):
    ct, files = write_series(folder=tmp_path / "exam")
    mr_vol, mr = write_series(make_volume(shape_kji=(20, 8, 8)), folder=tmp_path / "other")
    moved = []
    for path in mr:
        ds = pydicom.dcmread(path)
        ds.Modality = "MR"
        moved.append(tmp_path / "exam" / f"MR_{path.name}")
        ds.save_as(moved[-1])
    write_series(folder=tmp_path / "exam" / "sub")  # not searched for a single file
    assert load_ct(files[3]).same_grid(ct)
    assert load_ct(moved[5]).same_grid(mr_vol)  # the file's own series, though not CT
