"""A damaged job record is moved aside and slicing goes on; a read-only one leaves nothing beside it
(issue 24: the record is a log, not a gate)."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest

from acetadesk.cli import main
from acetadesk.printing.jobs import JobRecord
from tests.unprivileged import as_nobody

from .conftest import box


def _damage(path: Path, how: str) -> None:
    if how == "truncated":
        with JobRecord(path) as record:
            for i in range(200):
                record.start("slice", f"2024-{i:03d}", settings={"pad": "x" * 400})
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 3])
    elif how == "garbage":
        path.write_bytes(os.urandom(8192))
    elif how == "wrong schema":
        db = sqlite3.connect(path)
        db.execute("CREATE TABLE jobs (name TEXT, due TEXT)")
        db.commit()
        db.close()
    elif how == "a folder":
        path.mkdir()
    elif how == "a dangling link":
        path.symlink_to(path.parent / "gone" / "jobs.sqlite")


@pytest.mark.parametrize("how", ["truncated", "garbage", "wrong schema", "a folder", "a dangling link"])
def test_a_damaged_record_is_moved_aside_and_a_new_one_works(tmp_path, how) -> None:
    db = tmp_path / "jobs.sqlite"
    _damage(db, how)
    with JobRecord(db) as record:
        job = record.start("slice", "2024-001", printer="UM2+")
        record.finish(job, "finished", "done")
        assert record.get(job)["outcome"] == "finished"
        assert "moved to jobs.sqlite.damaged-" in record.notice
    assert list(tmp_path.glob("jobs.sqlite.damaged-*"))
    with JobRecord(db) as record:  # the new record is a good one
        assert record.notice == "" and [j["case_label"] for j in record.list()] == ["2024-001"]


def test_slicing_goes_on_with_a_damaged_record(engine, tmp_path, monkeypatch, capsys) -> None:
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("ACETADESK_HOME", str(home))
    from acetadesk.base.paths import user_data_dir

    db = user_data_dir() / "jobs.sqlite"
    db.parent.mkdir(parents=True, exist_ok=True)
    db.write_bytes(b"SQLite format 3\x00" + os.urandom(4000))
    model = tmp_path / "box.stl"
    box(20, 20, 10).export(model)
    out = tmp_path / "box.gcode"
    assert main(["slice", str(model), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert out.is_file() and "moved to jobs.sqlite.damaged-" in err and "Traceback" not in err


def test_a_read_only_record_leaves_no_wal_or_shm(tmp_path, monkeypatch) -> None:
    folder = tmp_path / "data"
    folder.mkdir()
    db = folder / "jobs.sqlite"
    with JobRecord(db) as record:
        record.finish(record.start("slice", "2024-002"), "finished")
    db.chmod(0o444)
    folder.chmod(0o777)  # the folder is writable: only the record is not
    with as_nobody(tmp_path, monkeypatch):
        with JobRecord(db) as record:
            assert record.read_only and "read-only" in record.notice
            assert [j["case_label"] for j in record.list()] == ["2024-002"]
            job = record.start("slice", "2024-003")
            record.finish(job, "finished")
        left = sorted(p.name for p in folder.iterdir())
    assert left == ["jobs.sqlite"], left
