"""`acetadesk gui [--sample] [PATH]` and `acetadesk monitor`: the desktop windows (Qt imported lazily)."""

from __future__ import annotations

import signal

from acetadesk.base.errors import AcetaDeskError
from acetadesk.base.signals import restore_handlers


def register(subparsers) -> None:
    """Add the window commands."""
    p = subparsers.add_parser(
        "gui",
        help="open the desktop application",
        description="Open the AcetaDesk window, optionally on the sample case, a CT "
        "(DICOM folder or volume file) or a saved case.",
    )
    p.add_argument(
        "--sample", action="store_true", help="open the bundled sample case (synthetic hemipelvis)"
    )
    p.add_argument("path", nargs="?", help="a DICOM folder, a NIfTI/NRRD/MHA file or a .acetacase folder")
    p.set_defaults(func=lambda a: open_window(a.sample, a.path))
    m = subparsers.add_parser(
        "monitor",
        help="open the print-room monitor window",
        description="The print room: every job of the job record, the running job, "
        "temperatures, and pause / resume / cancel / emergency stop.",
    )
    m.set_defaults(func=lambda a: open_monitor())


def _qt_missing(exc: ImportError) -> AcetaDeskError:
    return AcetaDeskError(
        f"the desktop window needs Qt (PySide6), pyvistaqt and pyqtgraph ({exc.name or exc} is "
        "missing); install them with `pip install acetadesk` or use the command line"
    )


def _window_signals() -> None:
    """A window ends at once on SIGTERM or a terminal's Ctrl+C, as a program killed by them does (the
    case is autosaved after every step and offered back at the next start). The command line's
    handlers would raise inside a Qt slot, where the event loop catches it and goes on."""
    restore_handlers({signal.SIGINT: signal.SIG_DFL, signal.SIGTERM: signal.SIG_DFL})


def open_window(sample: bool = False, path: str | None = None) -> int:
    """Run the main window until it closes; returns the exit status."""
    _window_signals()
    try:
        from acetadesk.ui.app import run
    except ImportError as exc:
        raise _qt_missing(exc) from exc
    return run(sample=sample, path=path)


def open_monitor() -> int:
    """Run the print-room monitor window until it closes."""
    _window_signals()
    try:
        from acetadesk.ui.app import run_monitor
    except ImportError as exc:
        raise _qt_missing(exc) from exc
    return run_monitor()


__all__ = ["open_monitor", "open_window", "register"]
