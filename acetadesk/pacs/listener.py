"""The listener: a Storage SCP that receives the CT a scanner or a PACS pushes to us (C-STORE).

Only the calling AE titles the user allows get an association (pynetdicom's `require_calling_aet`:
others get the standard A-ASSOCIATE-RJ "calling AE title not recognised"), and only when they call
us by our own AE title. It accepts the CT image storage classes in every transfer syntax the loader
reads, binds the address the user chose, stores through `store.SeriesStore` (one folder per
series, owner-only, capped) and marks a series incomplete while its association is open: a sender
that breaks off leaves the mark. Each series is reported to `on_series` when its association ends.
It answers C-ECHO, and C-FIND over what it received (`find_scp`). Logs name series by the end of
their UID and senders by AE title, never the patient.
"""

from __future__ import annotations

import errno
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pynetdicom import AE, evt
from pynetdicom.sop_class import (  # type: ignore[attr-defined]
    PatientRootQueryRetrieveInformationModelFind,
    StudyRootQueryRetrieveInformationModelFind,
)

from acetadesk.base.errors import PacsError
from acetadesk.imaging import incomplete
from acetadesk.imaging.volume import PatientInfo
from acetadesk.pacs.association import MAX_PDU, VERIFICATION, storage_contexts, tcp_handlers
from acetadesk.pacs.nodes import TlsFiles, check_ae_title, check_port
from acetadesk.pacs.store import CANNOT_UNDERSTAND, SeriesStore, StoreOutcome, valid_uid

log = logging.getLogger(__name__)


@dataclass
class ReceivedSeries:
    """One series that arrived over one association."""

    folder: Path
    series_uid: str
    images: int
    calling_ae: str
    complete: bool
    modality: str = ""
    description: str = ""
    refused: int = 0
    patient: PatientInfo = field(default_factory=PatientInfo, repr=False)

    def line(self, show_patient: bool = False) -> str:
        """What `acetadesk listen` prints for it (the patient only when asked)."""
        desc = f' "{self.description}"' if self.description else ""
        state = "" if self.complete else " INCOMPLETE: the sender broke off"
        refused = f", {self.refused} refused" if self.refused else ""
        who = ""
        if show_patient:
            who = f"  patient: {self.patient.name or '(no name)'}  ID: {self.patient.patient_id or '(none)'}"
        return (
            f"received series {self.series_uid}{desc} "
            f"({self.modality or '?'}, {self.images} images{refused}) "
            f"from {self.calling_ae} into {self.folder}{state}{who}"
        )


@dataclass
class _Arrival:
    folder: Path
    calling_ae: str
    marked: bool = False
    images: int = 0
    refused: int = 0
    modality: str = ""
    description: str = ""
    patient: PatientInfo = field(default_factory=PatientInfo, repr=False)


