"""DICOM discovery and reading on series written by our own writer, then altered on purpose."""

from __future__ import annotations

import logging
import random
import shutil
import uuid
from pathlib import Path

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import ExplicitVRLittleEndian, JPEG2000Lossless, generate_uid

from acetadesk.base.errors import Cancelled, LoadError
from acetadesk.base.progress import CancelToken, Task
from acetadesk.imaging.dicom import AIR_HU, discover_series, read_series, scan_folder
from acetadesk.imaging.load import load_ct
from acetadesk.imaging.volume import Volume

from .conftest import PATIENT, make_volume, rotation


def _edit(path: Path, **tags: object) -> None:
    ds = pydicom.dcmread(path)
    for key, value in tags.items():
        setattr(ds, key, value)
    ds.save_as(path)


def test_round_trip_matches_volume_and_gdcm(write_series):
    vol, files = write_series()
    [info] = discover_series(files[0].parent)
    assert info.is_volume and info.modality == "CT" and info.n_images == 12
    assert info.sop_class_name == "CT Image Storage"
    assert info.slice_step == pytest.approx(2.0)
    back = read_series(info)
    assert back.same_grid(vol)
    assert back.array.dtype == np.int16
    np.testing.assert_array_equal(back.array, vol.array)
    assert back.warnings == []

    reader = sitk.ImageSeriesReader()
    reader.SetFileNames(reader.GetGDCMSeriesFileNames(str(files[0].parent)))
    gdcm = Volume.from_sitk(reader.Execute())
    assert gdcm.same_grid(vol)
    np.testing.assert_array_equal(gdcm.array, vol.array)


def test_sorted_by_position_not_by_name_or_instance_number(write_series):
    vol, files = write_series()
    numbers = list(range(1, len(files) + 1))
    random.Random(3).shuffle(numbers)
    for path, number in zip(files, numbers, strict=True):
        _edit(path, InstanceNumber=number)
        path.rename(path.with_name(f"{uuid.uuid4().hex}.dcm"))
    back = load_ct(files[0].parent)
    assert back.same_grid(vol)
    np.testing.assert_array_equal(back.array, vol.array)


def test_left_handed_grid_reads_back_in_position_order(write_series):
    d = rotation("y", 30.0) @ np.diag([1.0, 1.0, -1.0])
    vol, files = write_series(make_volume(direction=d))
    back = load_ct(files[0].parent)
    np.testing.assert_array_equal(back.array, vol.array[::-1])
    np.testing.assert_allclose(back.origin, vol.index_to_physical([0, 0, 11]), atol=1e-4)
    np.testing.assert_allclose(back.direction[:, 2], -d[:, 2], atol=1e-6)


def test_missing_slice_is_refused_with_its_place(write_series):
    vol, files = write_series()
    files[5].unlink()  # InstanceNumber 6, the 6th slice from the bottom
    [info] = discover_series(files[0].parent)
    assert not info.is_volume
    with pytest.raises(LoadError) as exc:
        load_ct(files[0].parent)
    msg = str(exc.value)
    assert "missing slice" in msg and "4.00 mm" in msg and "2.00 mm apart" in msg
    assert "slice 5 of 11 (InstanceNumber 5)" in msg and "slice 6 of 11 (InstanceNumber 7)" in msg
    below = vol.index_to_physical([0, 0, 4])
    assert "(" + ", ".join(f"{v:.1f}" for v in below) + ")" in msg
    assert "8.00 to 12.00 mm from the first slice" in msg


def test_fewer_than_three_slices_refused(write_series):
    _, files = write_series(make_volume(shape_kji=(2, 8, 8)))
    [info] = discover_series(files[0].parent)
    assert not info.is_volume and "only 2 images" in info.reason
    with pytest.raises(LoadError, match="at least 3 slices"):
        read_series(info)


def test_secondary_capture_refused(write_series):
    _, files = write_series()
    for path in files:
        _edit(path, SOPClassUID="1.2.840.10008.5.1.4.1.1.7")
    [info] = discover_series(files[0].parent)
    assert not info.is_volume and "secondary capture" in info.reason
    with pytest.raises(LoadError, match="secondary capture"):
        load_ct(files[0].parent)


