"""One DICOM association with a PACS: the presentation contexts, the reasons it failed, cancel.

`connect()` first opens a plain TCP connection (so that "nothing listens there" and "no such host"
are told apart from a refused association), then associates with pynetdicom, and always releases
(or aborts) in `finally`. While the association is open a watcher aborts it as soon as the task is
cancelled, so that Cancel takes effect even while the PACS is silent. pynetdicom is told never to
log the identifiers of requests and responses: they carry the patient's name and ID.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from typing import Any

from pydicom.uid import (
    JPEG2000,
    DeflatedExplicitVRLittleEndian,
    ExplicitVRLittleEndian,
    ImplicitVRLittleEndian,
    JPEG2000Lossless,
    JPEGBaseline8Bit,
    JPEGExtended12Bit,
    JPEGLossless,
    JPEGLosslessSV1,
    JPEGLSLossless,
    JPEGLSNearLossless,
    RLELossless,
)
from pynetdicom import AE, _config, build_context, build_role, evt
from pynetdicom.association import Association
from pynetdicom.presentation import PresentationContext
from pynetdicom.sop_class import (  # type: ignore[attr-defined]
    CTImageStorage,
    EnhancedCTImageStorage,
    LegacyConvertedEnhancedCTImageStorage,
    StudyRootQueryRetrieveInformationModelFind,
    StudyRootQueryRetrieveInformationModelGet,
    StudyRootQueryRetrieveInformationModelMove,
    Verification,
)

from acetadesk.base.errors import PacsError
from acetadesk.base.progress import CancelToken
from acetadesk.pacs.nodes import PacsNode, TlsFiles

_config.LOG_REQUEST_IDENTIFIERS = False  # they hold the patient's name and ID
_config.LOG_RESPONSE_IDENTIFIERS = False
logging.getLogger("pynetdicom").setLevel(logging.WARNING)  # no per-message chatter in our logs

CONNECT_TIMEOUT_S = 10.0
"""How long a TCP connection to a PACS may take to open."""
ACSE_TIMEOUT_S = 30.0
"""How long the PACS may take to accept or reject the association."""
DIMSE_TIMEOUT_S = 120.0
"""How long the PACS may stay silent inside an operation (between two images, two matches)."""
MAX_PDU = 1 << 20
"""The largest PDU we accept (1 MiB; pynetdicom's 16 KiB default costs time on a CT series)."""

CT_STORAGE = (CTImageStorage, EnhancedCTImageStorage, LegacyConvertedEnhancedCTImageStorage)
"""The SOP classes a CT series is stored as; the only ones we ask for and accept."""

TRANSFER_SYNTAXES = (
    ExplicitVRLittleEndian,
    ImplicitVRLittleEndian,
    DeflatedExplicitVRLittleEndian,
    JPEG2000Lossless,
    JPEG2000,
    JPEGLosslessSV1,
    JPEGLossless,
    JPEGLSLossless,
    JPEGLSNearLossless,
    RLELossless,
    JPEGBaseline8Bit,
    JPEGExtended12Bit,
)
"""What we accept images in: every syntax the loader decodes (pydicom, pylibjpeg-openjpeg, GDCM)."""

FIND = StudyRootQueryRetrieveInformationModelFind
GET = StudyRootQueryRetrieveInformationModelGet
MOVE = StudyRootQueryRetrieveInformationModelMove
VERIFICATION = Verification

_USER_REJECTS = {
    2: "it does not speak this DICOM application context",
    3: "it does not know our AE title {our}",
    7: "it is not called {called}",
}
_PROVIDER_REJECTS = {1: "it is too busy now", 2: "it has reached its limit of connections"}


def storage_contexts(one_syntax_each: bool) -> list[PresentationContext]:
    """CT storage contexts: one per syntax (C-GET: the PACS sends each image as stored) or all in one."""
    if not one_syntax_each:
        return [build_context(uid, list(TRANSFER_SYNTAXES)) for uid in CT_STORAGE]
    return [build_context(uid, [ts]) for uid in CT_STORAGE for ts in TRANSFER_SYNTAXES]


def storage_roles() -> list[Any]:
    """SCP/SCU role selection: for C-GET the PACS sends the images over our own association."""
    return [build_role(uid, scp_role=True) for uid in CT_STORAGE]


def _no_delay(event: Any) -> None:
    """Send each PDU at once (no Nagle): a C-STORE answer must not wait for an ACK."""
    with suppress(AttributeError, OSError):
        event.assoc.dul.socket.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def _quick_ack(event: Any) -> None:
    """Acknowledge at once (Linux re-arms this per read): a sender that keeps Nagle on (dcmtk's
    default, so Orthanc's) otherwise holds each image's last packet 40 ms for our delayed ACK."""
    with suppress(AttributeError, OSError):
        event.assoc.dul.socket.socket.setsockopt(socket.IPPROTO_TCP, _TCP_QUICKACK, 1)


_TCP_QUICKACK = getattr(socket, "TCP_QUICKACK", None)


def tcp_handlers() -> list[tuple[Any, Any]]:
    """pynetdicom event handlers that keep a series' transfer from waiting on TCP timers."""
    handlers: list[tuple[Any, Any]] = [(evt.EVT_CONN_OPEN, _no_delay)]
    if _TCP_QUICKACK is not None:
        handlers += [(evt.EVT_DATA_RECV, _quick_ack), (evt.EVT_DATA_SENT, _quick_ack)]
    return handlers


def _tcp_check(node: PacsNode) -> None:
    """One sentence for an address nothing answers at."""
    try:
        with socket.create_connection((node.host, node.port), timeout=CONNECT_TIMEOUT_S):
            pass
    except socket.gaierror as exc:
        raise PacsError(f"The host {node.host!r} of {node.name} is not known here; check its name.") from exc
    except ConnectionRefusedError as exc:
        raise PacsError(
            f"Nothing listens on {node.host}:{node.port} ({node.name}): the connection was refused; "
            "check the port and that the PACS is running."
        ) from exc
    except TimeoutError as exc:
        raise PacsError(
            f"No answer from {node.host}:{node.port} ({node.name}) within {CONNECT_TIMEOUT_S:g} s; "
            "check the address, and that a firewall lets this computer through."
        ) from exc
    except OSError as exc:
        raise PacsError(
            f"Cannot reach {node.host}:{node.port} ({node.name}): {exc.strerror or exc}."
        ) from exc


def _refusal(assoc: Association, node: PacsNode, our_ae: str) -> str:
    """Why the association did not come up, as one sentence."""
    if assoc.is_rejected and assoc.acceptor.primitive is not None:
        p = assoc.acceptor.primitive
        if p.result_source == 1:
            why = _USER_REJECTS.get(int(p.diagnostic or 0), f"reason {p.diagnostic}")
        else:
            why = _PROVIDER_REJECTS.get(int(p.diagnostic or 0), "no reason given")
        hint = {
            3: f"ask its administrator to add {our_ae} (this computer) or set our AE title to one it knows",
            7: f"check the AE title of {node.name} ({node.ae_title!r} now)",
        }.get(int(p.diagnostic or 0) if p.result_source == 1 else 0, "try again later")
        return (
            f"{node.label()} refused the association: {why.format(our=our_ae, called=node.ae_title)}; {hint}."
        )
    if node.tls:
        return (
            f"{node.label()} broke off the connection during the TLS handshake or the association; "
            "check the TLS certificates and that the PACS expects TLS on this port."
        )
    return (
        f"{node.label()} broke off the connection before the association was accepted; "
        "check that this port speaks DICOM (and whether the PACS expects TLS)."
    )


def _watch(assoc: Association, cancel: CancelToken, stop: threading.Event) -> None:
    while not stop.wait(0.1):
        if cancel.cancelled:
            assoc.abort()
            return


@contextmanager
def connect(
    node: PacsNode,
    our_ae: str,
    contexts: Sequence[PresentationContext],
    *,
    tls: TlsFiles | None = None,
    roles: Sequence[Any] = (),
    handlers: Sequence[tuple[Any, Any]] = (),
    cancel: CancelToken | None = None,
    dimse_timeout_s: float = DIMSE_TIMEOUT_S,
) -> Iterator[Association]:
    """An established association with `node` (released, or aborted, when the block ends)."""
    tls_args = None
    if node.tls:
        from acetadesk.pacs.tls import client_context

        tls_args = (client_context(tls or TlsFiles()), node.host)
    _tcp_check(node)
    ae = AE(ae_title=our_ae)
    ae.connection_timeout = CONNECT_TIMEOUT_S
    ae.acse_timeout = ACSE_TIMEOUT_S
    ae.dimse_timeout = dimse_timeout_s
    ae.network_timeout = dimse_timeout_s
    ae.maximum_pdu_size = MAX_PDU

    def associate() -> Association:
        return ae.associate(
            node.host,
            node.port,
            contexts=list(contexts),
            ae_title=node.ae_title,
            max_pdu=MAX_PDU,
            ext_neg=list(roles) or None,
            tls_args=tls_args,
            evt_handlers=[*handlers, *tcp_handlers()],
        )

    assoc = associate()
    if not assoc.is_established and not assoc.is_rejected:
        # A peer that rejects and closes at once may be read as closed before its A-ASSOCIATE-RJ
        # is (seen against Orthanc under load): one more try says why, or breaks off again
        time.sleep(REASK_AFTER_S)
        assoc = associate()
    if not assoc.is_established:
        ae.shutdown()
        raise PacsError(_refusal(assoc, node, our_ae))
    stop = threading.Event()
    if cancel is not None:
        threading.Thread(target=_watch, args=(assoc, cancel, stop), daemon=True, name="pacs-cancel").start()
    try:
        yield assoc
    except BaseException:  # an error, Cancel, Ctrl+C: the PACS is told at once, no release dance
        stop.set()
        assoc.abort()
        ae.shutdown()
        if cancel is not None:
            cancel.check()  # a cancel that aborted the association is said as Cancelled
        raise
    stop.set()
    if assoc.is_established:
        assoc.release()
    if not assoc.is_released:
        assoc.abort()
    ae.shutdown()


REASK_AFTER_S = 0.2
"""Pause before the one retry of an association that broke off without a reason."""

PARKED_S = 0.02
"""How long pynetdicom's reactor must stay paused to count as parked (its loop turns every 1 ms)."""


def park_reactor(assoc: Association) -> None:
    """Make sure pynetdicom's reactor thread is parked before the next request on `assoc`.

    pynetdicom sends a request once its reactor *says* it is paused; right after an operation ends
    the reactor may still be waking up, and then it takes the first answer of the next request off
    the queue and drops it ("Received unexpected C-FIND service message", pynetdicom issue 875): a
    study's series silently missing. So: stop it, and wait until it blocks on its checkpoint (a
    waiter on the event's condition), or, where that cannot be seen, until it has been seen
    running and then paused, or paused throughout `PARKED_S`.
    """
    checkpoint = getattr(assoc, "_reactor_checkpoint", None)
    if checkpoint is None or not assoc.is_established:
        return
    checkpoint.clear()
    waiters = getattr(getattr(checkpoint, "_cond", None), "_waiters", None)
    seen_running = False
    deadline = time.monotonic() + 1.0
    paused_since = time.monotonic()
    while time.monotonic() < deadline and assoc.is_established:
        if waiters is not None:
            if len(waiters):
                return
        else:
            if not getattr(assoc, "_is_paused", True):
                seen_running = True
                paused_since = time.monotonic()
            elif seen_running or time.monotonic() - paused_since >= PARKED_S:
                return
        time.sleep(0.0001)


def require_context(assoc: Association, abstract_syntax: str, node: PacsNode, what: str) -> None:
    """Raise one sentence when `node` did not accept the service we need."""
    if not any(cx.abstract_syntax == abstract_syntax for cx in assoc.accepted_contexts):
        raise PacsError(
            f"{node.label()} does not offer {what}; {_ALTERNATIVE.get(what, 'ask its administrator')}."
        )


_ALTERNATIVE = {
    "C-GET": "set its retrieve method to C-MOVE in the PACS settings",
    "C-MOVE": "set its retrieve method to C-GET in the PACS settings",
    "C-FIND": "ask its administrator to allow queries from this computer",
}
