"""Fixtures of the PACS tests: CT series to serve, and the independent peers (Orthanc, dcmtk).

The peers are real programs started here on free loopback ports (never the system's Orthanc
service); tests that need one skip with the reason where it is not installed (a user's machine),
CI installs both (scripts/setup.sh).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.pacs.peers import Orthanc, dcmtk_missing, free_port, orthanc_binary

OUR_AE = "ACETADESK"
PHANTOM_SPACING_MM = (3.0, 3.0, 3.0)  # 60 x 60 pixels x 76 slices: a whole series in a blink
PHANTOM_PATIENT = ("PHANTOM^HEMIPELVIS", "ACETA-0001")
JPEG2000_PATIENT = ("EXAMPLE^TOTALSEG", "TOTALSEG-0001")


@pytest.fixture(scope="session")
def needs_orthanc() -> str:
    """The Orthanc binary, or skip."""
    binary = orthanc_binary()
    if binary is None:
        pytest.skip("Orthanc is not installed (apt-get install orthanc; CI has it)")
    return binary


@pytest.fixture(scope="session")
def needs_dcmtk() -> None:
    """dcmtk's storescu, findscu and echoscu, or skip."""
    missing = dcmtk_missing()
    if missing:
        pytest.skip(
            f"dcmtk is not installed ({', '.join(missing)} missing; apt-get install dcmtk; CI has it)"
        )


@pytest.fixture(scope="session")
def phantom_series(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The phantom as a small uncompressed CT series (with its synthetic patient's name and ID)."""
    from acetadesk.sample.phantom import PhantomSpec, write_phantom_case

    folder = write_phantom_case(
        tmp_path_factory.mktemp("phantom3mm"), PhantomSpec(spacing=PHANTOM_SPACING_MM)
    )
    return sorted(folder.glob("*.dcm"))


@pytest.fixture(scope="session")
def jpeg2000_series(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The shared JPEG 2000 series with the UIDs a PACS needs filled in (the files have them empty).

    The pixel data stays JPEG 2000 lossless as it was; study, series and patient get fixed values.
    """
    import pydicom
    from pydicom.uid import CTImageStorage, generate_uid

    source = shared_data / "totalseg-example" / "example_ct_dicom"
    if not source.is_dir():
        pytest.skip("../shared/data/totalseg-example/example_ct_dicom is absent")
    out = tmp_path_factory.mktemp("jpeg2000")
    study = generate_uid(entropy_srcs=["acetadesk-test-totalseg-study"])
    series = generate_uid(entropy_srcs=["acetadesk-test-totalseg-series"])
    files = []
    for i, path in enumerate(sorted(p for p in source.iterdir() if p.is_file())):
        ds = pydicom.dcmread(path)
        ds.SOPClassUID = CTImageStorage
        ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID
        ds.StudyInstanceUID, ds.SeriesInstanceUID = study, series
        ds.PatientName, ds.PatientID = JPEG2000_PATIENT
        ds.SeriesNumber = 2
        target = out / f"IM{i:04d}.dcm"
        ds.save_as(target, enforce_file_format=True)
        files.append(target)
    return files


def series_uid(files: list[Path]) -> str:
    """The SeriesInstanceUID of a series' files."""
    import pydicom

    return str(pydicom.dcmread(files[0], stop_before_pixels=True).SeriesInstanceUID)


@pytest.fixture(scope="module")
def our_port() -> int:
    """The port our C-MOVE receiver listens on (registered in Orthanc as our AE)."""
    return free_port()


def start_orthanc(folder: Path, our_port: int, files: list[Path], **kwargs) -> Orthanc:
    """Orthanc in `folder` knowing our AE at 127.0.0.1:our_port, holding `files`."""
    orthanc = Orthanc(folder, {OUR_AE: ("127.0.0.1", our_port)}, **kwargs).start()
    try:
        orthanc.upload(files)
    except BaseException:
        orthanc.stop()
        raise
    return orthanc


@pytest.fixture(scope="module")
def orthanc(needs_orthanc, tmp_path_factory, our_port, phantom_series) -> Iterator[Orthanc]:
    """An Orthanc holding the phantom series, for the tests that only read from it."""
    folder = tmp_path_factory.mktemp("orthanc")
    server = start_orthanc(folder, our_port, phantom_series)
    yield server
    server.stop()
    shutil.rmtree(folder, ignore_errors=True)


def node_of(server: Orthanc, **kwargs):
    """The PacsNode of a running Orthanc."""
    from acetadesk.pacs.nodes import PacsNode

    return PacsNode("Test PACS", server.aet, "127.0.0.1", server.dicom_port, **kwargs)
