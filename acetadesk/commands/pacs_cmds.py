"""`acetadesk pacs echo|find|get|received|delete` and `acetadesk listen`: the CT from the PACS.

Every address, AE title, port, date and UID is checked before a connection is tried; a refusal (a
wrong AE title, nothing on that port, an unknown series) is one sentence with exit status 2.
Patient names and IDs are printed only with --show-patient, never logged.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from acetadesk.base.errors import PacsError
from acetadesk.base.progress import Task
from acetadesk.pacs.nodes import (
    DEFAULT_LISTEN_PORT,
    DEFAULT_OUR_AE,
    PacsNode,
    TlsFiles,
    check_ae_title,
    check_port,
    load_settings,
    parse_address,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `pacs` command group and `listen`."""
    p = subparsers.add_parser(
        "pacs",
        help="query a PACS and retrieve a CT series from it",
        description="Talk to a PACS (DICOM query/retrieve): echo tests it, find lists studies and "
        "series, get retrieves one series into a folder (resuming a retrieve that was cut off).",
    )
    sub = p.add_subparsers(dest="pacs_command", metavar="ACTION", required=True)

    def node_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("address", metavar="HOST:PORT", help="the PACS's address, e.g. pacs.hospital.org:104")
        q.add_argument("--ae", required=True, metavar="CALLED", help="the PACS's AE title")
        q.add_argument(
            "--our-ae", default=None, metavar="AE", help=f"our AE title (default {DEFAULT_OUR_AE})"
        )
        q.add_argument("--tls", action="store_true", help="DICOM TLS (files from the PACS settings or below)")
        q.add_argument("--tls-ca", metavar="PEM", help="CA certificates that sign the PACS's certificate")
        q.add_argument("--tls-cert", metavar="PEM", help="our certificate (when the PACS asks for one)")
        q.add_argument("--tls-key", metavar="PEM", help="our private key")

    q = sub.add_parser("echo", help="C-ECHO: is the PACS there and does it accept us?")
    node_args(q)
    q.set_defaults(func=run_echo)

    q = sub.add_parser("find", help="C-FIND: the studies and CT series matching the criteria")
    node_args(q)
    q.add_argument("--patient-id", default="", metavar="ID")
    q.add_argument("--patient-name", default="", metavar="N", help="wildcards allowed: DOE^J*")
    q.add_argument("--accession", default="", metavar="A")
    q.add_argument("--study-date", default="", metavar="YYYYMMDD[-YYYYMMDD]")
    q.add_argument("--modality", default="CT", metavar="CT", help="series modality (default CT; '' for all)")
    q.add_argument("--limit", type=int, default=200, metavar="N", help="at most N studies (default 200)")
    q.add_argument("--json", action="store_true", help="a JSON list of series")
    q.add_argument("--show-patient", action="store_true", help="print patient names and IDs too")
    q.set_defaults(func=run_find)

    q = sub.add_parser("get", help="retrieve one series into a folder (C-GET, or C-MOVE with --move)")
    node_args(q)
    q.add_argument("--series", required=True, metavar="UID", help="the SeriesInstanceUID (from `pacs find`)")
    q.add_argument("--study", default="", metavar="UID", help="its StudyInstanceUID (found when not given)")
    q.add_argument("--out", required=True, metavar="FOLDER", help="the series folder (made; kept on resume)")
    q.add_argument("--move", action="store_true", help="C-MOVE to our own port instead of C-GET")
    q.add_argument("--our-port", type=int, metavar="P", help="with --move: the port the PACS sends to")
    q.add_argument("--our-host", default="0.0.0.0", metavar="ADDR", help="with --move: the address to bind")
    q.set_defaults(func=run_get)

    q = sub.add_parser("received", help="list the series received or retrieved into a folder")
    q.add_argument("--folder", metavar="FOLDER", help="default: the user's received images")
    q.add_argument("--show-patient", action="store_true")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=run_received)

    q = sub.add_parser("delete", help="delete a patient's received images when the case is done")
    q.add_argument("--patient-id", required=True, metavar="ID")
    q.add_argument("--folder", metavar="FOLDER", help="default: the user's received images")
    q.set_defaults(func=run_delete)

    p = subparsers.add_parser(
        "listen",
        help="receive CT series pushed by a scanner or PACS (DICOM Storage SCP)",
        description="Listen for C-STORE from the allowed AE titles only, one folder per series under "
        "--out (owner-only), until Ctrl+C or SIGTERM; prints each series received.",
    )
    p.add_argument("--port", type=int, default=DEFAULT_LISTEN_PORT, metavar="P")
    p.add_argument("--ae", default=DEFAULT_OUR_AE, metavar="AE", help="our AE title, what senders call")
    p.add_argument("--allow", required=True, metavar="AE[,AE...]", help="calling AE titles allowed to send")
    p.add_argument("--out", required=True, metavar="FOLDER", help="where the series go (made owner-only)")
    p.add_argument("--host", default="0.0.0.0", metavar="ADDR", help="the address to listen on")
    p.add_argument("--max-gb", type=float, default=20.0, metavar="GB", help="disk the folder may use")
    p.add_argument("--show-patient", action="store_true", help="print the patient of each series")
    p.add_argument("--tls", action="store_true", help="DICOM TLS (PEM files below or from the settings)")
    p.add_argument("--tls-ca", metavar="PEM")
    p.add_argument("--tls-cert", metavar="PEM")
    p.add_argument("--tls-key", metavar="PEM")
    p.set_defaults(func=run_listen)


