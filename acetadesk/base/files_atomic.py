"""Writing output files so that a crash, a kill or a full disk never leaves half a file.

Every file the program makes for the user goes through `atomic_output`: the content is written to a
hidden temporary name in the target's own folder, flushed to the disk (`fsync`), then moved over the
target with `os.replace`, which is atomic on one file system. A previous file at the target stays as
it was until the new one is complete; on any error the temporary file is removed.

`check_writable` is called before long work, so an unwritable or missing folder is said in one
sentence before the filter or the slicer runs, not after.
"""

from __future__ import annotations

import errno
import getpass
import os
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from acetadesk.base.errors import ExportError

STALE_PART_S = 60.0
"""A partial file untouched this long, whose writer no longer runs here, is left over: removed."""

TEMP_PREFIX = ".acetadesk-tmp-"
"""Temporary files beside a target start with this (hidden on Unix; easy to recognise and remove)."""


def current_user() -> str:
    """The name of the user the program runs as (for 'permission denied' messages)."""
    if hasattr(os, "geteuid"):  # the effective user decides what may be read, whatever $USER says
        try:
            import pwd

            return pwd.getpwuid(os.geteuid()).pw_name
        except (ImportError, KeyError):  # no name for this uid (containers): the number says it
            return f"uid {os.geteuid()}"
    try:
        return getpass.getuser()
    except Exception:
        return "this user"


def may_read(path: str | os.PathLike[str]) -> bool:
    """True when this process may read the file (or list the folder) at `path`.

    Tried, not asked: `os.access` answers for the real user, and root's answer is always yes.
    """
    path = Path(path)
    try:
        if path.is_dir():
            with os.scandir(path):
                pass
        else:
            with open(path, "rb"):
                pass
    except PermissionError:
        return False
    except OSError:
        return True  # missing or otherwise broken: not a question of permission
    return True


def permission_message(path: str | os.PathLike[str], doing: str = "read") -> str:
    """'Permission denied: cannot read FILE as user NAME; ...' in the program's words."""
    return (
        f"Permission denied: cannot {doing} {path} as user {current_user()}; "
        "change its permissions or run as a user who may."
    )


def _disk_full(exc: OSError) -> bool:
    return exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1), errno.EFBIG)


def write_error(path: Path, exc: OSError) -> ExportError:
    """An OSError while writing `path`, said as one sentence (the previous file is kept)."""
    kept = " The previous file there is unchanged." if path.exists() else ""
    if _disk_full(exc):
        return ExportError(f"Cannot write {path}: the disk is full. Free some space and run again.{kept}")
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return ExportError(permission_message(path.parent, "write into") + kept)
    return ExportError(f"Cannot write {path}: {exc.strerror or exc}.{kept}")


def check_writable(path: str | os.PathLike[str], option: str = "--out", create_folder: bool = False) -> Path:
    """Make sure a file can be written at `path` before the work that makes it starts.

    The folder must exist (or is created when `create_folder`), be a folder and be writable by
    this user; an existing target must be a file. Raises ExportError naming what to do.
    """
    path = Path(path).expanduser()
    try:
        return _check_writable(path, option, create_folder)
    except PermissionError as exc:  # a folder on the way that this user may not enter
        raise ExportError(permission_message(path, "write")) from exc


def _check_writable(path: Path, option: str, create_folder: bool) -> Path:
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise ExportError(f"{option} {path} is a folder; give a file name inside it.")
    if not folder.exists():
        if not create_folder:
            raise ExportError(
                f"{option} {path}: the folder {folder} does not exist; create it first "
                "(mkdir -p) or choose another folder."
            )
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise write_error(path, exc) from exc
    if not folder.is_dir():
        raise ExportError(f"{option} {path}: {folder} is a file, not a folder.")
    probe = folder / f"{TEMP_PREFIX}probe-{uuid.uuid4().hex[:8]}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        os.unlink(probe)
    except PermissionError as exc:
        raise ExportError(permission_message(folder, "write into")) from exc
    except OSError as exc:
        if exc.errno == errno.EROFS:
            raise ExportError(
                f"{option} {path}: {folder} is on a read-only disk; choose another folder."
            ) from exc
        raise write_error(path, exc) from exc
    return path


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: Path) -> None:
    """Make the rename itself durable (POSIX); a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def temp_path_for(path: Path) -> Path:
    """A fresh hidden name beside `path`, keeping its suffixes (writers choose the format by them).

    The name carries the writing process's id, so that a later write of the same file can tell
    a part left by a process that was killed outright (`remove_stale_temps`).
    """
    return path.with_name(f"{TEMP_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}-{path.name}")


def remove_stale_temps(path: Path) -> list[Path]:
    """Remove the partial files of `path` whose writing process no longer runs; return them.

    kill -9 (or a power cut) leaves the hidden temporary file of an interrupted write; the next
    write of the same file clears it. A part whose process still runs is another writer's, and one
    written to in the last `STALE_PART_S` may be another machine's: both are kept.
    """
    import psutil

    removed: list[Path] = []
    try:
        candidates = list(path.parent.glob(f"{TEMP_PREFIX}*-{path.name}"))
    except OSError:
        return removed
    for part in candidates:
        pid_text, _, rest = part.name[len(TEMP_PREFIX) :].partition("-")
        if not pid_text.isdigit() or rest[9:] != path.name or int(pid_text) == os.getpid():
            continue
        if psutil.pid_exists(int(pid_text)):
            continue
        try:
            if time.time() - part.stat().st_mtime < STALE_PART_S:
                continue  # perhaps a writer on another machine (a shared folder) still at work
            part.unlink()
            removed.append(part)
        except OSError:
            pass  # not ours to remove (another user's folder): harmless, it stays
    return removed


@contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is fsynced and moved onto `path`.

    On any error (or Ctrl+C) the temporary file is removed and `path` keeps its previous content.
    OSErrors (disk full, permission denied) become ExportError with one sentence.
    """
    path = Path(path)
    remove_stale_temps(path)
    tmp = temp_path_for(path)
    try:
        yield tmp
        if not tmp.exists():
            raise ExportError(f"Cannot write {path}: the writer produced no file.")
        _fsync_file(tmp)
        os.replace(tmp, path)
        _fsync_folder(path.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise write_error(path, exc) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write(path: str | os.PathLike[str], data: bytes | str, encoding: str = "utf-8") -> Path:
    """Write bytes or text to `path` atomically (temporary name, fsync, rename)."""
    path = Path(path)
    payload = data.encode(encoding) if isinstance(data, str) else data
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        fh.write(payload)
    return path


def atomic_write_with(path: str | os.PathLike[str], writer: Callable[[Path], object]) -> Path:
    """Let `writer(tmp)` write the file (a library's save function), then move it onto `path`."""
    path = Path(path)
    with atomic_output(path) as tmp:
        writer(tmp)
    return path
