"""Printing commands: ``estimate``, ``slice``, ``print``, ``jobs`` (logic lives in acetadesk.printing)."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from acetadesk.base.errors import PrintingError
from acetadesk.base.files_atomic import check_writable
from acetadesk.commands.checks import not_negative, positive


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the printing commands to the CLI."""
    est = subparsers.add_parser("estimate", help="print time, filament and cost of models (slices them)")
    est.add_argument("models", nargs="+", type=Path, metavar="MODEL", help="STL, OBJ, PLY or 3MF")
    est.add_argument("--json", action="store_true", help="a JSON list, one object per model")
    _common(est)
    est.add_argument("--price-per-kg", type=float, help="filament price per kg (default: the profile's)")
    est.add_argument(
        "--full-mesh",
        action="store_true",
        help="slice every triangle of a big model (default: a decimated copy above 200 k triangles)",
    )
    est.set_defaults(func=cmd_estimate)

    sl = subparsers.add_parser("slice", help="slice a model into G-code with CuraEngine")
    sl.add_argument("model", type=Path)
    sl.add_argument("--out", type=Path, required=True, help="the G-code file to write")
    sl.add_argument(
        "--flavor",
        choices=("marlin", "ultigcode"),
        help="marlin for USB printing (heats itself), ultigcode for the UM2's SD card menu",
    )
    _common(sl)
    sl.set_defaults(func=cmd_slice)

    pr = subparsers.add_parser("print", help="stream G-code to the printer over USB")
    pr.add_argument("gcode", type=Path, nargs="?")
    pr.add_argument("--port", help="serial port (e.g. /dev/ttyACM0, COM3) or pyserial URL")
    pr.add_argument("--baud", type=int, default=250000, help="serial speed (default 250000, the UM2's)")
    pr.add_argument("--list-ports", action="store_true", help="list USB serial ports and exit")
    pr.add_argument("--case", default="unlabelled", help="de-identified case label for the job record")
    pr.add_argument(
        "--sd-upload", metavar="NAME", help="upload to the printer's SD card (8.3 name) and start it"
    )
    pr.add_argument("--sd-card", type=Path, metavar="DRIVE", help="write to a mounted SD card instead")
    pr.set_defaults(func=cmd_print)

    jb = subparsers.add_parser("jobs", help="list the slice and print jobs of the print room")
    jb.add_argument("--json", action="store_true")
    jb.add_argument("--limit", type=int, default=50, help="the newest N jobs (default 50; 0: all)")
    jb.add_argument("--note", nargs=2, metavar=("ID", "TEXT"), help="add an operator's note to a job")
    jb.set_defaults(func=cmd_jobs)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        default=[],
        help="a Cura setting on top of the profile, e.g. --set infill_sparse_density=20",
    )
    p.add_argument("--profile", help="printer profile id (default: ultimaker2_plus_paper)")
    p.add_argument(
        "--orient",
        default="auto",
        help="auto (the fastest resting pose that keeps the acetabular cup free of support), "
        "paper (the paper's pose: iliac wing down, cup up), asis, or RX,RY,RZ degrees",
    )
    p.add_argument("--case", default="unlabelled", help="de-identified case label for the job record")


def _orientation(text: str):
    from acetadesk.printing.slicing.placement import Orientation, rotation_from_euler_deg

    if text in ("auto", "asis", "paper"):
        return text
    try:
        rx, ry, rz = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise PrintingError(f"--orient {text!r}: use auto, paper, asis or three angles like 90,0,45") from exc
    if not all(math.isfinite(v) for v in (rx, ry, rz)):
        raise PrintingError(f"--orient {text!r}: the three angles must be finite numbers, like 90,0,45")
    return Orientation(rotation_from_euler_deg(rx, ry, rz), f"manual {rx:g},{ry:g},{rz:g} deg")


def _progress_printer(enabled: bool):
    last_at = [0.0]
    last_stage = [""]

    def show(stage: str, fraction: float) -> None:
        now = time.monotonic()
        if enabled and (now - last_at[0] > 0.5 or stage != last_stage[0]):
            last_at[0], last_stage[0] = now, stage
            print(f"\r{stage[:50]:<50} {fraction:6.1%}", end="", file=sys.stderr, flush=True)

    return show


def _check_inputs(models: list[Path], profile, overrides: dict, flavor: str | None = None) -> list:
    """Read every model and resolve the settings before any job is recorded.

    A user's mistake (a typo in a path, a folder, a file that is not a model or holds no triangles,
    an unknown --set key) is then refused with exit status 2 and leaves no failed job in the print
    room; the meshes read are what gets sliced.
    """
    from acetadesk.printing.slicing.slicer import load_mesh

    meshes = [load_mesh(m) for m in models]
    profile.resolve(overrides, flavor)
    return meshes