def _tls(args: argparse.Namespace) -> TlsFiles:
    saved = load_settings().tls
    return TlsFiles(
        args.tls_cert or saved.certificate,
        args.tls_key or saved.private_key,
        args.tls_ca or saved.ca_certificates,
    )


def _node(args: argparse.Namespace) -> tuple[PacsNode, str, TlsFiles | None]:
    host, port = parse_address(args.address)
    node = PacsNode(args.ae, args.ae, host, port, tls=bool(args.tls)).checked()
    our = check_ae_title(args.our_ae or load_settings().our_ae or DEFAULT_OUR_AE, "our AE title (--our-ae)")
    return node, our, _tls(args) if args.tls else None


def run_echo(args: argparse.Namespace) -> int:
    """C-ECHO a PACS."""
    from acetadesk.pacs.query import echo

    node, our, tls = _node(args)
    ms = echo(node, our, tls)
    print(f"{node.label()} answered C-ECHO from {our} in {ms:.0f} ms")
    return 0


def run_find(args: argparse.Namespace) -> int:
    """C-FIND studies and series; a table, or JSON."""
    from acetadesk.pacs.query import QueryCriteria, find

    node, our, tls = _node(args)
    criteria = QueryCriteria(
        args.patient_id, args.patient_name, args.accession, args.study_date, args.modality
    )
    result = find(node, our, criteria.checked(), limit=args.limit, tls=tls)
    if args.json:
        rows = []
        for st in result.studies:
            for s in st.series:
                row = s.as_json() | {"study_date": st.study_date, "study_description": st.description}
                if args.show_patient:
                    row |= {"patient_name": st.patient_name, "patient_id": st.patient_id}
                rows.append(row)
        print(json.dumps(rows, indent=1))
        if result.truncated:
            print(f"acetadesk: {result.summary()}", file=sys.stderr)
        return 0
    print(f"{node.label()}: {result.summary()}")
    for st in result.studies:
        who = (
            f"  {st.patient_name or '(no name)'}  ID {st.patient_id or '(none)'}" if args.show_patient else ""
        )
        print(f"study {st.study_uid}  {st.study_date or '-'}  {st.description or '(no description)'}{who}")
        for s in st.series:
            images = "?" if s.images is None else str(s.images)
            desc = s.description or "(no description)"
            print(f"  series {s.series_uid}  {s.modality}  {images} images  {desc}")
    return 0