class Listener:
    """A Storage SCP on (host, port) called `our_ae`, accepting only `allowed` calling AE titles."""

    def __init__(
        self,
        store: SeriesStore,
        our_ae: str,
        allowed: list[str],
        host: str = "0.0.0.0",
        port: int = 11112,
        *,
        tls: TlsFiles | None = None,
        on_series: Callable[[ReceivedSeries], None] | None = None,
        mark_series: bool = True,
        answer_find: bool = True,
    ) -> None:
        self.store = store
        self.our_ae = check_ae_title(our_ae, "our AE title")
        self.allowed = [check_ae_title(a, "allowed AE title") for a in allowed]
        if not self.allowed:
            raise PacsError(
                "Allow at least one calling AE title (--allow SCANNER,PACS): "
                "the listener accepts no one else."
            )
        self.host = host
        self.port = check_port(port) if port else 0
        self.tls = tls
        self.on_series = on_series
        self.mark_series = mark_series
        self.answer_find = answer_find
        self._server: Any = None
        self._lock = threading.Lock()
        self._arrivals: dict[int, dict[str, _Arrival]] = {}
        self._observers: list[Any] = []

    # --- life ---------------------------------------------------------------------------------------
    def start(self) -> Listener:
        """Bind and serve in the background; one sentence when the port cannot be had."""
        ae = AE(ae_title=self.our_ae)
        ae.require_calling_aet = self.allowed
        ae.require_called_aet = True
        ae.maximum_pdu_size = MAX_PDU
        ae.network_timeout = ae.dimse_timeout = 120
        for cx in storage_contexts(one_syntax_each=False):
            ae.add_supported_context(str(cx.abstract_syntax), cx.transfer_syntax)
        ae.add_supported_context(VERIFICATION)
        handlers: list[Any] = [
            (evt.EVT_C_STORE, self._on_store),
            (evt.EVT_ACSE_RECV, self._on_acse),
            (evt.EVT_RELEASED, self._on_released),
            (evt.EVT_ABORTED, self._on_broken),
            (evt.EVT_CONN_CLOSE, self._on_broken),
            *tcp_handlers(),
        ]
        if self.answer_find:
            from acetadesk.pacs.find_scp import find_handler

            ae.add_supported_context(StudyRootQueryRetrieveInformationModelFind)
            ae.add_supported_context(PatientRootQueryRetrieveInformationModelFind)
            handlers.append((evt.EVT_C_FIND, find_handler(self.store.root)))
        ssl_context = None
        if self.tls is not None:
            from acetadesk.pacs.tls import server_context

            ssl_context = server_context(self.tls)
        try:
            self._server = ae.start_server(
                (self.host, self.port), block=False, evt_handlers=handlers, ssl_context=ssl_context
            )
        except OSError as exc:
            raise PacsError(self._bind_error(exc)) from exc
        self.port = int(self._server.server_address[1])
        log.info(
            "listening as %s on %s:%d (allowed: %s)",
            self.our_ae,
            self.host,
            self.port,
            ",".join(self.allowed),
        )
        return self

    def _bind_error(self, exc: OSError) -> str:
        where = f"{self.host}:{self.port}"
        if exc.errno == errno.EADDRINUSE:
            return f"The port {self.port} is in use on {self.host} (another listener?); choose another port."
        if exc.errno in (errno.EACCES, errno.EPERM):
            return (
                f"Listening on {where} is not allowed for this user (ports below 1024 need root); use 11112."
            )
        if exc.errno == errno.EADDRNOTAVAIL:
            return f"This computer has no address {self.host}; give one of its own addresses, or 0.0.0.0."
        return f"Cannot listen on {where}: {exc.strerror or exc}."

    def stop(self) -> None:
        """Stop listening; open associations are aborted (their series keep the incomplete mark)."""
        if self._server is not None:
            self._server.shutdown()
            self._server = None

    @property
    def running(self) -> bool:
        """True between start() and stop()."""
        return self._server is not None

    def add_observer(self, observer: Any) -> None:
        """`observer.add(outcome)` is called for each image of `observer.series_uid` (a C-MOVE)."""
        with self._lock:
            self._observers.append(observer)

    def remove_observer(self, observer: Any) -> None:
        """Stop telling `observer`."""
        with self._lock:
            if observer in self._observers:
                self._observers.remove(observer)

    # --- handlers (pynetdicom's threads) --------------------------------------------------------------
    def _on_store(self, event: Any) -> int:
        try:
            ds = event.dataset
            series_uid = str(ds.get("SeriesInstanceUID", "")).strip()
            sop_uid = str(event.request.AffectedSOPInstanceUID or ds.get("SOPInstanceUID", "")).strip()
            data = event.encoded_dataset()
        except Exception as exc:  # a dataset we cannot even decode
            log.warning("an image could not be decoded (%s); refused", type(exc).__name__)
            return CANNOT_UNDERSTAND
        calling = str(event.assoc.requestor.ae_title).strip()
        with self._lock:
            observers = [o for o in self._observers if o.series_uid == series_uid]
            arrivals = self._arrivals.setdefault(id(event.assoc), {})
            arrival = arrivals.get(series_uid)
            if arrival is None:
                arrival = arrivals[series_uid] = self._arrival(ds, series_uid, calling, bool(observers))
        outcome: StoreOutcome = self.store.store(sop_uid, series_uid, data)
        with self._lock:
            if outcome.status == 0:
                arrival.images += 1
            else:
                arrival.refused += 1
        if outcome.status != 0:
            log.warning(
                "refused an image of series …%s from %s: %s", series_uid[-12:], calling, outcome.reason
            )
        for o in observers:
            o.add(outcome)
        return outcome.status

    def _arrival(self, ds: Any, series_uid: str, calling: str, observed: bool) -> _Arrival:
        folder = self.store.folder(series_uid)
        arrival = _Arrival(
            folder,
            calling,
            modality=str(ds.get("Modality", "")),
            description=str(ds.get("SeriesDescription", "")),
            patient=PatientInfo(
                name=str(ds.get("PatientName", "")),
                patient_id=str(ds.get("PatientID", "")),
                birth_date=str(ds.get("PatientBirthDate", "")),
                study_date=str(ds.get("StudyDate", "")),
            ),
        )
        if self.mark_series and not observed and valid_uid(series_uid):
            from acetadesk.pacs.store import private_folder

            try:
                private_folder(folder)
                incomplete.mark(folder, None, f"{calling} (pushed)")
                arrival.marked = True
            except Exception as exc:  # the store will refuse the image and say why
                log.warning("cannot mark series …%s: %s", series_uid[-12:], type(exc).__name__)
        return arrival

    def _on_acse(self, event: Any) -> None:
        """The sender asks to release: everything it sent has been answered, the series is whole.
        Finished here, before the release is answered: once it is, the sender may close the
        connection, and pynetdicom can report that close (EVT_CONN_CLOSE, from its DUL thread)
        before EVT_RELEASED (from the association's): a whole series was once called broken off."""
        from pynetdicom.pdu_primitives import A_RELEASE

        primitive = getattr(event, "primitive", None)
        if isinstance(primitive, A_RELEASE) and primitive.result is None:
            self._finish(event.assoc, complete=True)

    def _on_released(self, event: Any) -> None:
        self._finish(event.assoc, complete=True)

    def _on_broken(self, event: Any) -> None:
        self._finish(event.assoc, complete=False)

    def _finish(self, assoc: Any, complete: bool) -> None:
        with self._lock:
            arrivals = self._arrivals.pop(id(assoc), {})
        if not arrivals:
            return
        failures = self.store.flush()  # every image durable under its name before a series is whole
        if failures:
            log.warning("%d received images could not be made durable: %s", len(failures), failures[0])
            complete = False
        for uid, a in arrivals.items():
            if a.marked and complete and a.images and not a.refused:
                incomplete.clear(a.folder)
            if not a.images and not a.refused:
                continue
            log.info(
                "series …%s: %d images from %s%s",
                uid[-12:],
                a.images,
                a.calling_ae,
                "" if complete else " (broken off)",
            )
            if self.on_series is not None:
                report = ReceivedSeries(
                    a.folder,
                    uid,
                    a.images,
                    a.calling_ae,
                    (complete and not a.refused) or not a.marked,
                    a.modality,
                    a.description,
                    a.refused,
                    a.patient,
                )
                try:
                    self.on_series(report)
                except Exception:
                    log.exception("the listener's on_series callback failed")
