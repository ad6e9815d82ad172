"""NIfTI, NRRD and MetaImage round trips with non-identity directions; broken files."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
import SimpleITK as sitk

from acetadesk.base.errors import ExportError, LoadError
from acetadesk.imaging.files import read_volume_file, write_volume_file
from acetadesk.imaging.load import load_ct
from acetadesk.imaging.volume import Volume

from .conftest import make_volume, rotation

SUFFIXES = [".nii", ".nii.gz", ".nrrd", ".mha", ".mhd"]
DIRECTIONS = {
    "oblique": rotation("z", 25.0) @ rotation("y", -12.0),
    "flipped": np.diag([-1.0, -1.0, 1.0]) @ rotation("x", 7.0),
    "left-handed": rotation("z", 40.0) @ np.diag([1.0, 1.0, -1.0]),
}


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("kind", list(DIRECTIONS))
def test_round_trip_keeps_geometry(tmp_path, suffix, kind):
    vol = make_volume(shape_kji=(5, 7, 9), origin=(12.5, -40.25, 301.0), direction=DIRECTIONS[kind])
    path = write_volume_file(vol, tmp_path / f"ct{suffix}")
    back = read_volume_file(path)
    assert back.same_grid(vol, tol=1e-4)
    assert back.array.dtype == vol.array.dtype
    np.testing.assert_array_equal(back.array, vol.array)
    # A physical point maps to the same voxel in both.
    point = vol.index_to_physical([3.0, 2.0, 4.0])
    np.testing.assert_allclose(back.physical_to_index(point), [3, 2, 4], atol=1e-4)


def test_float_volume_round_trip(tmp_path):
    vol = make_volume(direction=DIRECTIONS["oblique"])
    vol.array = vol.array.astype(np.float32) + 0.25
    back = read_volume_file(write_volume_file(vol, tmp_path / "ct.nrrd"))
    assert back.array.dtype == np.float32
    np.testing.assert_array_equal(back.array, vol.array)


def test_load_ct_makes_int16_hu(tmp_path):
    vol = make_volume()
    img = sitk.Cast(vol.to_sitk(), sitk.sitkInt32)
    sitk.WriteImage(img, str(tmp_path / "ct.nii.gz"))
    back = load_ct(tmp_path / "ct.nii.gz")
    assert back.array.dtype == np.int16
    np.testing.assert_array_equal(back.array, vol.array)
    big = Volume(np.full((3, 3, 3), 70000, np.int32), (1, 1, 1))
    write_volume_file(big, tmp_path / "big.mha")
    assert load_ct(tmp_path / "big.mha").array.dtype == np.float32


def test_broken_files_give_load_errors(tmp_path):
    (tmp_path / "junk.nii.gz").write_bytes(b"this is not a volume" * 10)
    with pytest.raises(LoadError, match=r"junk\.nii\.gz"):
        read_volume_file(tmp_path / "junk.nii.gz")
    good = write_volume_file(make_volume(shape_kji=(20, 30, 30)), tmp_path / "good.nii.gz")
    raw = gzip.decompress(good.read_bytes())
    cut = {
        "cut.nii.gz": gzip.compress(raw[: len(raw) // 3]),  # a whole gzip of part of it
        "cut_stream.nii.gz": good.read_bytes()[: good.stat().st_size // 2],
        "cut.nii": raw[: len(raw) - 10],
    }
    for name, data in cut.items():  # SimpleITK alone would zero-fill these silently
        (tmp_path / name).write_bytes(data)
        with pytest.raises(LoadError, match=f"{name}: the file is cut short"):
            load_ct(tmp_path / name)
    (tmp_path / "whole.nii").write_bytes(raw)
    np.testing.assert_array_equal(load_ct(tmp_path / "whole.nii").array, read_volume_file(good).array)
    for suffix in (".nrrd", ".mha"):
        data = write_volume_file(make_volume(), tmp_path / f"ct{suffix}").read_bytes()
        (tmp_path / f"ct{suffix}").write_bytes(data[: len(data) // 2])
        with pytest.raises(LoadError, match=f"ct{suffix}: the file is damaged"):
            load_ct(tmp_path / f"ct{suffix}")
    flat = sitk.Image(8, 8, sitk.sitkInt16)
    sitk.WriteImage(flat, str(tmp_path / "flat.nrrd"))
    with pytest.raises(LoadError, match="2D image"):
        read_volume_file(tmp_path / "flat.nrrd")


def test_write_refuses_unknown_format_or_folder(tmp_path):
    with pytest.raises(ExportError, match=r"\.nii"):
        write_volume_file(make_volume(), tmp_path / "ct.vtk")
    with pytest.raises(ExportError, match="does not exist"):
        write_volume_file(make_volume(), tmp_path / "missing" / "ct.nrrd")