class _Progress:
    """Progress of a retrieve on stderr, one line rewritten in place (a terminal only)."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()
        self.last = ""

    def __call__(self, stage: str, fraction: float) -> None:
        if self.tty and stage != self.last:
            self.last = stage
            print(f"\r{stage} ({fraction:.0%})", end="", file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.tty and self.last:
            print(file=sys.stderr)


def run_get(args: argparse.Namespace) -> int:
    """Retrieve one series; exit 0 when it is complete."""
    from acetadesk.pacs.retrieve import retrieve_series

    node, our, tls = _node(args)
    if args.move and args.our_port is None:
        raise PacsError("--move needs --our-port P: the PACS sends the images to our AE title on that port.")
    if args.our_port is not None:
        check_port(args.our_port, "--our-port")
    progress = _Progress()
    try:
        result = retrieve_series(
            node,
            our,
            args.series,
            Path(args.out),
            study_uid=args.study.strip(),
            method="move" if args.move else "get",
            our_port=args.our_port,
            our_host=args.our_host,
            tls=tls,
            task=Task(progress),
        )
    finally:
        progress.done()
    print(result.summary())
    if not result.complete:
        raise PacsError(
            f"The series is incomplete ({result.already + result.received} of {result.total} images); "
            "run the same command again to fetch the rest."
        )
    return 0


def _cache_folder(value: str | None) -> Path:
    from acetadesk.pacs.cache import cache_root

    if value is None:
        return cache_root()
    folder = Path(value).expanduser()
    if not folder.is_dir():
        raise PacsError(f"No such folder: {folder}. Give the folder the listener writes into (--out).")
    return folder


def run_received(args: argparse.Namespace) -> int:
    """List what the listener received (or the window retrieved)."""
    from acetadesk.pacs.cache import list_series

    folder = _cache_folder(args.folder)
    series = list_series(folder)
    if args.json:
        rows = [
            {
                "folder": str(s.folder),
                "series_uid": s.series_uid,
                "study_uid": s.study_uid,
                "modality": s.modality,
                "description": s.description,
                "images": s.images,
                "complete": s.complete,
                "received": s.when(),
            }
            | (
                {"patient_name": s.patient.name, "patient_id": s.patient.patient_id}
                if args.show_patient
                else {}
            )
            for s in series
        ]
        print(json.dumps(rows, indent=1))
        return 0
    print(f"{len(series)} series in {folder}")
    for s in series:
        state = "" if s.complete else "  INCOMPLETE"
        who = (
            f"  {s.patient.name or '(no name)'}  ID {s.patient.patient_id or '(none)'}"
            if args.show_patient
            else ""
        )
        desc = s.description or "(no description)"
        print(f"{s.when()}  {s.modality or '?'}  {s.images} images  {desc}  {s.folder}{state}{who}")
    return 0


def run_delete(args: argparse.Namespace) -> int:
    """Delete one patient's received series."""
    from acetadesk.pacs.cache import delete_patient

    folder = _cache_folder(args.folder)
    series, files = delete_patient(folder, args.patient_id.strip())
    if not series:
        raise PacsError(f"No received series of that patient ID in {folder}; nothing was deleted.")
    print(f"deleted {series} series ({files} files) from {folder}")
    return 0


def run_listen(args: argparse.Namespace) -> int:
    """Receive series until Ctrl+C or SIGTERM."""
    from acetadesk.pacs.listener import Listener, ReceivedSeries
    from acetadesk.pacs.store import SeriesStore

    our = check_ae_title(args.ae, "our AE title (--ae)")
    allowed = [a for a in (x.strip() for x in args.allow.split(",")) if a]
    port = check_port(args.port, "--port")
    if not args.max_gb > 0:
        raise PacsError("--max-gb must be above 0.")
    out = Path(args.out).expanduser()
    if out.exists() and not out.is_dir():
        raise PacsError(f"--out {out} is a file; give a folder for the received series.")
    if not out.parent.is_dir():
        raise PacsError(f"--out {out}: the folder {out.parent} does not exist; create it first.")
    store = SeriesStore(out, int(args.max_gb * 1e9))
    lock = threading.Lock()

    def report(series: ReceivedSeries) -> None:
        with lock:
            print(series.line(args.show_patient), flush=True)

    listener = Listener(
        store, our, allowed, args.host, port, tls=_tls(args) if args.tls else None, on_series=report
    ).start()
    stop = threading.Event()
    said: list[str] = []

    def on_signal(signum: int, _frame: object) -> None:
        said.append("Ctrl+C" if signum == signal.SIGINT else signal.Signals(signum).name)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(
            f"listening as {our} on {args.host}:{listener.port}, accepting {', '.join(listener.allowed)}; "
            f"series go to {out} (Ctrl+C stops)",
            flush=True,
        )
        while not stop.wait(0.5):
            pass
    finally:
        listener.stop()
        store.flush()
        for s, h in previous.items():
            signal.signal(s, h)
    print(f"listener stopped ({said[0] if said else 'stopped'})", flush=True)
    return 0