def cmd_estimate(args: argparse.Namespace) -> int:
    """``acetadesk estimate MODEL [MORE ...] [--json]``."""
    from acetadesk.base.progress import Task
    from acetadesk.printing.slicing.estimate import EstimateCache, estimate_model, reduction_percent
    from acetadesk.printing.slicing.profiles import get_profile, parse_assignments

    not_negative("--price-per-kg", args.price_per_kg)
    profile = get_profile(args.profile)
    overrides = parse_assignments(args.set)
    orientation = _orientation(args.orient)
    meshes = _check_inputs(args.models, profile, overrides)
    results = []
    cache = EstimateCache()
    with _stop_as_interrupt() as stop, _job_record() as record:
        for model, mesh in zip(args.models, meshes, strict=True):
            job = record.start(
                "estimate",
                args.case,
                model=model,
                printer=profile.name,
                settings={**profile.settings, **overrides},
            )
            try:
                task = Task(progress=stop.guard(_progress_printer(not args.json and sys.stderr.isatty())))
                est = estimate_model(
                    mesh,
                    profile,
                    overrides,
                    price_per_kg=args.price_per_kg,
                    orientation=orientation,
                    task=task,
                    model_name=Path(model).name,
                    cache=cache,
                    copy=not args.full_mesh,
                )
                stop.check()  # a stop swallowed on the way is not a finished estimate
            except BaseException as exc:
                record.finish(job, "cancelled" if isinstance(exc, KeyboardInterrupt) else "failed", str(exc))
                raise
            record.finish(job, "finished", "estimated", estimate=est.to_json())
            results.append(est)
            if sys.stderr.isatty() and not args.json:
                print("\r" + " " * 60 + "\r", end="", file=sys.stderr)
            for warning in est.warnings:
                print(f"acetadesk: warning: {Path(model).name}: {warning}", file=sys.stderr)
            if not args.json:  # each model's line as soon as it is known
                _print_estimate(est, results[0] if len(results) > 1 else None)
    out = [e.to_json() for e in results]
    for i, item in enumerate(out[1:], start=1):
        item["reduction_vs_first_percent"] = round(
            reduction_percent(results[0].print_time_s, results[i].print_time_s), 1
        )
    if args.json:
        print(json.dumps(out, indent=2))
    return 0


def _print_estimate(e, first=None) -> None:
    """One model's estimate line, and how it compares with the first model's."""
    from acetadesk.printing.slicing.estimate import format_duration, reduction_percent

    support = f", support {e.support_filament_mm / 1000:.2f} m" if e.support_filament_mm else ""
    print(
        f"{e.model}: {format_duration(e.print_time_s)} ({e.print_time_s:.0f} s), "
        f"{e.filament_mm / 1000:.2f} m = {e.filament_g:.0f} g, {e.cost:.2f} {e.currency} "
        f"at {e.price_per_kg:g} {e.currency}/kg{support}; {e.orientation}"
        + (f"; {e.copy_note}" if e.sliced_copy else ""),
        flush=True,
    )
    if first is not None:
        pct = reduction_percent(first.print_time_s, e.print_time_s)
        word = "less" if pct >= 0 else "more"
        print(f"{e.model} takes {abs(pct):.0f}% {word} time than {first.model}", flush=True)


def _job_record():
    """The job record; a record moved aside or read-only is said in one line (the work goes on)."""
    from acetadesk.printing.jobs import JobRecord

    record = JobRecord()
    if record.notice:
        print(f"acetadesk: note: {record.notice}", file=sys.stderr)
    return record


def cmd_slice(args: argparse.Namespace) -> int:
    """``acetadesk slice MODEL --out FILE.gcode [--flavor marlin|ultigcode] [--set KEY=VALUE ...]``."""
    from acetadesk.base.progress import Task
    from acetadesk.printing.slicing.estimate import estimate_from_slice, format_duration
    from acetadesk.printing.slicing.profiles import get_profile, parse_assignments
    from acetadesk.printing.slicing.slicer import slice_model

    profile = get_profile(args.profile)
    overrides = parse_assignments(args.set)
    orientation = _orientation(args.orient)
    if args.out.is_dir():
        raise PrintingError(f"--out {args.out} is a folder; give the G-code file to write")
    check_writable(args.out, "--out")  # a missing or unwritable folder is said before the slicing
    (mesh,) = _check_inputs([args.model], profile, overrides, args.flavor)
    with _stop_as_interrupt() as stop, _job_record() as record:
        job = record.start(
            "slice",
            args.case,
            model=args.model,
            printer=profile.name,
            settings={**profile.settings, **overrides},
        )
        try:
            result = slice_model(
                mesh,
                args.out,
                profile,
                overrides,
                flavor=args.flavor,
                orientation=orientation,
                model_name=Path(args.model).name,
                task=Task(progress=stop.guard(_progress_printer(sys.stderr.isatty()))),
            )
            stop.check()  # a stop swallowed on the way is not a finished slice
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt):
                _remove_own_work(args.out.parent)
            record.finish(job, "cancelled" if isinstance(exc, KeyboardInterrupt) else "failed", str(exc))
            raise
        est = estimate_from_slice(result, profile)
        record.finish(
            job, "finished", f"sliced to {args.out.name}", gcode=result.gcode_path, estimate=est.to_json()
        )
    if sys.stderr.isatty():
        print("\r" + " " * 60 + "\r", end="", file=sys.stderr)
    for warning in result.warnings:
        print(f"acetadesk: warning: {Path(args.model).name}: {warning}", file=sys.stderr)
    print(
        f"{args.out}: {format_duration(result.print_time_s)}, {result.filament_mm / 1000:.2f} m "
        f"({est.filament_g:.0f} g), {result.layer_count} layers, {result.flavor}, {result.orientation}"
    )
    return 0


