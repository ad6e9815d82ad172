"""Query/retrieve against a real Orthanc (Debian's), started on loopback ports by the fixtures.

Echo, find (each criterion), get and move of the phantom series and of the shared JPEG 2000
series; every image retrieved once; the loader opens what arrived; the command line's refusals
(a wrong AE title, nothing on the port, an unknown series) are one sentence each with exit 2.
"""

from __future__ import annotations

import json
import logging
import stat

import pytest

from acetadesk.base.errors import PacsError
from acetadesk.base.progress import Task
from acetadesk.cli import main
from acetadesk.pacs import query
from acetadesk.pacs.query import QueryCriteria
from acetadesk.pacs.retrieve import retrieve_series
from tests.pacs.conftest import OUR_AE, PHANTOM_PATIENT, node_of, series_uid, start_orthanc
from tests.pacs.peers import free_port


def test_echo_answers_and_measures(orthanc):
    assert query.echo(node_of(orthanc), OUR_AE) > 0


def test_find_lists_studies_with_their_series(orthanc, phantom_series):
    node = node_of(orthanc)
    result = query.find(node, OUR_AE, QueryCriteria(patient_id=PHANTOM_PATIENT[1]))
    assert not result.truncated
    assert [s.patient_name for s in result.studies] == [PHANTOM_PATIENT[0]]
    (series,) = result.series()
    assert series.series_uid == series_uid(phantom_series)
    assert series.images == len(phantom_series) and series.modality == "CT"
    assert series.description == "Phantom CT 0.75 mm"
    assert "PHANTOM" not in repr(result.studies[0])  # the patient stays out of logs and tracebacks
    # each criterion narrows: a wildcard name matches, another ID, date range or modality does not
    assert query.find(node, OUR_AE, QueryCriteria(patient_name="PHANTOM^*")).series()
    assert not query.find(node, OUR_AE, QueryCriteria(patient_id="SOMEONE-ELSE")).studies
    assert query.find(node, OUR_AE, QueryCriteria(study_date="20261201-20261231")).studies
    assert not query.find(node, OUR_AE, QueryCriteria(study_date="20200101-20201231")).studies
    assert not query.find(node, OUR_AE, QueryCriteria(modality="MR")).studies


def test_get_and_move_fetch_every_image_once_and_the_loader_opens_it(
    orthanc, our_port, phantom_series, tmp_path
):
    from acetadesk.imaging.load import load_ct

    node, uid = node_of(orthanc), series_uid(phantom_series)
    seen: list[float] = []
    got = retrieve_series(node, OUR_AE, uid, tmp_path / "get", task=Task(lambda _s, f: seen.append(f)))
    assert got.complete and got.received == len(phantom_series) and got.duplicates == 0
    assert len(seen) >= len(phantom_series) and max(seen) == 1.0  # a report per image
    moved = retrieve_series(
        node, OUR_AE, uid, tmp_path / "move", method="move", our_port=our_port, our_host="127.0.0.1"
    )
    assert moved.complete and moved.received == len(phantom_series) and moved.duplicates == 0
    for folder in (tmp_path / "get", tmp_path / "move"):
        files = sorted(folder.glob("*.dcm"))
        assert len(files) == len(phantom_series)
        assert {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o600}
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        vol = load_ct(folder)
        assert vol.shape_ijk == (60, 60, len(phantom_series))
    again = retrieve_series(node, OUR_AE, uid, tmp_path / "get")  # all there: nothing asked for
    assert again.complete and again.received == 0 and again.already == len(phantom_series)


