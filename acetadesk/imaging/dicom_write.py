"""Write a Volume as a CT Image Storage series, and de-identify DICOM datasets before export.

The series is one file per slice, explicit VR little endian, int16 pixels with RescaleSlope and
RescaleIntercept to HU, and ImagePositionPatient/ImageOrientationPatient taken from the volume's
grid, so that this package's reader and GDCM (SimpleITK) read back the same geometry.
"""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

import numpy as np
import pydicom
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import (
    PYDICOM_IMPLEMENTATION_UID,
    CTImageStorage,
    ExplicitVRLittleEndian,
    generate_uid,
)
from pydicom.valuerep import format_number_as_ds

from acetadesk import __version__
from acetadesk.base.errors import ExportError
from acetadesk.base.progress import Task
from acetadesk.imaging.volume import PatientInfo, Volume

FILE_PATTERN = "CT{:05d}.dcm"
ANONYMOUS = "ANONYMOUS"

# Attributes that identify the patient, the staff or the site (a subset of PS3.15 E.1-1, Basic
# Profile). Dates are retained: surgical planning needs the scan date.
_EMPTIED = (
    "PatientName",
    "PatientID",
    "PatientBirthDate",
    "PatientSex",
    "ReferringPhysicianName",
    "AccessionNumber",
    "StudyID",
)  # type 2 in the CT IOD: kept, emptied or replaced
_REMOVED = (
    "PatientBirthTime",
    "PatientAge",
    "PatientAddress",
    "PatientTelephoneNumbers",
    "OtherPatientIDs",
    "OtherPatientNames",
    "OtherPatientIDsSequence",
    "PatientBirthName",
    "PatientMotherBirthName",
    "MedicalRecordLocator",
    "MilitaryRank",
    "BranchOfService",
    "EthnicGroup",
    "Occupation",
    "AdditionalPatientHistory",
    "PatientComments",
    "PatientReligiousPreference",
    "CountryOfResidence",
    "RegionOfResidence",
    "ResponsiblePerson",
    "IssuerOfPatientID",
    "PatientInsurancePlanCodeSequence",
    "ReferencedPatientSequence",
    "PatientSize",
    "PatientWeight",
    "PerformingPhysicianName",
    "NameOfPhysiciansReadingStudy",
    "OperatorsName",
    "PhysiciansOfRecord",
    "RequestingPhysician",
    "ReferringPhysicianAddress",
    "ReferringPhysicianTelephoneNumbers",
    "InstitutionName",
    "InstitutionAddress",
    "InstitutionalDepartmentName",
    "StationName",
    "DeviceSerialNumber",
    "RequestAttributesSequence",
    "ImageComments",
    "PerformedProcedureStepID",
    "ScheduledProcedureStepID",
    "RequestedProcedureID",
    "AdmissionID",
    "ContentCreatorName",
    "OriginalAttributesSequence",
)


def deidentify(dataset: Dataset) -> Dataset:
    """Remove or blank what identifies patient, staff and site, at every nesting level; in place.

    Private tags are removed too (they often carry names). UIDs and dates are kept.
    """

    def scrub(ds: Dataset, elem: pydicom.DataElement) -> None:
        if elem.keyword in _REMOVED:
            del ds[elem.tag]

    dataset.walk(scrub)
    dataset.remove_private_tags()
    for keyword in _EMPTIED:
        if keyword in dataset or keyword in ("PatientName", "PatientID"):
            setattr(dataset, keyword, ANONYMOUS if keyword in ("PatientName", "PatientID") else "")
    dataset.PatientIdentityRemoved = "YES"
    dataset.DeidentificationMethod = "AcetaDesk: identity, staff, site and private tags removed"
    return dataset


def _ds(value: float) -> str:
    return format_number_as_ds(float(value))


def _rescale(array: np.ndarray) -> tuple[float, float]:
    """RescaleSlope and RescaleIntercept that fit the volume's values into int16 (1 HU steps)."""
    lo, hi = float(array.min()), float(array.max())
    if lo >= -32768 and hi <= 32767:
        return 1.0, 0.0
    if hi - lo <= 65535:
        return 1.0, float(round((lo + hi) / 2))
    return (hi - lo) / 65535.0, (lo + hi) / 2


