"""Autosave and crash recovery: a running session holds a lock file in the user's data folder naming
its case folder; a lock whose process is gone marks a session that ended without closing, and
`recoverable_sessions()` offers its case to reopen."""

from __future__ import annotations

import json
import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path

from acetadesk.base.errors import CaseError
from acetadesk.base.files_atomic import atomic_write
from acetadesk.base.paths import user_data_dir
from acetadesk.case.manifest import CASE_SUFFIX, MANIFEST, Case, now_iso
from acetadesk.case.store import open_case


def autosave_root() -> Path:
    """Where unsaved cases are autosaved."""
    path = user_data_dir() / "autosave"
    path.mkdir(parents=True, exist_ok=True)
    return path


def autosave_folder(case: Case) -> Path:
    """The autosave folder of a case that has no folder of its own yet."""
    return autosave_root() / f"{case.case_id}{CASE_SUFFIX}"


def _sessions_dir() -> Path:
    path = user_data_dir() / "sessions"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _pid_alive(pid: int) -> bool:
    try:
        import psutil

        return psutil.pid_exists(pid)
    except ImportError:  # pragma: no cover - psutil is a dependency
        try:
            os.kill(pid, 0)
        except OSError:
            return False
        return True


@dataclass
class Recovery:
    """A session that ended without closing, and the case it was working on."""

    lock: Path
    folder: Path
    label: str
    modified: str
    autosaved: bool  # True when the case lives in the autosave area (never saved by the user)


class SessionLock:
    """The lock a running session holds; it names the case folder the session autosaves into."""

    def __init__(self) -> None:
        self.path = _sessions_dir() / f"{os.getpid()}-{uuid.uuid4().hex[:6]}.lock"
        self.folder: Path | None = None

    def update(self, folder: Path | None) -> None:
        """Point the lock at the case folder now being worked on (None: no case)."""
        self.folder = Path(folder) if folder else None
        data = {"pid": os.getpid(), "started": now_iso(), "folder": str(self.folder) if folder else None}
        atomic_write(self.path, json.dumps(data))

    def release(self) -> None:
        """Remove the lock (a clean exit)."""
        self.path.unlink(missing_ok=True)


def recoverable_sessions() -> list[Recovery]:
    """Sessions whose process is gone while their lock stayed: their cases can be reopened."""
    out = []
    for lock in sorted(_sessions_dir().glob("*.lock")):
        try:
            data = json.loads(lock.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            lock.unlink(missing_ok=True)
            continue
        pid = int(data.get("pid", -1))
        if pid == os.getpid() or _pid_alive(pid):
            continue  # this session, or one still running
        folder = Path(data["folder"]) if data.get("folder") else None
        if folder is None or not (folder / MANIFEST).is_file():
            lock.unlink(missing_ok=True)
            continue
        try:
            case = open_case(folder).case
        except CaseError:
            lock.unlink(missing_ok=True)
            continue
        out.append(
            Recovery(
                lock, folder, case.label, case.modified, folder.parent.resolve() == autosave_root().resolve()
            )
        )
    return out


def dismiss_recovery(recovery: Recovery, delete_autosave: bool = False) -> None:
    """Forget a crashed session; optionally delete its autosaved (never user-saved) case."""
    recovery.lock.unlink(missing_ok=True)
    if delete_autosave and recovery.autosaved:
        shutil.rmtree(recovery.folder, ignore_errors=True)
