"""The print room's record: every slice and print job in SQLite, in the user's data folder.

A job holds a de-identified case label (never a patient's name), the model's file name and SHA-256,
the G-code's SHA-256, printer, settings, estimate, start, end, outcome, resends and the operator's
notes. A job still marked ``running`` whose process is gone (the program crashed, the laptop died)
is marked ``interrupted`` the next time the record is opened; nothing resumes it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import socket
import sqlite3
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from urllib.parse import quote

import psutil

from acetadesk.base.errors import PrintingError
from acetadesk.base.paths import user_data_dir

SCHEMA_VERSION = 1
BUSY_TIMEOUT_S: float = 10.0
"""How long a writer waits for another process (the UI and the CLI share the file)."""

OUTCOMES = ("running", "finished", "failed", "cancelled", "emergency-stop", "interrupted", "printing-from-sd")
KINDS = ("slice", "estimate", "print", "sd-upload", "sd-card")

CASE_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,39}$")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL,
    case_label TEXT NOT NULL,
    model_file TEXT,
    model_sha256 TEXT,
    gcode_file TEXT,
    gcode_sha256 TEXT,
    printer TEXT,
    port TEXT,
    settings_json TEXT,
    estimate_json TEXT,
    started_at TEXT NOT NULL,
    ended_at TEXT,
    outcome TEXT NOT NULL,
    message TEXT,
    lines_total INTEGER,
    lines_acked INTEGER,
    resends INTEGER,
    notes TEXT,
    pid INTEGER,
    pid_started REAL,
    host TEXT,
    heartbeat_at TEXT
);
CREATE INDEX IF NOT EXISTS jobs_started ON jobs(started_at);
"""


_COLUMNS = re.findall(r"^    (\w+) ", _SCHEMA.split("(", 1)[1], flags=re.MULTILINE)
"""The jobs table's columns, as the schema above names them."""
log = logging.getLogger(__name__)


def _writable(path: Path) -> bool:
    effective = os.access in os.supports_effective_ids  # as the user this process acts for
    return os.access(path, os.W_OK, effective_ids=effective) and os.access(
        path.parent, os.W_OK, effective_ids=effective
    )


