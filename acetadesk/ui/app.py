"""Starting the desktop program: the Qt application, the log file, the crash hook, the windows."""

from __future__ import annotations

import logging
import sys
import traceback

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QApplication

from acetadesk.base import logs
from acetadesk.base.logs import log_file
from acetadesk.ui import gc_guard

__all__ = ["log_file", "make_app", "open_main_window", "run", "run_monitor", "setup_logging"]

_handler: logging.Handler | None = None  # the window's log file handler, once set up


def setup_logging() -> None:
    """Log the session (and the libraries' records) to `log_file()`: `acetadesk.base.logs`."""
    global _handler
    _handler = logs.setup_logging("acetadesk-ui")


def _excepthook(kind, value, tb) -> None:
    """An error nobody caught (a bug in a slot): log it, tell the user in a sentence, keep running."""
    text = "".join(traceback.format_exception(kind, value, tb))
    logging.getLogger("acetadesk.ui").error("uncaught error:\n%s", text)
    sys.__excepthook__(kind, value, tb)  # the console (if any) sees it too
    app = QApplication.instance()
    for w in app.topLevelWidgets() if isinstance(app, QApplication) else []:
        if hasattr(w, "show_error") and w.isVisible():
            w.show_error(
                "Internal error",
                f"Something went wrong ({kind.__name__}); your work was not "
                "lost. Save the case and restart if the window misbehaves.",
                "details",
            )
            return


def _check_display() -> None:
    """On Linux without a display, Qt aborts with lines of xcb errors: say what to do instead."""
    import os

    if not sys.platform.startswith("linux") or os.environ.get("QT_QPA_PLATFORM"):
        return
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    from acetadesk.base.errors import AcetaDeskError

    raise AcetaDeskError(
        "no display to open the window on (DISPLAY is not set): run AcetaDesk on the desktop, or "
        "under xvfb-run; the command-line tools (acetadesk --help) need no display"
    )


def make_app(argv: list[str] | None = None) -> QApplication:
    """The Qt application (the existing one if there is one)."""
    existing = QApplication.instance()
    if isinstance(existing, QApplication):
        app = existing
    else:
        _check_display()
        app = QApplication(argv if argv is not None else sys.argv[:1])
    app.setApplicationName("AcetaDesk")
    app.setOrganizationName("AcetaDesk")
    app.setStyle("Fusion")
    setup_logging()
    sys.excepthook = _excepthook
    gc_guard.install(app)  # no Qt object may be finalised by the collector off this thread
    return app


def open_main_window(sample: bool = False, path: str | None = None):
    """Create and show the main window; open the sample or a path, or offer crash recovery."""
    from acetadesk.ui.main_window import MainWindow

    make_app()
    window = MainWindow()
    window.show()
    if sample:
        window.c.open_sample()
    elif path:
        window.c.open_path(path)
    else:
        QTimer.singleShot(200, window.offer_recovery)
    return window


def run(sample: bool = False, path: str | None = None) -> int:
    """The program's event loop with the main window; returns the exit status."""
    app = make_app()
    window = open_main_window(sample, path)
    code = app.exec()
    del window
    return int(code)


def run_monitor() -> int:
    """The print-room monitor window's event loop."""
    from acetadesk.ui.monitor import MonitorWindow

    app = make_app()
    window = MonitorWindow()
    window.show()
    code = app.exec()
    del window
    return int(code)