def test_slightly_mixed_orientations_refused(write_series):
    _, files = write_series()
    for path in files[3:6]:
        ds = pydicom.dcmread(path)
        iop = np.array(ds.ImageOrientationPatient, float)
        r, c = iop[:3], iop[3:]
        n = np.cross(r, c)
        turn = np.cos(np.radians(0.5)), np.sin(np.radians(0.5))
        r2 = turn[0] * r + turn[1] * c
        c2 = np.cross(n, r2)
        ds.ImageOrientationPatient = [f"{v:.8f}" for v in (*r2, *c2)]
        ds.save_as(path)
    [info] = discover_series(files[0].parent)
    assert not info.is_volume and "mixed orientations" in info.reason and "0.50°" in info.reason


def test_distinct_orientations_split_into_stacks(write_series, tmp_path):
    axial, files = write_series(make_volume(shape_kji=(8, 16, 16), direction=np.eye(3)))
    coronal_dir = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    _, more = write_series(
        make_volume(shape_kji=(6, 16, 20), direction=coronal_dir), folder=tmp_path / "other"
    )
    _, scout = write_series(
        make_volume(shape_kji=(1, 30, 30), direction=coronal_dir), folder=tmp_path / "scout"
    )
    uid = pydicom.dcmread(files[0]).SeriesInstanceUID
    for i, path in enumerate(more + scout):
        _edit(path, SeriesInstanceUID=uid, SeriesNumber=1)
        shutil.move(path, files[0].parent / f"extra{i}.dcm")
    series = discover_series(files[0].parent)
    assert [s.n_images for s in series] == [8, 6, 1]
    assert all(s.uid == uid for s in series)
    assert [s.is_volume for s in series] == [True, True, False]
    assert "stack 3 of 3" in series[2].part and "only 1 image" in series[2].reason
    back = load_ct(files[0].parent)
    assert back.same_grid(axial)


def test_scout_inside_a_ct_series_is_listed_apart(write_series, tmp_path):
    vol, files = write_series()
    _, scout = write_series(
        make_volume(shape_kji=(1, 30, 30), direction=np.eye(3)), folder=tmp_path / "scout"
    )
    ds = pydicom.dcmread(scout[0])
    ds.SeriesInstanceUID = pydicom.dcmread(files[0]).SeriesInstanceUID
    ds.ImageType = ["ORIGINAL", "PRIMARY", "LOCALIZER"]
    ds.save_as(files[0].parent / "scout.dcm")
    main, extra = discover_series(files[0].parent)
    assert main.is_volume and main.n_images == 12 and main.part == ""
    assert not extra.is_volume and "localizer" in extra.reason and extra.part == "1 of 13 images"
    assert load_ct(files[0].parent).same_grid(vol)


def test_duplicate_positions_refused_but_copies_dropped(write_series):
    _, files = write_series()
    shutil.copy(files[4], files[0].parent / "copy_of_5.dcm")  # same SOPInstanceUID: a copy
    [info] = discover_series(files[0].parent)
    assert info.is_volume and info.n_images == 12
    other = files[0].parent / "second_acquisition_5.dcm"
    shutil.copy(files[4], other)
    _edit(other, SOPInstanceUID=generate_uid())
    [info] = discover_series(files[0].parent)
    assert not info.is_volume and "share slice positions" in info.reason


def _write_stack(
    write_series,
    positions: np.ndarray,
    row: np.ndarray,
    col: np.ndarray,
    shape: tuple[int, int],
    spacing: float,
    value,
) -> Path:
    """A series whose slice k sits at positions[k] with orientation (row, col); HU = value(P)."""
    direction = np.column_stack([row, col, np.cross(row, col)])
    template = Volume(
        np.zeros((len(positions), *shape), np.int16), (spacing, spacing, 1.0), tuple(positions[0]), direction
    )
    _, files = write_series(template)
    j, i = np.indices(shape)
    for path, p in zip(files, positions, strict=True):
        ds = pydicom.dcmread(path)
        ds.ImagePositionPatient = [f"{v:.6f}" for v in p]
        pts = p + spacing * (i[..., None] * row + j[..., None] * col)
        ds.PixelData = np.rint(value(pts)).astype("<i2").tobytes()
        ds.save_as(path)
    return files[0].parent


