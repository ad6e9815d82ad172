"""`acetadesk gui [--sample] [PATH]` and `acetadesk monitor`: the desktop windows (Qt imported lazily)."""

from __future__ import annotations

from acetadesk.base.errors import AcetaDeskError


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


def open_window(sample: bool = False, path: str | None = None) -> int:
    """Run the main window until it closes; returns the exit status."""
    try:
        from acetadesk.ui.app import run
    except ImportError as exc:
        raise _qt_missing(exc) from exc
    return run(sample=sample, path=path)


def open_monitor() -> int:
    """Run the print-room monitor window until it closes."""
    try:
        from acetadesk.ui.app import run_monitor
    except ImportError as exc:
        raise _qt_missing(exc) from exc
    return run_monitor()


__all__ = ["open_monitor", "open_window", "register"]
