"""Faults against a real Orthanc: killed in the middle of a retrieve, and thousands of matches."""

from __future__ import annotations

import io
import time
import zipfile

import pytest

from acetadesk.base.errors import LoadError, PacsError
from acetadesk.base.progress import Task
from acetadesk.imaging import incomplete
from acetadesk.pacs import query
from acetadesk.pacs.query import QueryCriteria
from acetadesk.pacs.retrieve import retrieve_series
from tests.pacs.conftest import OUR_AE, node_of, series_uid, start_orthanc
from tests.pacs.peers import Orthanc


@pytest.mark.slow
@pytest.mark.parametrize("method", ["get", "move"])
def test_orthanc_killed_mid_retrieve_then_resumed(needs_orthanc, tmp_path, our_port, phantom_series, method):
    from acetadesk.imaging.load import load_ct

    folder = tmp_path / "orthanc"
    server = start_orthanc(folder, our_port, phantom_series)
    dest = tmp_path / "series"
    uid = series_uid(phantom_series)
    kill_after = 20

    def progress(stage: str, fraction: float) -> None:
        if fraction * len(phantom_series) >= kill_after and server.process.poll() is None:
            server.kill()  # SIGKILL: no goodbye to the association

    try:
        started = time.monotonic()
        with pytest.raises(PacsError) as exc:
            retrieve_series(
                node_of(server), OUR_AE, uid, dest, method=method, our_port=our_port, our_host="127.0.0.1",
                task=Task(progress),
            )  # fmt: skip
        assert time.monotonic() - started < 30  # said at once, not after a long timeout
    finally:
        server.stop()
    message = str(exc.value)
    assert "broke off after" in message and "marked incomplete" in message and "\n" not in message
    arrived = len(list(dest.glob("*.dcm")))
    assert kill_after <= arrived < len(phantom_series)
    assert incomplete.is_marked(dest)
    with pytest.raises(LoadError, match="the series is incomplete"):
        load_ct(dest)  # never opened as a whole CT

    # the PACS is back (same storage): the next retrieve fetches only what is missing
    server = Orthanc(folder, {OUR_AE: ("127.0.0.1", our_port)})
    server.start()
    try:
        assert server.instance_count() == len(phantom_series)
        r = retrieve_series(
            node_of(server), OUR_AE, uid, dest, method=method, our_port=our_port, our_host="127.0.0.1"
        )
    finally:
        server.stop()
    assert r.complete and r.already == arrived and r.received == len(phantom_series) - arrived
    assert r.duplicates == 0  # every image crossed the network once
    assert not incomplete.is_marked(dest)
    assert load_ct(dest).shape_ijk[2] == len(phantom_series)


def _many_studies(count: int) -> bytes:
    """A ZIP of `count` tiny CT images, each its own study (what a busy PACS holds)."""
    import numpy as np
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    buffer = io.BytesIO()
    pixels = np.zeros((2, 2), np.int16).tobytes()
    with zipfile.ZipFile(buffer, "w") as archive:
        for i in range(count):
            ds = Dataset()
            ds.file_meta = FileMetaDataset()
            ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
            ds.file_meta.MediaStorageSOPClassUID = ds.SOPClassUID = CTImageStorage
            ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
            ds.StudyInstanceUID, ds.SeriesInstanceUID = generate_uid(), generate_uid()
            ds.PatientID, ds.PatientName = f"P{i:05d}", f"MANY^PATIENT{i:05d}"
            ds.StudyDate = f"20{10 + i % 16:02d}{1 + i % 12:02d}{1 + i % 28:02d}"
            ds.Modality = "CT"
            ds.Rows = ds.Columns = 2
            ds.BitsAllocated = ds.BitsStored = 16
            ds.HighBit, ds.PixelRepresentation, ds.SamplesPerPixel = 15, 1, 1
            ds.PhotometricInterpretation = "MONOCHROME2"
            ds.PixelData = pixels
            one = io.BytesIO()
            ds.save_as(one, enforce_file_format=True)
            archive.writestr(f"{i}.dcm", one.getvalue())
    return buffer.getvalue()


@pytest.mark.slow
def test_thousands_of_matches_are_cut_off_not_frozen(needs_orthanc, tmp_path, our_port):
    count, limit = 2000, 50
    server = start_orthanc(tmp_path / "orthanc", our_port, [])
    try:
        server.request("POST", "/instances", _many_studies(count), "application/zip")
        assert server.instance_count() == count
        node = node_of(server)
        reports: list[float] = []
        started = time.monotonic()
        result = query.find(
            node, OUR_AE, QueryCriteria(), limit=limit, task=Task(lambda _s, f: reports.append(f))
        )
        took = time.monotonic() - started
        assert result.truncated and len(result.studies) == limit
        assert (
            f"more than {limit} studies match" in result.summary() and "narrow the search" in result.summary()
        )
        assert len(reports) >= limit  # the window's progress moved with every match
        dates = [s.study_date for s in result.studies]
        assert dates == sorted(dates, reverse=True)
        # the search stopped at the limit (C-CANCEL), and the association is still good for more
        assert took < 20
        assert query.echo(node, OUR_AE) > 0
        # Cancel while the matches pour in ends the search at once
        task = Task()
        seen = []

        def cancel_soon(_stage: str, fraction: float) -> None:
            seen.append(fraction)
            if len(seen) == 10:
                task.cancel.cancel()

        task.progress = cancel_soon
        from acetadesk.base.errors import Cancelled

        started = time.monotonic()
        with pytest.raises(Cancelled):
            query.find(node, OUR_AE, QueryCriteria(), limit=count, task=task)
        assert time.monotonic() - started < 10
    finally:
        server.stop()
