"""Headers that lie (issue 12): spacing not finite and positive, sizes beyond memory, a missing .raw,
negative PixelSpacing, a zero orientation vector, unreadable files; each refused in one sentence."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk

from acetadesk.base.errors import LoadError
from acetadesk.imaging.dicom import scan_folder
from acetadesk.imaging.dicom_write import write_dicom_series
from acetadesk.imaging.files import read_volume_file
from acetadesk.imaging.load import load_ct
from acetadesk.imaging.volume import Volume
from tests.unprivileged import as_nobody

REPO = Path(__file__).resolve().parents[2]
BAD_SPACINGS = [0.0, float("nan"), -1.0, float("inf")]


def _small_image() -> sitk.Image:
    img = sitk.GetImageFromArray(np.full((4, 5, 6), 100, np.int16))
    img.SetSpacing((0.5, 1.0, 2.0))
    return img


def _nifti_with_pixdim(path: Path, axis: int, value: float) -> Path:
    """A NIfTI-1 file whose pixdim[axis + 1] is `value` (ITK would read it as 1.0 mm)."""
    sitk.WriteImage(_small_image(), str(path.with_suffix(".tmp.nii")))
    raw = bytearray(path.with_suffix(".tmp.nii").read_bytes())
    struct.pack_into("<f", raw, 76 + 4 * (axis + 1), value)
    path.write_bytes(bytes(raw))
    return path


def _text_header_with(path: Path, old: bytes, new: bytes) -> Path:
    sitk.WriteImage(_small_image(), str(path.with_name("ok" + path.suffix)))
    data = path.with_name("ok" + path.suffix).read_bytes()
    assert old in data
    path.write_bytes(data.replace(old, new, 1))
    return path


@pytest.mark.parametrize("value", BAD_SPACINGS)
@pytest.mark.parametrize("axis", [0, 2])
def test_nifti_spacing_not_finite_and_positive_is_refused_with_file_and_axis(tmp_path, axis, value):
    path = _nifti_with_pixdim(tmp_path / "ct.nii", axis, value)
    with pytest.raises(LoadError) as exc:
        read_volume_file(path, hu=True)
    text = str(exc.value)
    assert "ct.nii" in text and "spacing" in text
    assert ("x (i" if axis == 0 else "z (k") in text


@pytest.mark.parametrize("value", [b"0", b"nan", b"-1"])
def test_metaimage_spacing_not_positive_is_refused(tmp_path, value):
    path = _text_header_with(tmp_path / "ct.mha", b"ElementSpacing = 0.5", b"ElementSpacing = " + value)
    with pytest.raises(LoadError, match=r"ct\.mha declares a voxel spacing of .* along x \(i"):
        read_volume_file(path, hu=True)


@pytest.mark.parametrize("value", [b"0", b"nan"])
def test_nrrd_spacing_not_positive_is_refused(tmp_path, value):
    path = _text_header_with(tmp_path / "ct.nrrd", b"(0.5,0,0)", b"(" + value + b",0,0)")
    with pytest.raises(LoadError, match=r"ct\.nrrd declares a voxel spacing of .* along x \(i"):
        read_volume_file(path, hu=True)


def test_a_good_file_of_each_format_still_reads(tmp_path):
    for suffix in (".nii", ".nii.gz", ".nrrd", ".mha", ".mhd"):
        path = tmp_path / f"good{suffix}"
        sitk.WriteImage(_small_image(), str(path))
        assert read_volume_file(path).spacing == (0.5, 1.0, 2.0)


def test_mhd_without_its_raw_names_the_missing_file(tmp_path):
    path = tmp_path / "scan.mhd"
    sitk.WriteImage(_small_image(), str(path))
    raw = next(tmp_path.glob("scan.*raw"))
    raw.unlink()
    with pytest.raises(LoadError) as exc:
        read_volume_file(path)
    assert raw.name in str(exc.value) and "missing" in str(exc.value)
    assert "damaged" not in str(exc.value)


@pytest.mark.parametrize("suffix", [".nii", ".mha", ".nrrd"])
def test_a_declared_size_beyond_memory_is_refused_before_reading(tmp_path, suffix, monkeypatch):
    """The header claims 60000 x 60000 x 60000 voxels; the file holds a few bytes."""
    path = tmp_path / f"huge{suffix}"
    if suffix == ".nii":
        sitk.WriteImage(_small_image(), str(path))
        raw = bytearray(path.read_bytes())
        struct.pack_into("<3h", raw, 42, 30000, 30000, 30000)
        path.write_bytes(bytes(raw))
    elif suffix == ".mha":
        _text_header_with(path, b"DimSize = 6 5 4", b"DimSize = 60000 60000 60000")
    else:
        _text_header_with(path, b"sizes: 6 5 4", b"sizes: 60000 60000 60000")
    called = []
    monkeypatch.setattr(sitk, "ReadImage", lambda *a, **k: called.append(a))
    with pytest.raises(LoadError, match=r"huge\.\w+ declares .* voxels, which needs about .* of memory"):
        read_volume_file(path)
    assert not called  # refused from the header, before any voxel was allocated


# --- DICOM ----------------------------------------------------------------------------------------


def _series(tmp_path: Path, n: int = 6) -> list[Path]:
    vol = Volume(np.full((n, 16, 16), 300, np.int16), (0.7, 0.7, 1.5), (0.0, 0.0, 0.0))
    return write_dicom_series(vol, tmp_path / "dcm")


def _edit(files: list[Path], **tags) -> None:
    for f in files:
        ds = pydicom.dcmread(f)
        for k, v in tags.items():
            setattr(ds, k, v)
        ds.save_as(f)


def test_negative_pixel_spacing_is_called_negative_not_different(tmp_path):
    files = _series(tmp_path)
    _edit(files, PixelSpacing=[-0.7, -0.7])
    with pytest.raises(LoadError) as exc:
        load_ct(tmp_path / "dcm")
    assert "zero or negative" in str(exc.value) and "different PixelSpacing" not in str(exc.value)


def test_zero_orientation_vector_is_one_refused_series_not_a_stack_per_slice(tmp_path):
    files = _series(tmp_path, n=8)
    _edit(files, ImageOrientationPatient=[0, 0, 0, 0, 1, 0])
    scan = scan_folder(tmp_path / "dcm")
    assert len(scan.series) == 1
    assert "zero vector" in scan.series[0].reason
    with pytest.raises(LoadError, match="zero vector"):
        load_ct(tmp_path / "dcm")


def test_rle_series_declaring_60000_pixels_square_is_refused_at_discovery(tmp_path, capfd):
    from pydicom.uid import RLELossless

    files = _series(tmp_path)
    for f in files:
        ds = pydicom.dcmread(f)
        ds.compress(RLELossless)
        ds.Rows = ds.Columns = 60000
        ds.save_as(f)
    scan = scan_folder(tmp_path / "dcm")
    assert len(scan.series) == 1 and not scan.series[0].is_volume
    assert "60000 x 60000" in scan.series[0].reason and "memory" in scan.series[0].reason
    with pytest.raises(LoadError, match="memory"):
        load_ct(tmp_path / "dcm")
    assert "Traceback" not in capfd.readouterr().err


def _series_readable_by_all(tmp_path: Path) -> list[Path]:
    files = _series(tmp_path)
    for p in (tmp_path, tmp_path / "dcm", *files):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return files


def test_an_unreadable_slice_is_permission_denied_naming_file_and_user(tmp_path, monkeypatch, capsys):
    from acetadesk.base.files_atomic import current_user
    from acetadesk.cli import main

    files = _series_readable_by_all(tmp_path)
    files[2].chmod(0o000)
    for command in (
        ["series", str(tmp_path / "dcm")],
        ["filter", str(tmp_path / "dcm"), "--out", str(tmp_path / "home" / "x.stl")],
    ):
        with as_nobody(tmp_path, monkeypatch):
            user = current_user()
            status = main(command)
        err = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and len(err) == 1
        assert "Permission denied" in err[0] and files[2].name in err[0] and f"user {user}" in err[0]
        assert "missing slice" not in err[0]


def test_an_unreadable_folder_is_permission_denied_not_empty(tmp_path, monkeypatch, capsys):
    from acetadesk.cli import main

    folder = tmp_path / "locked"
    folder.mkdir()
    tmp_path.chmod(0o755)
    _series(folder)
    folder.chmod(0o000)
    with as_nobody(tmp_path, monkeypatch):
        status = main(["filter", str(folder), "--out", str(tmp_path / "home" / "x.stl")])
    err = capsys.readouterr().err
    assert status == 2 and "Permission denied" in err and "empty" not in err


def test_itk_warnings_stay_off_the_terminal(tmp_path):
    """A NIfTI whose pixdim disagrees with its sform makes ITK print a WARNING block to stderr."""
    path = tmp_path / "odd.nii"
    sitk.WriteImage(_small_image(), str(path))
    raw = bytearray(path.read_bytes())
    struct.pack_into("<f", raw, 76 + 4, 0.7)  # pixdim[1] 0.7, sform still 0.5
    path.write_bytes(bytes(raw))
    home = tmp_path / "home"
    home.mkdir()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acetadesk",
            "filter",
            str(path),
            "--out",
            str(tmp_path / "s.stl"),
            "--lower",
            "5000",
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "ACETADESK_HOME": str(home), "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("acetadesk: nothing in the CT"), (
        proc.stderr
    )


def test_rle_series_declaring_8000_pixels_square_is_one_line_without_pydicom_noise(tmp_path):
    """pydicom logs an ERROR with a traceback of its own when the RLE data does not fill the
    declared frame; the user sees only the program's sentence."""
    from pydicom.uid import RLELossless

    files = _series(tmp_path)
    for f in files:
        ds = pydicom.dcmread(f)
        ds.compress(RLELossless)
        ds.Rows = ds.Columns = 8000
        ds.save_as(f)
    home = tmp_path / "home"
    home.mkdir()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acetadesk",
            "filter",
            str(tmp_path / "dcm"),
            "--out",
            str(tmp_path / "s.stl"),
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "ACETADESK_HOME": str(home), "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("acetadesk: "), proc.stderr
    assert "Traceback" not in proc.stderr and "ERROR" not in proc.stderr


def test_a_folder_too_deep_to_open_is_said_not_called_empty(tmp_path):
    """Nested folders whose full path passes the system's limit (PATH_MAX) cannot be listed."""
    deep = tmp_path / "top"
    deep.mkdir()
    fd = os.open(deep, os.O_RDONLY)
    try:
        depth = 0
        while depth < 40:  # 40 x 250 characters: far beyond PATH_MAX (4096)
            name = f"{depth:03d}" + "d" * 247
            os.mkdir(name, dir_fd=fd)
            new = os.open(name, os.O_RDONLY, dir_fd=fd)
            os.close(fd)
            fd = new
            depth += 1
    finally:
        os.close(fd)
    with pytest.raises(LoadError) as exc:
        load_ct(tmp_path / "top")
    assert "empty" not in str(exc.value) and "Cannot open the folder" in str(exc.value)
