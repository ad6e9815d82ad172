"""Every series and volume file in ../shared/data: the right geometry, or the right refusal."""

from __future__ import annotations

import gzip
import struct
from pathlib import Path

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk
from pydicom.uid import JPEG2000Lossless
from scipy import ndimage

from acetadesk.base.errors import LoadError
from acetadesk.imaging.dicom import discover_series, read_series, scan_folder
from acetadesk.imaging.files import read_volume_file
from acetadesk.imaging.load import load_ct
from acetadesk.imaging.volume import Volume

pytestmark = pytest.mark.shared_data

NIFTI_FILES = [
    "totalseg-example/example_ct.nii.gz",
    *(
        f"pelvic-fracture-001/001_{n}.nii.gz"
        for n in ("LI", "RI", "SA", "LI_mask", "RI_mask", "SA_mask", "pelvis_bone_only")
    ),
]


def _gdcm(folder: Path) -> Volume:
    reader = sitk.ImageSeriesReader()
    reader.SetFileNames(reader.GetGDCMSeriesFileNames(str(folder)))
    return Volume.from_sitk(reader.Execute())


def test_totalseg_jpeg2000_series(shared_data):
    folder = shared_data / "totalseg-example/example_ct_dicom"
    [info] = discover_series(folder)
    assert info.is_volume and info.modality == "CT" and info.n_images == 20
    assert info.transfer_syntax == JPEG2000Lossless and info.uid == ""  # blanked UIDs
    vol = read_series(info)
    assert vol.array.shape == (20, 512, 512) and vol.array.dtype == np.int16
    np.testing.assert_allclose(vol.spacing, (0.9765625, 0.9765625, 2.0))
    np.testing.assert_allclose(vol.origin, (-249.51171875, -437.51171875, -804.5))  # lowest z
    np.testing.assert_allclose(vol.direction, np.eye(3))
    assert vol.warnings == []
    top = min(folder.iterdir())  # InstanceNumber 267 lies at z = -766.5, the highest slice
    ds = pydicom.dcmread(top)
    assert float(ds.ImagePositionPatient[2]) == -766.5
    np.testing.assert_array_equal(vol.array[19], ds.pixel_array.astype(int) - 1024)
    gdcm = _gdcm(folder)
    assert gdcm.same_grid(vol)
    np.testing.assert_array_equal(gdcm.array, vol.array)


def test_philips_exam(shared_data):
    folder = shared_data / "dicom-quirks/philips-exam"
    scan = scan_folder(folder)
    assert scan.directory_files == 3 and scan.unreadable == []
    volume_series, summary = scan.series
    assert volume_series.description == "STD BRAIN 5MM" and volume_series.is_volume
    assert volume_series.n_images == 28 and volume_series.slice_step == pytest.approx(5.0)
    assert summary.description == "Exam Summary" and not summary.is_volume
    assert "secondary captures" in summary.reason

    vol = load_ct(folder)
    assert vol.array.shape == (28, 512, 512) and vol.warnings == []
    np.testing.assert_allclose(vol.spacing, (0.451171875, 0.451171875, 5.0))
    np.testing.assert_allclose(vol.origin, (-115.5, -1.85, 696.21))
    ds = pydicom.dcmread(folder / "S2010/I100")  # InstanceNumber 10: the 10th from the bottom
    np.testing.assert_array_equal(vol.array[9], ds.pixel_array.astype(int) - 1024)
    gdcm = _gdcm(folder / "S2010")
    assert gdcm.same_grid(vol)
    np.testing.assert_array_equal(gdcm.array, vol.array)

    with pytest.raises(LoadError) as exc:
        load_ct(folder / "S4010")
    assert '"Exam Summary"' in str(exc.value) and "secondary captures" in str(exc.value)


def _sample(vol: Volume, pts: np.ndarray) -> np.ndarray:
    ijk = vol.physical_to_index(pts)
    return ndimage.map_coordinates(vol.array.astype(np.float32), ijk[:, ::-1].T, order=1, cval=np.nan)