@pytest.mark.shared_data
def test_jpeg2000_series_comes_as_stored_and_loads(needs_orthanc, tmp_path, our_port, jpeg2000_series):
    import pydicom

    from acetadesk.imaging.load import load_ct

    server = start_orthanc(tmp_path / "orthanc", our_port, jpeg2000_series)
    try:
        node = node_of(server)
        for method in ("get", "move"):
            r = retrieve_series(
                node, OUR_AE, series_uid(jpeg2000_series), tmp_path / method, method=method,
                our_port=our_port, our_host="127.0.0.1",
            )  # fmt: skip
            assert r.complete and r.received == len(jpeg2000_series)
            files = sorted((tmp_path / method).glob("*.dcm"))
            syntax = {
                str(pydicom.dcmread(p, stop_before_pixels=True).file_meta.TransferSyntaxUID) for p in files
            }
            assert syntax == {"1.2.840.10008.1.2.4.90"}  # JPEG 2000 lossless, not transcoded
            vol = load_ct(tmp_path / method)
            assert vol.shape_ijk == (512, 512, len(jpeg2000_series))
            assert -1100 < float(vol.array.min()) < -900 and vol.array.max() > 1000  # air and bone, in HU
    finally:
        server.stop()


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_echo_find_get(orthanc, phantom_series, tmp_path, capsys):
    address = f"127.0.0.1:{orthanc.dicom_port}"
    status, out, _ = _cli(capsys, "pacs", "echo", address, "--ae", orthanc.aet)
    assert status == 0 and "answered C-ECHO from ACETADESK" in out
    status, out, _ = _cli(capsys, "pacs", "find", address, "--ae", orthanc.aet, "--modality", "CT", "--json")
    rows = json.loads(out)
    assert status == 0 and len(rows) == 1
    assert {"study_uid", "series_uid", "modality", "description", "images"} <= set(rows[0])
    assert rows[0]["images"] == len(phantom_series) and "patient_name" not in rows[0]
    status, out, _ = _cli(capsys, "pacs", "find", address, "--ae", orthanc.aet, "--patient-id", "ACETA-0001")
    assert status == 0 and rows[0]["series_uid"] in out and "PHANTOM" not in out  # names only if asked
    status, out, _ = _cli(capsys, "pacs", "find", address, "--ae", orthanc.aet, "--show-patient")
    assert "PHANTOM^HEMIPELVIS" in out
    parent = tmp_path / "cases"
    parent.mkdir(mode=0o755)
    parent.chmod(0o755)
    dest = parent / "series"
    status, out, _ = _cli(
        capsys,
        "pacs",
        "get",
        address,
        "--ae",
        orthanc.aet,
        "--series",
        rows[0]["series_uid"],
        "--out",
        str(dest),
    )
    assert status == 0 and f"{len(phantom_series)} of {len(phantom_series)}, complete" in out
    assert len(list(dest.glob("*.dcm"))) == len(phantom_series)
    assert stat.S_IMODE(dest.stat().st_mode) == 0o700  # the series folder is owner-only,
    assert stat.S_IMODE(parent.stat().st_mode) == 0o755  # the user's own folder is left as it was