class JobRecordError(PrintingError):
    """The job record cannot be read or written, or a value is not acceptable."""


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def file_sha256(path: Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def check_case_label(label: str) -> str:
    """A case label as stored: a short code such as ``2024-017`` (never a name)."""
    label = (label or "").strip()
    if not CASE_LABEL.match(label):
        raise JobRecordError(
            f"case label {label!r} is not allowed: use a de-identified code of letters, digits, "
            "'-', '_' or '.', at most 40 characters (e.g. 2024-017), never the patient's name"
        )
    return label


def _process_started(pid: int) -> float | None:
    try:
        return psutil.Process(pid).create_time()
    except (psutil.Error, OSError):
        return None


class JobRecord:
    """The SQLite job record (open one per thread or process)."""

    def __init__(self, path: Path | None = None) -> None:
        self.path = Path(path) if path else user_data_dir() / "jobs.sqlite"
        self.notice = ""
        """A sentence for the user when the record was moved aside or cannot be written."""
        self.read_only = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.is_symlink() and not self.path.exists():
            self._move_aside("it is a link to a file that does not exist")
        elif self.path.exists() and not self.path.is_file():
            self._move_aside("it is not a file")
        if self.path.is_file() and not _writable(self.path):
            self._open_read_only()
            return
        try:
            self._open()
        except sqlite3.OperationalError as exc:  # locked, or not writable here: not damage
            with contextlib.suppress(Exception):
                self._db.close()
            if "readonly" in str(exc) or "unable to open" in str(exc):
                self._open_read_only()
                return
            raise JobRecordError(f"cannot open the job record {self.path}: {exc}") from exc
        except sqlite3.DatabaseError as exc:  # truncated, garbage, another program's file
            with contextlib.suppress(Exception):
                self._db.close()
            self._move_aside(f"it is damaged ({exc})")
            try:
                self._open()
            except sqlite3.Error as again:
                raise JobRecordError(f"cannot open the job record {self.path}: {again}") from again
        self.mark_interrupted()

    def _open(self) -> None:
        self._db = sqlite3.connect(
            self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
        )
        self._db.row_factory = sqlite3.Row
        check = self._db.execute("PRAGMA quick_check").fetchone()
        if check is None or check[0] != "ok":
            raise sqlite3.DatabaseError(f"integrity check: {check[0] if check else 'no answer'}")
        columns = {row[1] for row in self._db.execute("PRAGMA table_info(jobs)")}
        missing = sorted(set(_COLUMNS) - columns)
        if columns and missing:
            raise sqlite3.DatabaseError(f"its jobs table has no {', '.join(missing[:3])}: another schema")
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA)
        self._db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    def _open_read_only(self) -> None:
        """A record this user may not write: read as it is (no -wal/-shm files made), jobs not added."""
        uri = f"file:{quote(str(self.path.resolve()))}?mode=ro&immutable=1"
        self.read_only = True
        self.notice = (
            f"the job record {self.path} is read-only: the jobs of this run are not recorded "
            "(make it writable to keep the record)"
        )
        log.info("%s", self.notice)
        try:
            self._db = sqlite3.connect(uri, uri=True, check_same_thread=False)
            self._db.row_factory = sqlite3.Row
            self._db.execute("SELECT count(*) FROM jobs").fetchone()
        except sqlite3.Error:
            self._db = sqlite3.connect(":memory:", check_same_thread=False)
            self._db.row_factory = sqlite3.Row
            self._db.executescript(_SCHEMA)

    def _move_aside(self, why: str) -> None:
        """Rename the record (and its -wal/-shm) out of the way; a new one is started."""
        stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
        aside = self.path.with_name(f"{self.path.name}.damaged-{stamp}")
        try:
            os.replace(self.path, aside)
        except OSError as exc:
            raise JobRecordError(
                f"the job record {self.path} cannot be used ({why}) nor moved aside ({exc.strerror}); "
                "move or delete it, then try again"
            ) from exc
        for extra in ("-wal", "-shm"):
            side = self.path.with_name(self.path.name + extra)
            with contextlib.suppress(OSError):
                if side.exists() or side.is_symlink():
                    os.replace(side, aside.with_name(aside.name + extra))
        self.notice = (
            f"the job record could not be used ({why}): it was moved to {aside.name} and a new one started"
        )
        log.info("%s", self.notice)

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    def __enter__(self) -> JobRecord:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def mark_interrupted(self) -> int:
        """Mark running jobs whose process has gone as ``interrupted``; return how many."""
        if self.read_only:
            return 0
        rows = self._db.execute(
            "SELECT id, pid, pid_started, host FROM jobs WHERE outcome='running'"
        ).fetchall()
        here = socket.gethostname()
        count = 0
        for row in rows:
            if row["host"] == here:
                started = _process_started(row["pid"]) if row["pid"] else None
                alive = started is not None and abs(started - (row["pid_started"] or 0)) < 1.0
                if alive:
                    continue
            else:
                continue  # another computer's job: it decides for itself
            self._db.execute(
                "UPDATE jobs SET outcome='interrupted', ended_at=?, message=? WHERE id=?",
                (
                    _now(),
                    (
                        "the program ended while this job ran (crash or power loss); it was not "
                        "resumed: check the printer and the print"
                    ),
                    row["id"],
                ),
            )
            count += 1
        return count

    def start(
        self,
        kind: str,
        case_label: str,
        *,
        model: Path | None = None,
        gcode: Path | None = None,
        printer: str = "",
        port: str = "",
        settings: Mapping[str, Any] | None = None,
        estimate: Mapping[str, Any] | None = None,
        lines_total: int | None = None,
    ) -> int:
        """Record that a job starts; returns its id."""
        if kind not in KINDS:
            raise JobRecordError(f"unknown job kind {kind!r}")
        label = check_case_label(case_label)
        if self.read_only:
            return -1  # not recorded (said once, when the record was opened)
        pid = os.getpid()
        cur = self._db.execute(
            "INSERT INTO jobs (kind, case_label, model_file, model_sha256, gcode_file, gcode_sha256, printer,"
            " port, settings_json, estimate_json, started_at, outcome, lines_total, pid, pid_started, host,"
            " heartbeat_at) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (
                kind,
                label,
                model.name if model else None,
                file_sha256(model) if model and model.is_file() else None,
                gcode.name if gcode else None,
                file_sha256(gcode) if gcode and gcode.is_file() else None,
                printer,
                port,
                json.dumps(dict(settings or {}), default=str),
                json.dumps(dict(estimate or {}), default=str),
                _now(),
                "running",
                lines_total,
                pid,
                _process_started(pid),
                socket.gethostname(),
                _now(),
            ),
        )
        if cur.lastrowid is None:  # sqlite sets it after every INSERT; never None here
            raise JobRecordError("the job record did not store the new job; try again")
        return cur.lastrowid

    def update(self, job_id: int, **fields: Any) -> None:
        """Set some fields of a job (gcode, lines_acked, resends, estimate, message...)."""
        allowed = {
            "gcode_file",
            "gcode_sha256",
            "lines_total",
            "lines_acked",
            "resends",
            "message",
            "estimate_json",
            "settings_json",
        }
        if "gcode" in fields:
            gcode = Path(fields.pop("gcode"))
            fields["gcode_file"] = gcode.name
            fields["gcode_sha256"] = file_sha256(gcode)
        if "estimate" in fields:
            fields["estimate_json"] = json.dumps(fields.pop("estimate"), default=str)
        bad = set(fields) - allowed
        if bad:
            raise JobRecordError(f"cannot set {sorted(bad)} of a job")
        if self.read_only or job_id < 0:
            return
        sets = ", ".join(f"{k}=?" for k in fields) + ", heartbeat_at=?"
        self._db.execute(f"UPDATE jobs SET {sets} WHERE id=?", (*fields.values(), _now(), job_id))

    def finish(self, job_id: int, outcome: str, message: str = "", **fields: Any) -> None:
        """Record how a job ended."""
        if outcome not in OUTCOMES or outcome == "running":
            raise JobRecordError(f"unknown outcome {outcome!r}")
        if fields:
            self.update(job_id, **fields)
        if self.read_only or job_id < 0:
            return
        self._db.execute(
            "UPDATE jobs SET outcome=?, message=?, ended_at=? WHERE id=?", (outcome, message, _now(), job_id)
        )

    def add_note(self, job_id: int, text: str) -> None:
        """Append an operator's note (kept with a time stamp)."""
        if self.read_only or job_id < 0:
            return
        row = self.get(job_id)
        notes = (row.get("notes") or "") + f"[{_now()}] {text.strip()}\n"
        self._db.execute("UPDATE jobs SET notes=? WHERE id=?", (notes, job_id))

    def get(self, job_id: int) -> dict[str, Any]:
        """One job as a dict."""
        row = self._db.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        if row is None:
            raise JobRecordError(f"no job {job_id} in the record")
        return _as_dict(row)

    def list(self, limit: int | None = None) -> list[dict[str, Any]]:
        """Jobs, newest first."""
        sql = "SELECT * FROM jobs ORDER BY id DESC" + (" LIMIT ?" if limit else "")
        rows = self._db.execute(sql, (limit,) if limit else ()).fetchall()
        return [_as_dict(r) for r in rows]

    def sd_print_on(self, port: str) -> dict[str, Any] | None:
        """A job printing from the SD card on ``port`` (opening the port would reset the printer)."""
        row = self._db.execute(
            "SELECT * FROM jobs WHERE outcome='printing-from-sd' AND port=? ORDER BY id DESC LIMIT 1", (port,)
        ).fetchone()
        return _as_dict(row) if row else None