def cmd_print(args: argparse.Namespace) -> int:
    """``acetadesk print FILE.gcode --port PORT [--baud 250000]``: 0 only when every line was acknowledged."""
    from acetadesk.printing import simulator
    from acetadesk.printing.gcode_check import check_print_file
    from acetadesk.printing.jobs import PrintJobRecorder
    from acetadesk.printing.sdcard import write_to_card
    from acetadesk.printing.slicing.estimate import format_duration
    from acetadesk.printing.usb.connection import PrinterBusy, PrinterConnection, list_ports

    simulator.register()  # --port um2sim://NAME: the simulated printer (for demos and tests)
    positive("--baud", args.baud)
    if args.list_ports:
        for p in list_ports():
            mark = "*" if p.likely_printer else " "
            print(f"{mark} {p.device}\t{p.description}\t{p.hwid}")
        return 0
    if args.gcode is None:
        raise PrintingError("give the G-code file to print")
    if not args.gcode.is_file():
        raise PrintingError(f"{args.gcode} does not exist")
    if not args.sd_card and not args.port:
        raise PrintingError("give --port (see --list-ports)")
    # the file proves it is a whole job before any port is opened (that resets a UM2) or job recorded
    purpose = "sd-card" if args.sd_card else ("sd-upload" if args.sd_upload else "usb")
    checked = check_print_file(args.gcode, purpose)
    with _job_record() as record:
        if args.sd_card:
            job = record.start("sd-card", args.case, gcode=args.gcode)
            target = write_to_card(args.gcode, args.sd_card, checked=checked)
            record.finish(job, "finished", f"written to the card as {target.name}")
            print(f"written as {target}; print it from the printer's menu")
            return 0
        busy = record.sd_print_on(args.port)
        if busy:
            raise PrinterBusy(
                f"job {busy['id']} prints from the SD card on {args.port}; opening the port "
                "would reset the printer and stop it. Wait until it is done"
            )
        connection = PrinterConnection(args.port, args.baud)
        stopped_by: list[int] = []
        requested_early: list[int] = []
        streaming = threading.Event()

        def on_stop_signal(signum, frame) -> None:
            # Ctrl+C, and SIGTERM (logout, `timeout`, a service stop) the same way: a safe stop
            if not streaming.is_set():
                requested_early.append(signum)  # remembered: a library may swallow what follows
                raise KeyboardInterrupt  # nothing is printing yet: stop here
            if stopped_by:
                print("\nemergency stop (M112)", file=sys.stderr)
                connection.emergency_stop()
                return
            stopped_by.append(signum)
            name = "Ctrl+C" if signum == signal.SIGINT else signal.Signals(signum).name
            print(f"\n{name}: cancelling safely (Ctrl+C again: emergency stop)...", file=sys.stderr)
            connection.cancel()

        outcome = None
        with _stop_signals(on_stop_signal):
            try:
                firmware = connection.connect()
                print(f"connected: {firmware.name}", file=sys.stderr)
                kind = "sd-upload" if args.sd_upload else "print"
                job = record.start(kind, args.case, gcode=args.gcode, printer=firmware.name, port=args.port)
                connection.subscribe(PrintJobRecorder(record, job))
                connection.subscribe(_progress_line(format_duration))
                try:
                    connection.start_job(args.gcode, upload_as=args.sd_upload, checked=checked)
                except BaseException as exc:
                    record.finish(
                        job, "cancelled" if isinstance(exc, KeyboardInterrupt) else "failed", str(exc)
                    )
                    raise
                streaming.set()
                if requested_early and not stopped_by:  # a stop swallowed before the job started
                    on_stop_signal(requested_early[0], None)
                while outcome is None:
                    outcome = connection.wait(0.5)
            finally:
                if args.sd_upload and outcome is not None and outcome.outcome == "finished":
                    record.finish(
                        job, "printing-from-sd", f"uploaded as {args.sd_upload}; printing from the card"
                    )
                connection.close()  # a job still running (an exception here) is cancelled safely first
    print(f"\n{outcome.outcome}: {outcome.message}", file=sys.stderr)
    if stopped_by:
        return 128 + stopped_by[0]
    return 0 if outcome.all_acknowledged else 1