def test_ge_gantry_tilt_resampled_at_true_positions(shared_data):
    folder = shared_data / "dicom-quirks/ge-gantry-tilt"
    vol = load_ct(folder)
    assert any("gantry tilt" in w and "18.5°" in w for w in vol.warnings)
    assert any("uneven slice spacing" in w and "1.08 to 7.00 mm" in w for w in vol.warnings)
    iop = np.array([1, 0, 0, 0, 0.9483237, -0.3173047])
    np.testing.assert_allclose(vol.direction[:, :2], iop.reshape(2, 3).T, atol=1e-6)
    np.testing.assert_allclose(vol.spacing, (0.4882812, 0.4882812, 4.22 * 0.9483237), atol=1e-3)
    assert vol.array.shape == (37, 611, 512)  # rows grow to hold every slice's footprint
    assert not (vol.array == -1500).any()  # PixelPaddingValue became air

    naive = _gdcm(folder)  # stacks the slices along the normal: sheared
    j, i = np.mgrid[100:400:3, 100:400:3]
    for name in ("05.dcm", "10.dcm"):  # slices that fall on planes of the regular grid
        ds = pydicom.dcmread(folder / name)
        hu = ds.pixel_array.astype(float)
        hu[hu == -1500] = -1000
        dy, dx = (float(v) for v in ds.PixelSpacing)
        pts = (
            np.array(ds.ImagePositionPatient, float)
            + (i.reshape(-1, 1) * dx) * iop[:3]
            + (j.reshape(-1, 1) * dy) * iop[3:]
        )
        truth = hu[j.ravel(), i.ravel()]
        ours = np.abs(_sample(vol, pts) - truth).mean()
        theirs = np.abs(_sample(naive, pts) - truth).mean()
        assert ours < 10 and theirs > 100, (name, ours, theirs)


def test_all_of_shared_data(shared_data):
    series = discover_series(shared_data)
    assert [(s.description, s.n_images, s.is_volume) for s in series] == [
        ("", 28, True),
        ("STD BRAIN 5MM", 28, True),
        ("Exam Summary", 6, False),
        ("CT Body 3.0", 20, True),
    ]
    vol = load_ct(shared_data)  # a tie of 28 slices: the first listed, with a note
    assert vol.array.shape[0] == 37
    assert any("3 usable CT series" in w for w in vol.warnings)
    assert load_ct(shared_data, series_uid="3").array.shape == (20, 512, 512)
    with pytest.raises(LoadError, match="secondary captures"):
        load_ct(shared_data, series_uid="2")


def _nifti_lps(path: Path) -> tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray]:
    """Shape, spacing, origin, direction from the raw NIfTI-1 sform, converted RAS -> LPS."""
    with gzip.open(path, "rb") as fh:
        hdr = fh.read(348)
    dim = struct.unpack("<8h", hdr[40:56])
    sform_code = struct.unpack("<h", hdr[254:256])[0]
    assert sform_code > 0
    affine = np.array(struct.unpack("<12f", hdr[280:328]), float).reshape(3, 4)
    lps = np.diag([-1.0, -1.0, 1.0]) @ affine
    spacing = np.linalg.norm(lps[:, :3], axis=0)
    return dim[1:4], spacing, lps[:, 3], lps[:, :3] / spacing


@pytest.mark.parametrize("name", NIFTI_FILES)
def test_nifti_geometry_and_values(shared_data, name):
    path = shared_data / name
    vol = load_ct(path)
    shape, spacing, origin, direction = _nifti_lps(path)
    assert vol.shape_ijk == shape
    np.testing.assert_allclose(vol.spacing, spacing, rtol=1e-5)
    np.testing.assert_allclose(vol.origin, origin, atol=1e-3)
    np.testing.assert_allclose(vol.direction, direction, atol=1e-5)
    assert vol.array.dtype == np.int16  # int32 files fit int16 exactly
    if name.startswith("totalseg"):
        assert shape == (122, 101, 112) and np.allclose(vol.direction, np.diag([-1, -1, 1]))
        np.testing.assert_array_equal(vol.array, read_volume_file(path).array)
    else:
        assert shape == (512, 512, 274)
    if name.endswith("bone_only.nii.gz"):
        assert vol.array.min() == -1000 and vol.array.max() > 1000
