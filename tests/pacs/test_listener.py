"""The listener against dcmtk (storescu as the scanner, echoscu and findscu as a second peer)."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from acetadesk.imaging import incomplete
from acetadesk.pacs.listener import Listener, ReceivedSeries
from acetadesk.pacs.store import SeriesStore
from tests.pacs.conftest import OUR_AE, PHANTOM_PATIENT, series_uid

SCANNER = "CT_SCANNER"


def _listener(root: Path, reports: list[ReceivedSeries], max_bytes: int = 10**9, **kwargs) -> Listener:
    store = SeriesStore(root, max_bytes, min_free_bytes=0)
    return Listener(store, OUR_AE, [SCANNER], "127.0.0.1", 0, on_series=reports.append, **kwargs).start()


def storescu(
    port: int, files: list[Path], calling: str = SCANNER, called: str = OUR_AE, options: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    """dcmtk's storescu sending `files` in one association."""
    return subprocess.run(
        ["storescu", *options, "-aet", calling, "-aec", called, "127.0.0.1", str(port), *map(str, files)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _wait(condition, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError("timed out")


def test_storescu_pushes_a_series_and_all_of_it_is_stored(needs_dcmtk, phantom_series, tmp_path):
    from acetadesk.imaging.load import load_ct

    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports)
    try:
        done = storescu(listener.port, phantom_series)
        assert done.returncode == 0, done.stderr
        _wait(lambda: bool(reports))
    finally:
        listener.stop()
    (report,) = reports
    folder = tmp_path / "received" / series_uid(phantom_series)
    assert report.folder == folder and report.complete and report.images == len(phantom_series)
    assert report.calling_ae == SCANNER and report.modality == "CT"
    assert PHANTOM_PATIENT[0] not in report.line() and PHANTOM_PATIENT[0] in report.line(show_patient=True)
    assert len(list(folder.glob("*.dcm"))) == len(phantom_series) and not incomplete.is_marked(folder)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert {stat.S_IMODE(p.stat().st_mode) for p in folder.iterdir()} == {0o600}
    assert load_ct(folder).shape_ijk[2] == len(phantom_series)


def test_a_calling_ae_not_allowed_is_rejected_and_nothing_stored(needs_dcmtk, phantom_series, tmp_path):
    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports)
    try:
        stranger = storescu(listener.port, phantom_series[:3], calling="INTRUDER")
        wrong_name = storescu(listener.port, phantom_series[:3], called="SOMEONE_ELSE")
    finally:
        listener.stop()
    assert stranger.returncode != 0
    assert "Calling AE Title Not Recognized" in stranger.stderr + stranger.stdout
    assert wrong_name.returncode != 0
    assert "Called AE Title Not Recognized" in wrong_name.stderr + wrong_name.stdout
    assert list((tmp_path / "received").iterdir()) == [] and reports == []


def test_echoscu_and_findscu_against_the_listener(needs_dcmtk, phantom_series, tmp_path):
    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports)
    try:
        echo = subprocess.run(
            ["echoscu", "-aet", SCANNER, "-aec", OUR_AE, "127.0.0.1", str(listener.port)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert echo.returncode == 0, echo.stderr
        assert storescu(listener.port, phantom_series).returncode == 0
        _wait(lambda: bool(reports))
        common = ["findscu", "-v", "-S", "-aet", SCANNER, "-aec", OUR_AE, "127.0.0.1", str(listener.port)]
        studies = subprocess.run(
            [*common, "-k", "QueryRetrieveLevel=STUDY", "-k", f"PatientID={PHANTOM_PATIENT[1]}",
             "-k", "StudyInstanceUID", "-k", "PatientName", "-k", "NumberOfStudyRelatedInstances"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        series = subprocess.run(
            [*common, "-k", "QueryRetrieveLevel=SERIES", "-k", "Modality=CT", "-k", "SeriesInstanceUID",
             "-k", "NumberOfSeriesRelatedInstances", "-k", "StudyInstanceUID"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        nobody = subprocess.run(
            [*common, "-k", "QueryRetrieveLevel=STUDY", "-k", "PatientID=NOBODY", "-k", "StudyInstanceUID"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        listener.stop()
    out = studies.stdout + studies.stderr
    assert studies.returncode == 0, out
    assert PHANTOM_PATIENT[0] in out and f"[{len(phantom_series)}]" in out
    out = series.stdout + series.stderr
    assert series.returncode == 0 and series_uid(phantom_series) in out
    out = nobody.stdout + nobody.stderr
    assert nobody.returncode == 0 and "Find Response" not in out.replace("Received Final Find Response", "")


def test_a_sender_that_breaks_off_leaves_the_series_marked(phantom_series, tmp_path):
    from pynetdicom import AE
    from pynetdicom.sop_class import CTImageStorage  # type: ignore[attr-defined]

    from acetadesk.imaging.load import load_ct

    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports)
    try:
        sender = AE(ae_title=SCANNER)
        sender.add_requested_context(CTImageStorage)
        assoc = sender.associate("127.0.0.1", listener.port, ae_title=OUR_AE)
        assert assoc.is_established
        for path in phantom_series[:10]:
            assert assoc.send_c_store(path).Status == 0
        assoc.abort()  # the scanner crashed
        _wait(lambda: bool(reports))
    finally:
        listener.stop()
    (report,) = reports
    assert not report.complete and report.images == 10 and "INCOMPLETE" in report.line()
    assert incomplete.is_marked(report.folder)
    with pytest.raises(Exception, match="the series is incomplete"):
        load_ct(report.folder)


def test_the_disk_cap_refuses_what_does_not_fit(needs_dcmtk, phantom_series, tmp_path):
    size = phantom_series[0].stat().st_size
    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports, max_bytes=int(size * 10.5))
    try:
        done = storescu(listener.port, phantom_series[:20])
        _wait(lambda: bool(reports))
    finally:
        listener.stop()
    (report,) = reports
    assert report.images == 10 and report.refused >= 1 and not report.complete  # storescu stops at a refusal
    assert done.returncode != 0  # the scanner is told (dcmtk: "Out of Resources" with -v)
    assert incomplete.is_marked(report.folder)


@pytest.mark.shared_data
def test_acetadesk_listen_receives_jpeg2000_and_stops_on_sigterm(needs_dcmtk, jpeg2000_series, tmp_path):
    from tests.pacs.peers import free_port

    port = free_port()
    out = tmp_path / "received"
    proc = subprocess.Popen(
        [sys.executable, "-m", "acetadesk", "listen", "--port", str(port), "--ae", OUR_AE, "--allow",
         f"OTHER,{SCANNER}", "--out", str(out), "--host", "127.0.0.1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ),
    )  # fmt: skip
    try:
        first = proc.stdout.readline()
        assert f"listening as {OUR_AE} on 127.0.0.1:{port}, accepting OTHER, {SCANNER}" in first, first
        done = storescu(port, jpeg2000_series, options=("-xv",))  # it proposes JPEG 2000 lossless
        assert done.returncode == 0, done.stderr
        line = proc.stdout.readline()
        proc.send_signal(signal.SIGTERM)
        rest, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert f"received series {series_uid(jpeg2000_series)}" in line
    assert f"(CT, {len(jpeg2000_series)} images) from {SCANNER}" in line
    assert "EXAMPLE" not in line + rest  # no patient names unless asked
    assert "listener stopped (SIGTERM)" in rest
    folder = out / series_uid(jpeg2000_series)
    assert len(list(folder.glob("*.dcm"))) == len(jpeg2000_series)
    assert stat.S_IMODE(out.stat().st_mode) == 0o700


def test_cli_listen_refuses_bad_input_in_one_sentence(tmp_path, capsys):
    from acetadesk.cli import main
    from tests.pacs.peers import free_port

    port, out = str(free_port()), str(tmp_path / "in")
    cases = [
        (["--allow", "", "--out", out, "--port", port], "Allow at least one calling AE title"),
        (["--allow", "A\\B", "--out", out, "--port", port], "no backslash"),
        (["--allow", "X", "--out", str(tmp_path / "no" / "such"), "--port", port], "does not exist"),
        (["--allow", "X", "--out", out, "--port", "70000"], "out of range"),
        (["--allow", "X", "--out", out, "--port", port, "--host", "203.0.113.77"], "has no address"),
    ]
    for argv, words in cases:
        assert main(["listen", *argv]) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize(
    ("encoder", "propose", "syntax"),
    [
        ("dcmcjpeg", "-xs", "1.2.840.10008.1.2.4.70"),  # JPEG lossless, first-order prediction
        ("dcmcjpls", "-xt", "1.2.840.10008.1.2.4.80"),  # JPEG-LS lossless
        ("dcmcrle", "-xr", "1.2.840.10008.1.2.5"),  # RLE lossless
    ],
)
def test_compressed_pushes_are_stored_as_sent_and_load_the_same(
    needs_dcmtk, phantom_series, tmp_path, encoder, propose, syntax
):
    """dcmtk compresses the phantom (its own encoders) and pushes it in that syntax."""
    import shutil as sh

    import numpy as np
    import pydicom

    from acetadesk.imaging.load import load_ct

    if sh.which(encoder) is None:
        pytest.skip(f"{encoder} (dcmtk) is not installed")
    files = []
    (tmp_path / "compressed").mkdir()
    for p in phantom_series[:12]:
        out = tmp_path / "compressed" / p.name
        subprocess.run([encoder, str(p), str(out)], check=True, capture_output=True, timeout=60)
        files.append(out)
    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports)
    try:
        done = storescu(listener.port, files, options=(propose,))
        assert done.returncode == 0, done.stderr
        _wait(lambda: bool(reports))
    finally:
        listener.stop()
    folder = reports[0].folder
    stored = sorted(folder.glob("*.dcm"))
    assert len(stored) == 12
    assert {str(pydicom.dcmread(p, stop_before_pixels=True).file_meta.TransferSyntaxUID) for p in stored} == {
        syntax
    }
    (tmp_path / "plain").mkdir()
    for p in phantom_series[:12]:
        (tmp_path / "plain" / p.name).write_bytes(p.read_bytes())
    assert np.array_equal(load_ct(folder).array, load_ct(tmp_path / "plain").array)  # lossless, same HU


def test_the_listener_logs_no_patient_even_at_debug(phantom_series, tmp_path, caplog, monkeypatch):
    import logging

    from pydicom.dataset import Dataset
    from pynetdicom import AE
    from pynetdicom.sop_class import (  # type: ignore[attr-defined]
        CTImageStorage,
        StudyRootQueryRetrieveInformationModelFind,
    )

    monkeypatch.setattr(logging.getLogger("pynetdicom"), "propagate", True)
    caplog.set_level(logging.DEBUG)
    caplog.set_level(logging.DEBUG, logger="pynetdicom")
    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports)
    try:
        sender = AE(ae_title=SCANNER)
        sender.add_requested_context(CTImageStorage)
        sender.add_requested_context(StudyRootQueryRetrieveInformationModelFind)
        assoc = sender.associate("127.0.0.1", listener.port, ae_title=OUR_AE)
        for path in phantom_series[:5]:
            assert assoc.send_c_store(path).Status == 0
        assoc.release()
        _wait(lambda: bool(reports))  # the series is whole once its association ended: now it is found
        assoc = sender.associate("127.0.0.1", listener.port, ae_title=OUR_AE)
        q = Dataset()
        q.QueryRetrieveLevel, q.PatientName, q.PatientID, q.StudyInstanceUID = "STUDY", "PHANTOM*", "", ""
        model = StudyRootQueryRetrieveInformationModelFind
        answers = [ident for _status, ident in assoc.send_c_find(q, model)]
        assoc.release()
    finally:
        listener.stop()
    assert any(a is not None and a.PatientID == PHANTOM_PATIENT[1] for a in answers)  # it was answered
    assert "Received Store Request" in caplog.text or "C-STORE" in caplog.text  # pynetdicom did log
    for secret in PHANTOM_PATIENT:
        assert secret not in caplog.text


def test_a_release_whose_close_is_seen_first_is_still_a_whole_series(phantom_series, tmp_path, monkeypatch):
    """pynetdicom may report the sender's close (its DUL thread) before the release (the association's
    thread): held back here on purpose, the series must still be whole, not 'broken off'."""
    from pynetdicom import AE, events
    from pynetdicom.sop_class import CTImageStorage  # type: ignore[attr-defined]

    trigger = events.trigger

    def late_release(assoc, event, attrs=None):
        if event is events.EVT_RELEASED and assoc.is_acceptor:
            time.sleep(0.5)  # the sender has its answer and closes meanwhile
        return trigger(assoc, event, attrs)

    monkeypatch.setattr(events, "trigger", late_release)
    reports: list[ReceivedSeries] = []
    listener = _listener(tmp_path / "received", reports)
    try:
        sender = AE(ae_title=SCANNER)
        sender.add_requested_context(CTImageStorage)
        assoc = sender.associate("127.0.0.1", listener.port, ae_title=OUR_AE)
        for path in phantom_series[:3]:
            assert assoc.send_c_store(path).Status == 0
        assoc.release()
        _wait(lambda: bool(reports))
        time.sleep(0.7)  # the held-back release has come too
    finally:
        listener.stop()
    assert len(reports) == 1 and reports[0].complete and reports[0].images == 3
    assert not incomplete.is_marked(reports[0].folder)