def _progress_line(format_duration):
    """A printer-event listener that keeps one progress line on stderr."""
    last = [0.0]

    def show(event) -> None:
        if event.kind == "progress" and time.monotonic() - last[0] > 1.0:
            last[0] = time.monotonic()
            p = event.data
            eta = format_duration(p.eta_s) if p.eta_s is not None else "?"
            layer = f" layer {p.layer}/{p.layer_count}" if p.layer is not None else ""
            print(
                f"\r{p.lines_acked}/{p.lines_total} lines ({p.fraction:.1%}){layer}, ETA {eta}, "
                f"resends {p.resends_per_1000:.1f}/1000   ",
                end="",
                file=sys.stderr,
                flush=True,
            )
        elif event.kind in ("error", "state") and event.message:
            print(f"\n{event.kind}: {event.message}", file=sys.stderr)

    return show


def _remove_own_work(*folders: Path) -> None:
    """Remove this process's slice working folders from ``folders`` and the temporary folder: a stop
    that comes just after one was made, before its ``with`` could clean it up, would leave it."""
    import shutil
    import tempfile

    from acetadesk.printing.slicing.slicer import work_prefix

    for folder in (*folders, Path(tempfile.gettempdir())):
        for kind in ("orient", "slice", "estimate"):
            for entry in Path(folder).glob(f"{work_prefix(kind)}*"):
                shutil.rmtree(entry, ignore_errors=True)


class _StopRequest:
    """Whether SIGTERM or Ctrl+C came while a command worked.

    The signal raises `KeyboardInterrupt` wherever the main thread is, and a library may swallow it
    there (trimesh catches ``BaseException`` in places); so the request is also remembered, raised
    again at the next progress report and checked before the work is recorded as a success.
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def check(self) -> None:
        """Raise `KeyboardInterrupt` if a stop was asked for."""
        if self.signum is not None:
            raise KeyboardInterrupt

    def guard(self, progress):
        """``progress`` that first honours a stop request (one a library swallowed, too)."""

        def report(stage: str, fraction: float) -> None:
            self.check()
            progress(stage, fraction)

        return report


@contextlib.contextmanager
def _stop_as_interrupt() -> Iterator[_StopRequest]:
    """SIGTERM and Ctrl+C stop the work as `KeyboardInterrupt`: the engine is stopped, working
    folders are removed and the job is recorded as cancelled (Python's default for SIGTERM would end
    at once, leaving them). Call the request's ``check()`` before recording success."""
    stop = _StopRequest()

    def interrupt(signum, frame) -> None:
        stop.signum = signum
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    wanted = [signal.SIGINT] + ([signal.SIGTERM] if hasattr(signal, "SIGTERM") else [])
    previous = {sig: signal.signal(sig, interrupt) for sig in wanted}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def _stop_signals(handler) -> Iterator[None]:
    """Route SIGINT and SIGTERM to ``handler`` meanwhile (main thread only; others keep theirs)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    wanted = [signal.SIGINT] + ([signal.SIGTERM] if hasattr(signal, "SIGTERM") else [])
    previous = {sig: signal.getsignal(sig) for sig in wanted}
    for sig in wanted:
        signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def cmd_jobs(args: argparse.Namespace) -> int:
    """``acetadesk jobs [--json]``."""

    not_negative("--limit", args.limit)
    if args.note and not args.note[0].isdigit():
        raise PrintingError(f"--note {args.note[0]!r}: give the job's number first (see acetadesk jobs)")
    with _job_record() as record:
        if args.note:
            record.add_note(int(args.note[0]), args.note[1])
        jobs = record.list(args.limit)
    if args.json:
        print(json.dumps(jobs, indent=2, default=str))
        return 0
    if not jobs:
        print("no jobs recorded yet")
        return 0
    for j in jobs:
        est = j.get("estimate") or {}
        t = est.get("print_time_s")
        duration = f" {t / 3600:.1f} h" if t else ""
        print(
            f"{j['id']:>4} {j['started_at']} {j['kind']:<9} {j['case_label']:<14} {j['outcome']:<16}"
            f"{duration} {j.get('model_file') or j.get('gcode_file') or ''}"
            f"{'  resends ' + str(j['resends']) if j.get('resends') else ''}"
        )
    return 0