def _as_dict(row: sqlite3.Row) -> dict[str, Any]:
    out = dict(row)
    for key in ("settings_json", "estimate_json"):
        raw = out.pop(key)
        out[key[:-5]] = json.loads(raw) if raw else {}
    for key in ("pid", "pid_started", "host"):
        out.pop(key, None)
    return out


class PrintJobRecorder:
    """Follows a `PrinterConnection` and writes a print job's progress and outcome to the record;
    after its job's end it writes nothing more (the next job on the connection has its own)."""

    HEARTBEAT_S: float = 2.0
    """How often progress is written while printing (the print room shows the record's figures)."""

    def __init__(self, record: JobRecord, job_id: int, close_when_done: bool = False) -> None:
        self.record = record
        self.job_id = job_id
        self._last = 0.0
        self._close = close_when_done
        self.done = False

    def __call__(self, event: Any) -> None:
        if self.done:
            return
        if event.kind == "progress" and time.monotonic() - self._last >= self.HEARTBEAT_S:
            self._last = time.monotonic()
            p = event.data
            self.record.update(self.job_id, lines_acked=p.lines_acked, resends=p.resends)
        elif event.kind == "job-ended":
            self.done = True
            outcome = event.data
            p = outcome.progress
            self.record.finish(
                self.job_id,
                outcome.outcome,
                outcome.message,
                lines_acked=p.lines_acked,
                lines_total=p.lines_total,
                resends=p.resends,
            )
            if self._close:
                self.record.close()
