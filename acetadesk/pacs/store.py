"""Writing the images that arrive over the network: one folder per series, owner-only, capped.

Whatever sends them (a scanner pushing to the listener, a PACS answering our C-GET or C-MOVE),
every image goes through `SeriesStore.store`: its UIDs are checked before they become file names
(a UID is digits and dots; anything else could climb out of the folder), an image already there is
not written again, the total size stays under the cap and the disk keeps some room. The stored
bytes are the sender's own encoding: nothing is decoded or re-encoded.

Each image is written beside its name (`base.files_atomic.temp_path_for`, mode 0600 in 0700
folders) while the sender waits; a background thread then makes it durable (fsync) and only then
renames it into place, so the sender is not held up by the disk (an fsync costs 8-15 ms here,
300 times a series) and a file under its final name always holds a whole image, even after a power
cut. `flush()` waits for that and syncs the folders: callers flush before they declare a series
whole (`imaging.incomplete.clear`). An interrupted write leaves only a hidden part, removed by a
later write of the same file.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import shutil
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from acetadesk.base.files_atomic import TEMP_PREFIX, remove_stale_temps, temp_path_for

UID_PATTERN = re.compile(r"^[0-9]+(\.[0-9]+)*$")
UID_MAX = 64
MIN_FREE_BYTES = 512 * 1024 * 1024
"""The disk keeps at least this much free; an image that would take it below is refused."""

SUCCESS = 0x0000
OUT_OF_RESOURCES = 0xA700
NOT_MATCHING = 0xA900  # "data set does not match SOP class": here, unusable UIDs
CANNOT_UNDERSTAND = 0xC000


def valid_uid(value: str) -> bool:
    """True for a DICOM UID (digits and dots, at most 64 characters)."""
    return 0 < len(value) <= UID_MAX and bool(UID_PATTERN.match(value))


def private_folder(path: Path) -> Path:
    """Make `path` (and missing parents) a folder only its owner may enter."""
    path.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(path, 0o700)
    return path


def present_instances(folder: Path) -> set[str]:
    """SOP instance UIDs already stored in a series folder (from the file names)."""
    try:
        names = os.listdir(folder)
    except OSError:
        return set()
    return {n[:-4] for n in names if n.endswith(".dcm") and valid_uid(n[:-4])}


def remove_stale_parts(folder: Path) -> None:
    """Remove the hidden parts a killed writer left in a series folder (`files_atomic`'s rules:
    its process is gone and the part is a minute old)."""
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if name.startswith(TEMP_PREFIX):
            parts = name[len(TEMP_PREFIX) :].split("-", 2)  # pid, random, the file's own name
            if len(parts) == 3:
                remove_stale_temps(folder / parts[2])


def folder_size(folder: Path) -> int:
    """Bytes in the files under `folder`."""
    total = 0
    for root, _dirs, files in os.walk(folder):
        for name in files:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(root, name)).st_size
    return total


def _size(n: int) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.1f} MB"


@dataclass
class StoreOutcome:
    """What `store` did with one image."""

    status: int
    path: Path | None = None
    new: bool = False
    reason: str = ""


class SeriesStore:
    """Where received images go: `root/<SeriesInstanceUID>/<SOPInstanceUID>.dcm` by default.

    `folder_for(series_uid)` may name another layout (a retrieve into the user's --out folder);
    `only_series` refuses images of any other series. `max_bytes` caps what `root` may hold.
    """

    def __init__(
        self,
        root: Path,
        max_bytes: int,
        folder_for: Callable[[str], Path] | None = None,
        only_series: str | None = None,
        min_free_bytes: int = MIN_FREE_BYTES,
    ) -> None:
        self.root = private_folder(Path(root))
        self.max_bytes = int(max_bytes)
        self.min_free_bytes = int(min_free_bytes)
        self._folder_for = folder_for
        self.only_series = only_series
        self._lock = threading.Lock()
        self.used_bytes = folder_size(self.root)
        self._queue: queue.Queue[tuple[Path, Path, int]] = queue.Queue()
        self._pending: set[Path] = set()  # written, not yet durable and renamed
        self._synced_folders: set[Path] = set()
        self._cleaned: set[Path] = set()
        self._failures: list[str] = []
        self._worker: threading.Thread | None = None

    def folder(self, series_uid: str) -> Path:
        """The folder of one series (not created)."""
        if self._folder_for is not None:
            return self._folder_for(series_uid)
        return self.root / series_uid

    def _room(self, size: int) -> str:
        if self.used_bytes + size > self.max_bytes:
            return (
                f"the received images would exceed the limit of {_size(self.max_bytes)}; "
                "delete received images that are done with, or raise the limit"
            )
        try:
            free = shutil.disk_usage(self.root).free
        except OSError:
            return ""
        if free - size < self.min_free_bytes:
            return f"the disk of {self.root} is almost full ({_size(free)} free)"
        return ""

    def store(self, sop_uid: str, series_uid: str, data: bytes) -> StoreOutcome:
        """Write one image (its file bytes) unless it is there already; the DICOM status to answer."""
        sop_uid, series_uid = str(sop_uid).strip(), str(series_uid).strip()
        if not valid_uid(sop_uid) or not valid_uid(series_uid):
            return StoreOutcome(
                NOT_MATCHING, reason="the image's SOP instance or series UID is not a valid UID"
            )
        if self.only_series is not None and series_uid != self.only_series:
            return StoreOutcome(
                NOT_MATCHING, reason="the image belongs to another series than the one asked for"
            )
        folder = self.folder(series_uid)
        path = folder / f"{sop_uid}.dcm"
        with self._lock:
            if path in self._pending or path.exists():
                return StoreOutcome(SUCCESS, path, new=False)
            full = self._room(len(data))
            if full:
                return StoreOutcome(OUT_OF_RESOURCES, reason=full)
            self.used_bytes += len(data)  # reserved now, so that parallel senders share the cap
            self._pending.add(path)
        tmp = temp_path_for(path)
        try:
            private_folder(folder)
            if folder not in self._cleaned:
                self._cleaned.add(folder)
                remove_stale_parts(folder)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
        except Exception as exc:
            tmp.unlink(missing_ok=True)
            with self._lock:
                self.used_bytes -= len(data)
                self._pending.discard(path)
            return StoreOutcome(OUT_OF_RESOURCES, reason=f"the image could not be written ({exc})")
        self._queue.put((tmp, path, len(data)))
        with self._lock:
            if self._worker is None or not self._worker.is_alive():
                self._worker = threading.Thread(target=self._make_durable, daemon=True, name="store-fsync")
                self._worker.start()
        return StoreOutcome(SUCCESS, path, new=True)

    def _make_durable(self) -> None:
        """fsync each written image, then give it its name (a file of its own thread; ends when idle)."""
        while True:
            try:
                tmp, path, size = self._queue.get(timeout=1.0)
            except queue.Empty:
                with self._lock:
                    if self._queue.empty():
                        self._worker = None
                        return
                continue
            try:
                fd = os.open(tmp, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
                os.replace(tmp, path)
                with self._lock:
                    self._synced_folders.add(path.parent)
            except OSError as exc:
                tmp.unlink(missing_ok=True)
                with self._lock:
                    self.used_bytes -= size
                    self._failures.append(f"{path.name} could not be made durable ({exc.strerror or exc})")
            finally:
                with self._lock:
                    self._pending.discard(path)
                self._queue.task_done()

    def flush(self) -> list[str]:
        """Wait until every image written so far is durable under its name, sync the folders;
        the images that failed since the last flush (their reasons)."""
        self._queue.join()
        with self._lock:
            folders, self._synced_folders = self._synced_folders, set()
            failures, self._failures = self._failures, []
        for folder in folders:
            with contextlib.suppress(OSError):
                fd = os.open(folder, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        return failures