def _ball(centre: np.ndarray, radius: float):
    def value(pts: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(pts - centre, axis=-1)
        return -1000 + 2000 * np.clip(radius + 0.5 - d, 0.0, 1.0)

    return value


def _centroid(vol: Volume) -> np.ndarray:
    weight = vol.array.astype(float) + 1000
    k, j, i = np.indices(vol.array.shape)
    ijk = np.stack([(w * weight).sum() / weight.sum() for w in (i, j, k)])
    return vol.index_to_physical(ijk)


def test_gantry_tilt_resampled_to_true_positions(write_series):
    tilt = np.radians(20.0)
    row, col = np.array([1.0, 0, 0]), np.array([0, np.cos(tilt), -np.sin(tilt)])
    positions = np.array([[-32.0, -32.0, 2.5 * s] for s in range(40)])  # table moves along z
    centre = np.array([0.0, 0.0, 50.0])
    folder = _write_stack(write_series, positions, row, col, (64, 64), 1.0, _ball(centre, 8.0))

    vol = load_ct(folder)
    assert any("gantry tilt" in w and "20.0°" in w for w in vol.warnings)
    np.testing.assert_allclose(vol.direction, np.column_stack([row, col, np.cross(row, col)]), atol=1e-6)
    assert vol.spacing[2] == pytest.approx(2.5 * np.cos(tilt), abs=1e-4)
    assert np.linalg.norm(_centroid(vol) - centre) < 0.5
    ijk = np.rint(vol.physical_to_index(centre)).astype(int)
    assert vol.array[ijk[2], ijk[1], ijk[0]] > 900

    # A reader that stacks the slices along the normal shears the ball far off its place.
    reader = sitk.ImageSeriesReader()
    reader.SetFileNames(reader.GetGDCMSeriesFileNames(str(folder)))
    sheared = Volume.from_sitk(reader.Execute())
    assert np.linalg.norm(_centroid(sheared) - centre) > 5.0


def test_uneven_spacing_resampled(write_series):
    z = np.concatenate([np.arange(10) * 2.0, 18.0 + np.arange(1, 11) * 3.0])
    positions = np.column_stack([np.full_like(z, -20.0), np.full_like(z, -20.0), z])
    centre = np.array([1.5, -2.0, 27.0])
    folder = _write_stack(
        write_series,
        positions,
        np.array([1.0, 0, 0]),
        np.array([0, 1.0, 0]),
        (40, 40),
        1.0,
        _ball(centre, 6.0),
    )
    vol = load_ct(folder)
    assert any("uneven slice spacing" in w and "2.00 to 3.00 mm" in w for w in vol.warnings)
    assert not any("tilt" in w for w in vol.warnings)
    assert vol.spacing[2] == pytest.approx(3.0)
    assert vol.array.shape == (17, 40, 40)
    np.testing.assert_allclose(vol.origin, (-20, -20, 0), atol=1e-6)
    assert np.linalg.norm(_centroid(vol) - centre) < 0.5


def test_rescale_and_padding(write_series):
    vol, files = write_series()
    for path in files:
        ds = pydicom.dcmread(path)
        hu = ds.pixel_array.astype(int)
        hu[:2, :2] = -3000  # padding pixels, stored unsigned below
        ds.PixelRepresentation = 0
        ds.RescaleIntercept = "-1024"
        ds.add_new(0x00280120, "US", 0)  # PixelPaddingValue
        ds.PixelData = np.clip(hu + 1024, 0, None).astype("<u2").tobytes()
        ds.save_as(path)
    back = load_ct(files[0].parent)
    assert back.array.dtype == np.int16
    expected = vol.array.copy()
    expected[:, :2, :2] = AIR_HU
    np.testing.assert_array_equal(back.array, expected)

    for path in files:
        _edit(path, RescaleSlope="0.5")
    halved = load_ct(files[0].parent)
    assert halved.array.dtype == np.float32
    np.testing.assert_allclose(halved.array[:, 2:, 2:], (vol.array[:, 2:, 2:] + 1024) * 0.5 - 1024)


def test_jpeg2000_lossless_series(write_series):
    vol, files = write_series(make_volume(shape_kji=(4, 64, 64)))
    for path in files:
        ds = pydicom.dcmread(path)
        ds.compress(JPEG2000Lossless, generate_instance_uid=False)
        ds.save_as(path)
    [info] = discover_series(files[0].parent)
    assert info.transfer_syntax == JPEG2000Lossless
    np.testing.assert_array_equal(read_series(info).array, vol.array)


@pytest.mark.parametrize("keep", [300, 0.5])
def test_truncated_file_is_named(write_series, keep):
    _, files = write_series()
    data = files[7].read_bytes()
    files[7].write_bytes(data[: int(keep if keep > 1 else len(data) * keep)])
    scan = scan_folder(files[0].parent)
    assert scan.unreadable == [files[7]]
    assert scan.series[0].n_images == 11
    with pytest.raises(LoadError) as exc:
        load_ct(files[0].parent)
    msg = str(exc.value)
    assert "missing slice" in msg and f"1 damaged DICOM files were skipped ({files[7].name})" in msg


def test_undecodable_pixels_give_clear_error(write_series):
    _, files = write_series(make_volume(shape_kji=(4, 64, 64)))
    for path in files:
        ds = pydicom.dcmread(path)
        ds.compress(JPEG2000Lossless, generate_instance_uid=False)
        ds.save_as(path)
    data = bytearray(files[2].read_bytes())
    start = data.index(b"\xff\x4f\xff\x51")  # JPEG 2000 codestream: SOC, SIZ markers
    data[start + 2 : start + 60] = bytes(58)  # wreck its header, keep the length
    files[2].write_bytes(bytes(data))
    with pytest.raises(LoadError) as exc:
        load_ct(files[0].parent)
    assert files[2].name in str(exc.value) and "truncated or damaged" in str(exc.value)


def _directory_file(path: Path) -> None:
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.MediaStorageSOPClassUID = "1.2.840.10008.1.3.10"
    ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.FileSetID = ""
    ds.DirectoryRecordSequence = []
    ds.save_as(path, enforce_file_format=True)


def test_non_dicom_and_directory_files_ignored(write_series, tmp_path):
    root = tmp_path / "export"
    write_series(folder=root / "a" / "b")
    (root / "README.txt").write_text("not dicom")
    (root / "a" / "notes.json").write_text("{}")
    (root / "a" / "image.raw").write_bytes(bytes(range(256)) * 4)
    _directory_file(root / "DICOMDIR")
    _directory_file(root / "a" / "DIRFILE")
    scan = scan_folder(root)
    assert [s.n_images for s in scan.series] == [12]
    assert scan.non_dicom == 3 and scan.directory_files == 2 and scan.unreadable == []


def test_patient_identity_never_logged(write_series, caplog):
    tilt = np.radians(10.0)
    positions = np.array([[0.0, 0.0, 2.0 * s] for s in range(6)])
    folder = _write_stack(
        write_series,
        positions,
        np.array([1.0, 0, 0]),
        np.array([0, np.cos(tilt), -np.sin(tilt)]),
        (16, 16),
        1.0,
        lambda p: p[..., 0] * 0,
    )
    with caplog.at_level(logging.DEBUG):
        vol = load_ct(folder)
        scan_folder(folder)
        (folder / "CT00003.dcm").unlink()
        with pytest.raises(LoadError) as exc:
            load_ct(folder)
    assert vol.warnings and caplog.text  # warnings were logged...
    for secret in (PATIENT.name, "Doe", PATIENT.patient_id, PATIENT.birth_date):
        assert secret not in caplog.text  # ...without identity
        assert secret not in str(exc.value) and secret not in repr(vol)
    assert vol.patient.name == PATIENT.name  # kept apart, for display


def test_cancel_and_progress(write_series):
    _, files = write_series()
    [info] = discover_series(files[0].parent)
    stages: list[tuple[str, float]] = []
    read_series(info, Task(progress=lambda s, f: stages.append((s, f))))
    assert ("Reading slices", 1.0) in stages and len(stages) > 12
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        read_series(info, Task(cancel=token))
