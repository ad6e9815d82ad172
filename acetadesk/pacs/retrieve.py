"""C-GET and C-MOVE of one series into a folder, with progress per image, cancel and resume.

First the PACS is asked which images the series has (an image-level C-FIND); the images already
in the folder are not asked for again (a retrieve that was cut off resumes where it stopped). The
folder is marked incomplete (`imaging.incomplete`) before the first image and the mark is removed
only when every image of the series is there: a series cut off by a crash, a pulled cable or
Cancel is never opened as a whole CT. C-GET brings the images over our own association; C-MOVE
asks the PACS to send them to our AE title, received by a listener on our port (started for the
retrieve unless one already runs, see `receiver`).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydicom.dataset import Dataset
from pynetdicom import build_context, evt

from acetadesk.base.errors import Cancelled, PacsError
from acetadesk.base.progress import Task
from acetadesk.imaging import incomplete
from acetadesk.pacs.association import (
    CT_STORAGE,
    FIND,
    GET,
    MOVE,
    connect,
    park_reactor,
    require_context,
    storage_contexts,
    storage_roles,
)
from acetadesk.pacs.nodes import PacsNode, TlsFiles
from acetadesk.pacs.query import broken_off, find_one_series, instances
from acetadesk.pacs.store import SeriesStore, StoreOutcome, present_instances, private_folder, valid_uid

log = logging.getLogger(__name__)

DEFAULT_MAX_BYTES = 50 * 10**9
"""What one retrieve may write at most (a CT series is well under 2 GB)."""
_PENDING = (0xFF00,)
_WARNING = 0xB000
_CANCELLED = 0xFE00


@dataclass
class RetrieveResult:
    """How a retrieve ended."""

    folder: Path
    series_uid: str
    total: int | None  # images of the series on the PACS (None: the PACS did not say)
    already: int  # images that were in the folder before
    received: int  # images written this time
    duplicates: int  # images the PACS sent that were already there (not written again)
    failed: int  # images the PACS could not send (or we refused)
    complete: bool

    def summary(self) -> str:
        """One line for the command line and the status bar."""
        total = self.total if self.total is not None else self.already + self.received
        kept = f", {self.already} were already here" if self.already else ""
        state = "complete" if self.complete else "INCOMPLETE (retrieve again to fetch the rest)"
        failed = f", {self.failed} could not be sent" if self.failed else ""
        have = self.already + self.received
        return (
            f"{self.received} images retrieved into {self.folder}{kept}{failed}: {have} of {total}, {state}"
        )


class _Counter:
    """Images stored by a retrieve (called from pynetdicom's threads)."""

    def __init__(self, store: SeriesStore, task: Task, total: int | None, already: int, label: str) -> None:
        self.store, self.task, self.total, self.label = store, task, total, label
        self.series_uid = store.only_series
        self.already = already
        self.new = self.duplicates = self.refused = 0
        self.reasons: list[str] = []
        self._lock = threading.Lock()

    def add(self, outcome: StoreOutcome) -> None:
        with self._lock:
            if outcome.status != 0:
                self.refused += 1
                if outcome.reason and outcome.reason not in self.reasons:
                    self.reasons.append(outcome.reason)
            elif outcome.new:
                self.new += 1
            else:
                self.duplicates += 1
            done = self.already + self.new
        if self.total:
            self.task.progress(
                f"Retrieving from {self.label}: {done} of {self.total} images", done / self.total
            )

    def on_store(self, event: Any) -> int:
        """pynetdicom's C-STORE handler: write the image, answer its status."""
        try:
            ds = event.dataset
            series_uid = str(ds.get("SeriesInstanceUID", ""))
            sop_uid = str(event.request.AffectedSOPInstanceUID or ds.get("SOPInstanceUID", ""))
            outcome = self.store.store(sop_uid, series_uid, event.encoded_dataset())
        except Exception as exc:  # a broken dataset must not end the association's thread
            outcome = StoreOutcome(0xC000, reason=f"an image could not be read ({type(exc).__name__})")
        self.add(outcome)
        return outcome.status


def _check_destination(dest: Path) -> Path:
    dest = Path(dest).expanduser()
    if dest.exists() and not dest.is_dir():
        raise PacsError(f"--out {dest} is a file; give a folder for the series.")
    if not dest.parent.is_dir():
        raise PacsError(
            f"--out {dest}: the folder {dest.parent} does not exist; create it first or choose another."
        )
    try:
        private_folder(dest)
    except OSError as exc:
        raise PacsError(f"Cannot create the folder {dest}: {exc.strerror or exc}.") from exc
    from acetadesk.base.errors import ExportError
    from acetadesk.base.files_atomic import check_writable

    try:
        check_writable(dest / "probe.dcm")
    except ExportError as exc:
        raise PacsError(str(exc)) from exc
    return dest


def _identifier(study_uid: str, series_uid: str, missing: set[str] | None) -> Dataset:
    q = Dataset()
    q.StudyInstanceUID = study_uid
    q.SeriesInstanceUID = series_uid
    if missing is None:
        q.QueryRetrieveLevel = "SERIES"
    else:
        q.QueryRetrieveLevel = "IMAGE"
        q.SOPInstanceUID = sorted(missing)
    return q


def _run_retrieve(
    responses: Any, assoc: Any, node: PacsNode, counter: _Counter, task: Task, what: str
) -> tuple[int, int]:
    """Follow the PACS's C-GET/C-MOVE responses to the end; (final status, failed sub-operations)."""
    failed = 0
    started = time.monotonic()
    for status, _identifier in responses:
        if not status:
            if not counter.new and not counter.duplicates:
                raise PacsError(broken_off(assoc, node, what, False, started))
            done = counter.already + counter.new
            of = f" of {counter.total}" if counter.total else ""
            raise PacsError(
                f"The connection to {node.label()} broke off after {done}{of} images; those are kept "
                "and the series is marked incomplete: retrieve it again to fetch the rest."
            )
        code = int(status.get("Status", 0xC000))
        failed = int(status.get("NumberOfFailedSuboperations", failed) or 0)
        if code in _PENDING:
            task.cancel.check()
            continue
        return code, failed
    raise PacsError(f"{node.label()} ended the retrieve without a final answer; retrieve it again.")


def _final(code: int, node: PacsNode, what: str) -> None:
    if code in (0x0000, _WARNING, _CANCELLED):
        return
    if code in (0xA701, 0xA702):
        raise PacsError(f"{node.label()} is out of resources for this {what}; try again later.")
    if code == 0xA801:
        raise PacsError(
            f"{node.label()} does not know our AE title as a destination for C-MOVE; ask its "
            "administrator to add it with this computer's address and port, or use C-GET."
        )
    if code == 0xA900 or code == 0xC000 or 0xC000 <= code <= 0xCFFF:
        raise PacsError(f"{node.label()} could not carry out the {what} (DICOM status 0x{code:04X}).")
    raise PacsError(f"{node.label()} refused the {what} (DICOM status 0x{code:04X}); ask its administrator.")


def retrieve_series(
    node: PacsNode,
    our_ae: str,
    series_uid: str,
    dest: Path,
    *,
    study_uid: str = "",
    method: str | None = None,
    our_port: int | None = None,
    our_host: str = "0.0.0.0",
    receiver: Any = None,
    tls: TlsFiles | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    cap_root: Path | None = None,
    task: Task | None = None,
) -> RetrieveResult:
    """Fetch the series `series_uid` from `node` into `dest` (created); what is there is kept.

    `method` is "get" or "move" (default: the node's). For C-MOVE the images come to `our_ae` on
    `our_port`: `receiver` is a running listener whose store writes into `dest`, else one is
    started for the retrieve (accepting only the PACS's own AE title). At most `max_bytes` may be
    in `cap_root` (default: `dest`) when an image is written.
    """
    task = task or Task()
    method = method or node.retrieve
    series_uid = series_uid.strip()
    if not valid_uid(series_uid):
        raise PacsError(f"{series_uid!r} is not a series UID (digits and dots, e.g. 1.2.840.113619.2.55.3).")
    if method == "move" and receiver is None and our_port is None:
        raise PacsError("C-MOVE needs our port (--our-port P): the PACS sends the images to it.")
    dest = _check_destination(dest)
    # the cap counts `cap_root` (the window's whole received-images folder) or else `dest` alone: a
    # user's --out parent is never walked, nor its permissions changed
    store = SeriesStore(cap_root or dest, max_bytes, folder_for=lambda _uid: dest, only_series=series_uid)
    model = GET if method == "get" else MOVE
    contexts = [build_context(FIND), build_context(model)]
    if method == "get":
        contexts += storage_contexts(one_syntax_each=True)
    counter = _Counter(store, task, None, 0, node.name)
    handlers = [(evt.EVT_C_STORE, counter.on_store)] if method == "get" else []
    stores = [store] + ([receiver.store] if receiver is not None else [])
    failures: list[str] = []
    try:
        with connect(
            node,
            our_ae,
            contexts,
            tls=tls,
            roles=storage_roles() if method == "get" else (),
            handlers=handlers,
            cancel=task.cancel,
        ) as assoc:
            require_context(assoc, FIND, node, "C-FIND")
            require_context(assoc, model, node, "C-GET" if method == "get" else "C-MOVE")
            task.report(f"Asking {node.name} for the series", 0.0)
            series = find_one_series(assoc, node, series_uid, study_uid, task)
            listing = instances(assoc, node, series.study_uid, series_uid, task)
            present = present_instances(dest)
            if listing is not None:
                wanted = {uid for uid, cls in listing.items() if not cls or cls in CT_STORAGE}
                missing: set[str] | None = wanted - present
                counter.total = len(wanted)
                counter.already = len(wanted & present)
            else:
                wanted, missing = set(), None
                counter.total = series.images
                counter.already = len(present)
            if missing is not None and not missing:
                incomplete.clear(dest)
                return RetrieveResult(dest, series_uid, counter.total, counter.already, 0, 0, 0, True)
            incomplete.mark(dest, counter.total, node.label())
            if missing is not None and missing == wanted:
                missing = None  # nothing here yet: ask for the whole series
            identifier = _identifier(series.study_uid, series_uid, missing)
            task.report(f"Retrieving from {node.name}: {counter.already} of {counter.total} images", 0.0)
            park_reactor(assoc)
            if method == "get":
                code, failed = _run_retrieve(
                    assoc.send_c_get(identifier, GET), assoc, node, counter, task, "C-GET"
                )
            else:
                code, failed = _move(
                    assoc, identifier, node, our_ae, our_host, our_port, receiver, store, counter, tls, task
                )
            _final(code, node, "C-GET" if method == "get" else "C-MOVE")
            if code == _CANCELLED:
                raise Cancelled(
                    "Retrieve cancelled; the images that arrived are kept and the series is marked "
                    "incomplete."
                )
    finally:
        for s in stores:  # what arrived is made durable, whatever happened (a resume counts on it)
            failures += s.flush()
    if failures:
        counter.refused += len(failures)
        counter.reasons += [f for f in failures if f not in counter.reasons]
    now = present_instances(dest)
    complete = not failures and (
        wanted <= now
        if listing is not None
        else failed == 0 and code == 0 and (series.images is None or len(now) >= series.images)
    )
    if complete:
        incomplete.clear(dest)
    log.info(
        "retrieved %d images of series …%s from %s (%d there before, complete: %s)",
        counter.new, series_uid[-12:], node.label(), counter.already, complete,
    )  # fmt: skip
    failed_total = max(failed, counter.refused)
    if not complete and counter.reasons:
        raise PacsError(
            f"{counter.refused} images from {node.label()} were refused: {counter.reasons[0]}; the series is "
            "marked incomplete."
        )
    return RetrieveResult(
        dest,
        series_uid,
        counter.total,
        counter.already,
        counter.new,
        counter.duplicates,
        failed_total,
        complete,
    )


def _move(
    assoc: Any,
    identifier: Dataset,
    node: PacsNode,
    our_ae: str,
    our_host: str,
    our_port: int | None,
    receiver: Any,
    store: SeriesStore,
    counter: _Counter,
    tls: TlsFiles | None,
    task: Task,
) -> tuple[int, int]:
    """C-MOVE to our AE title, received by `receiver` or by a listener started meanwhile."""
    from acetadesk.pacs.listener import Listener

    own = None
    if receiver is None:
        own = receiver = Listener(
            store,
            our_ae,
            [node.ae_title],
            our_host,
            int(our_port or 0),
            tls=tls if node.tls else None,
            mark_series=False,
            answer_find=False,
        ).start()
    receiver.add_observer(counter)
    try:
        return _run_retrieve(
            assoc.send_c_move(identifier, our_ae, MOVE), assoc, node, counter, task, "C-MOVE"
        )
    finally:
        receiver.remove_observer(counter)
        if own is not None:
            own.stop()
