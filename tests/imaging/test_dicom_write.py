"""The CT series writer's tags and encoding, and de-identification."""

from __future__ import annotations

import numpy as np
import pydicom
import pytest
from pydicom.dataset import Dataset

from acetadesk.base.errors import ExportError
from acetadesk.imaging.dicom_write import ANONYMOUS, deidentify, write_dicom_series
from acetadesk.imaging.load import load_ct
from acetadesk.imaging.volume import Volume

from .conftest import PATIENT, make_volume


def test_plausible_ct_tags(write_series):
    vol, files = write_series(series_description="Phantom", series_number=5, kvp=100)
    assert [p.name for p in files[:2]] == ["CT00001.dcm", "CT00002.dcm"]
    first, second = (pydicom.dcmread(p) for p in files[:2])
    assert first.file_meta.TransferSyntaxUID == pydicom.uid.ExplicitVRLittleEndian
    assert first.SOPClassUID == pydicom.uid.CTImageStorage == first.file_meta.MediaStorageSOPClassUID
    assert first.Modality == "CT" and first.SeriesDescription == "Phantom"
    assert first.SeriesNumber == 5 and float(first.KVP) == 100
    assert float(first.SliceThickness) == pytest.approx(2.0)
    assert first.RescaleType == "HU" and first.PixelRepresentation == 1
    assert first.SeriesInstanceUID == second.SeriesInstanceUID
    assert first.SOPInstanceUID != second.SOPInstanceUID
    assert first.SOPInstanceUID == first.file_meta.MediaStorageSOPInstanceUID
    assert first.PatientName == PATIENT.name  # anonymize=False in this fixture
    np.testing.assert_allclose(
        [float(v) for v in second.ImagePositionPatient], vol.index_to_physical([0, 0, 1]), atol=1e-5
    )
    np.testing.assert_allclose(
        [float(v) for v in first.ImageOrientationPatient], vol.direction[:, :2].T.ravel(), atol=1e-6
    )
    np.testing.assert_allclose([float(v) for v in first.PixelSpacing], (0.9, 0.8))


@pytest.mark.parametrize(("scale", "slope"), [(40.0, 1.0), (100.0, 126400 / 65535)])
def test_float_and_wide_values_are_rescaled(tmp_path, scale, slope):
    vol = make_volume(shape_kji=(12, 40, 48))
    wide = Volume((vol.array.astype(np.float32) + 1000) * scale + 0.3, vol.spacing, vol.origin, vol.direction)
    assert wide.array.max() > 32767
    write_dicom_series(wide, tmp_path / "wide")
    ds = pydicom.dcmread(tmp_path / "wide" / "CT00001.dcm")
    assert float(ds.RescaleIntercept) != 0
    assert float(ds.RescaleSlope) == pytest.approx(slope, rel=1e-3)
    back = load_ct(tmp_path / "wide")
    np.testing.assert_allclose(back.array, wide.array, atol=slope / 2 + 1e-2)


def test_default_is_deidentified_and_no_silent_overwrite(tmp_path):
    files = write_dicom_series(make_volume(), tmp_path / "out", PATIENT, "Exported")
    ds = pydicom.dcmread(files[0])
    assert ds.PatientName == ANONYMOUS and ds.PatientID == ANONYMOUS
    assert ds.PatientBirthDate == "" and ds.PatientIdentityRemoved == "YES"
    with pytest.raises(ExportError, match="already holds a series"):
        write_dicom_series(make_volume(), tmp_path / "out", PATIENT, "Again")
    again = write_dicom_series(
        make_volume(shape_kji=(3, 8, 8)), tmp_path / "out", None, "Again", overwrite=True
    )
    assert len(list((tmp_path / "out").iterdir())) == len(again) == 3


def test_deidentify_scrubs_nested_and_private():
    ds = Dataset()
    ds.PatientName, ds.PatientID, ds.PatientBirthDate = "Doe^Jane", "4711", "19600101"
    ds.OtherPatientIDs = "X-1"
    ds.InstitutionName, ds.OperatorsName = "St Elsewhere", "Smith^Al"
    ds.StudyDate, ds.Modality = "20240102", "CT"
    item = Dataset()
    item.PatientName = "Doe^Jane"
    item.ReferringPhysicianName = "Who^Dr"
    ds.RequestAttributesSequence = [item]
    nested = Dataset()
    nested.OperatorsName = "Smith^Al"
    nested.ReferencedSOPInstanceUID = "1.2.3"
    ds.ReferencedImageSequence = [nested]
    ds.add_new(0x00090010, "LO", "ACME private")
    ds.add_new(0x00091001, "LO", "Doe^Jane again")
    deidentify(ds)
    text = str(ds)
    for secret in ("Doe", "4711", "19600101", "X-1", "Elsewhere", "Smith", "ACME"):
        assert secret not in text
    assert ds.PatientName == ANONYMOUS and ds.PatientIdentityRemoved == "YES"
    assert ds.StudyDate == "20240102" and ds.Modality == "CT"  # dates and facts kept
    assert ds.ReferencedImageSequence[0].ReferencedSOPInstanceUID == "1.2.3"