def _one_sentence(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("acetadesk: "), err
    assert "Traceback" not in err
    return lines[0]


def test_cli_refusals_are_one_sentence_with_status_2(orthanc, tmp_path, capsys):
    address = f"127.0.0.1:{orthanc.dicom_port}"
    status, _, err = _cli(capsys, "pacs", "echo", address, "--ae", "NOT_ORTHANC")
    assert status == 2 and "refused the association: it is not called NOT_ORTHANC" in _one_sentence(err)
    status, _, err = _cli(capsys, "pacs", "find", f"127.0.0.1:{free_port()}", "--ae", "ORTHANC")
    assert status == 2 and "Nothing listens on" in _one_sentence(err) and "check the port" in err
    status, _, err = _cli(
        capsys, "pacs", "get", address, "--ae", "ORTHANC", "--series", "1.2.3.4", "--out", str(tmp_path / "x")
    )
    assert status == 2 and "holds no series 1.2.3.4" in _one_sentence(err)
    status, _, err = _cli(
        capsys, "pacs", "get", address, "--ae", "ORTHANC", "--series", "not-a-uid", "--out", str(tmp_path)
    )
    assert status == 2 and "is not a series UID" in _one_sentence(err)
    status, _, err = _cli(capsys, "pacs", "find", address, "--ae", "ORTHANC", "--study-date", "2026-12-01")
    assert status == 2 and "YYYYMMDD" in _one_sentence(err)
    status, _, err = _cli(capsys, "pacs", "find", "nohost.invalid:104", "--ae", "ORTHANC")
    assert status == 2 and "is not known here" in _one_sentence(err)
    status, _, err = _cli(capsys, "pacs", "echo", address, "--ae", "A_TITLE_FAR_TOO_LONG")
    assert status == 2 and "at most 16" in _one_sentence(err)
    # Orthanc does not know this calling AE: it drops the association at the query
    status, _, err = _cli(capsys, "pacs", "find", address, "--ae", "ORTHANC", "--our-ae", "STRANGER")
    assert status == 2 and "ask its administrator to register STRANGER" in _one_sentence(err)


def test_patient_identity_never_reaches_the_logs(orthanc, phantom_series, tmp_path, caplog, monkeypatch):
    """Even with pynetdicom at DEBUG (it logs every message it sends and receives)."""
    library = logging.getLogger("pynetdicom")
    monkeypatch.setattr(library, "propagate", True)
    caplog.set_level(logging.DEBUG)
    caplog.set_level(logging.DEBUG, logger="pynetdicom")
    node = node_of(orthanc)
    query.find(node, OUR_AE, QueryCriteria(patient_name="PHANTOM*"))
    retrieve_series(node, OUR_AE, series_uid(phantom_series), tmp_path / "s")
    text = caplog.text
    assert "Find SCP Response" in text or "C-FIND" in text, (
        "pynetdicom logged nothing: the check would be empty"
    )
    assert "retrieved" in text  # our own record of it
    for secret in PHANTOM_PATIENT:
        assert secret not in text


def test_cancel_stops_a_retrieve_and_marks_it_incomplete(orthanc, phantom_series, tmp_path):
    from acetadesk.base.errors import Cancelled
    from acetadesk.imaging import incomplete

    task = Task()

    def progress(stage: str, fraction: float) -> None:
        if fraction > 0.2:
            task.cancel.cancel()

    task.progress = progress
    with pytest.raises(Cancelled):
        retrieve_series(node_of(orthanc), OUR_AE, series_uid(phantom_series), tmp_path / "c", task=task)
    assert incomplete.is_marked(tmp_path / "c")
    assert 0 < len(list((tmp_path / "c").glob("*.dcm"))) < len(phantom_series)
    finished = retrieve_series(node_of(orthanc), OUR_AE, series_uid(phantom_series), tmp_path / "c")
    assert (
        finished.complete
        and finished.already > 0
        and finished.already + finished.received == len(phantom_series)
    )
    assert finished.duplicates == 0 and not incomplete.is_marked(tmp_path / "c")


def test_a_pacs_that_refuses_c_get_to_us_is_said_so(needs_orthanc, tmp_path, our_port, phantom_series):
    modality = {"AET": OUR_AE, "Host": "127.0.0.1", "Port": our_port, "AllowGet": False}
    server = start_orthanc(
        tmp_path / "o", our_port, phantom_series[:3], extra={"DicomModalities": {"us": modality}}
    )
    try:
        node = node_of(server)
        assert query.find(node, OUR_AE, QueryCriteria()).series()  # queries are allowed
        with pytest.raises(PacsError) as exc:
            retrieve_series(node, OUR_AE, series_uid(phantom_series), tmp_path / "x")
        message = str(exc.value)
        assert "broke off the connection when asked for the C-GET" in message and "\n" not in message
        # nothing came: the folder is marked, so a later look at it does not take it for a CT
        from acetadesk.imaging import incomplete

        assert incomplete.is_marked(tmp_path / "x")
    finally:
        server.stop()


@pytest.mark.slow
def test_back_to_back_queries_on_one_association_lose_no_answer(orthanc, phantom_series):
    """pynetdicom issue 875: a request sent while its reactor wakes loses its first answer (about
    1 in 70 here without `park_reactor`); a search sends one series query per study in a row."""
    from pynetdicom import build_context

    from acetadesk.pacs.association import FIND, connect

    node = node_of(orthanc)
    import pydicom

    study = str(pydicom.dcmread(phantom_series[0], stop_before_pixels=True).StudyInstanceUID)
    counts = []
    with connect(node, OUR_AE, [build_context(FIND)]) as assoc:
        for _ in range(300):
            found, _ = query.matches(assoc, query.series_query(study), node, 10, Task())
            counts.append(len(found))
    assert counts == [1] * 300