def _base_dataset(
    volume: Volume,
    patient: PatientInfo,
    series_description: str,
    *,
    study_description: str,
    series_number: int,
    kvp: float,
    slice_thickness_mm: float,
    slope: float,
    intercept: float,
) -> Dataset:
    now = dt.datetime.now()
    date, time = now.strftime("%Y%m%d"), now.strftime("%H%M%S")
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.MediaStorageSOPClassUID = CTImageStorage
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.file_meta.ImplementationClassUID = PYDICOM_IMPLEMENTATION_UID
    ds.file_meta.ImplementationVersionName = f"ACETADESK_{__version__}"[:16]
    ds.SpecificCharacterSet = "ISO_IR 192"
    ds.ImageType = ["DERIVED", "PRIMARY", "AXIAL"]
    ds.SOPClassUID = CTImageStorage
    ds.StudyDate = patient.study_date or date
    ds.SeriesDate = ds.ContentDate = date
    ds.StudyTime = ds.SeriesTime = ds.ContentTime = time
    ds.AccessionNumber = ""
    ds.Modality = "CT"
    ds.Manufacturer = "AcetaDesk"
    ds.ManufacturerModelName = "AcetaDesk"
    ds.SoftwareVersions = __version__
    ds.ReferringPhysicianName = ""
    ds.StudyDescription = study_description or patient.study_description
    ds.SeriesDescription = series_description
    ds.PatientName = patient.name
    ds.PatientID = patient.patient_id
    ds.PatientBirthDate = patient.birth_date
    ds.PatientSex = ""
    ds.SliceThickness = _ds(slice_thickness_mm)
    ds.SpacingBetweenSlices = _ds(volume.spacing[2])
    ds.KVP = _ds(kvp)
    ds.PatientPosition = "HFS"
    ds.StudyInstanceUID = generate_uid()
    ds.SeriesInstanceUID = generate_uid()
    ds.FrameOfReferenceUID = generate_uid()
    ds.StudyID = "1"
    ds.SeriesNumber = series_number
    ds.AcquisitionNumber = 1
    ds.PositionReferenceIndicator = ""
    ds.ImageOrientationPatient = [_ds(v) for v in (*volume.direction[:, 0], *volume.direction[:, 1])]
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    _, rows, cols = volume.array.shape
    ds.Rows, ds.Columns = rows, cols
    ds.PixelSpacing = [_ds(volume.spacing[1]), _ds(volume.spacing[0])]  # row, column spacing
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
    ds.WindowCenter, ds.WindowWidth = "300", "1500"
    ds.RescaleIntercept, ds.RescaleSlope = _ds(intercept), _ds(slope)
    ds.RescaleType = "HU"
    return ds


def write_dicom_series(
    volume: Volume,
    folder: str | os.PathLike[str],
    patient: PatientInfo | None = None,
    series_description: str = "AcetaDesk CT",
    *,
    study_description: str = "",
    series_number: int = 1,
    kvp: float = 120.0,
    slice_thickness_mm: float | None = None,
    anonymize: bool = True,
    overwrite: bool = False,
    task: Task | None = None,
) -> list[Path]:
    """Write `volume` (HU) as a CT Image Storage series, one file per slice; return the files.

    With `anonymize` (the default) the files are de-identified: the patient's name and ID are
    written only when it is False. The grid must be orthonormal; a left-handed grid is written
    with slices along -normal, which readers sort back, so the k order may come back reversed.
    """
    task = task or Task()
    d = volume.direction
    if not np.allclose(d.T @ d, np.eye(3), atol=1e-5):
        raise ValueError("DICOM slices need an orthonormal direction matrix")
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"Cannot create the folder {folder}: {exc.strerror}.") from exc
    old = sorted(folder.glob("CT[0-9][0-9][0-9][0-9][0-9].dcm"))
    if old and not overwrite:
        raise ExportError(
            f"{folder} already holds a series written by AcetaDesk ({len(old)} "
            "files); choose an empty folder or allow overwriting."
        )
    for path in old:
        path.unlink()

    slope, intercept = _rescale(volume.array)
    ds = _base_dataset(
        volume,
        patient or PatientInfo(),
        series_description,
        study_description=study_description,
        series_number=series_number,
        kvp=kvp,
        slice_thickness_mm=slice_thickness_mm or volume.spacing[2],
        slope=slope,
        intercept=intercept,
    )
    if anonymize:
        deidentify(ds)
    normal = np.cross(d[:, 0], d[:, 1])
    n = volume.array.shape[0]
    paths = []
    for k in range(n):
        task.report("Writing DICOM slices", k / n)
        position = volume.index_to_physical(np.array([0.0, 0.0, k]))
        ds.SOPInstanceUID = generate_uid()
        ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
        ds.InstanceNumber = k + 1
        ds.ImagePositionPatient = [_ds(v) for v in position]
        ds.SliceLocation = _ds(float(position @ normal))
        plane = volume.array[k]
        if slope == 1.0 and intercept == 0.0 and plane.dtype.kind in "iu":
            stored = plane.astype("<i2", copy=False)
        else:
            stored = np.clip(np.rint((plane - intercept) / slope), -32768, 32767).astype("<i2")
        ds.PixelData = np.ascontiguousarray(stored).tobytes()
        path = folder / FILE_PATTERN.format(k + 1)
        ds.save_as(path, enforce_file_format=True)
        paths.append(path)
    task.report("Writing DICOM slices", 1.0)
    return paths
