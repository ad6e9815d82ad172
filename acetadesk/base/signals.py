"""Ctrl+C and SIGTERM on the command line: a clean exit at any moment, partial files removed.

While the command line starts (the argument parser imports VTK, GDCM and ITK, seconds on a busy
machine) a signal ends the process at once with one line and the shell's status (130 for Ctrl+C,
143 for SIGTERM): unwinding through a half-imported native library is what printed tracebacks and
crashed with a segfault. Once the command runs, Ctrl+C raises KeyboardInterrupt and SIGTERM raises
`Terminated`, so that every `atomic_output` removes its temporary file on the way out.
Only this module's standard-library imports happen before the handlers are in place.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from typing import Any

INTERRUPTED_STATUS = 130
TERMINATED_STATUS = 143
"""128 + the signal's number, what a shell reports for a process ended by SIGINT / SIGTERM."""


class Terminated(BaseException):
    """SIGTERM arrived while a command ran: unwinds like Ctrl+C (partial output files removed)."""


def _wanted() -> list[signal.Signals]:
    return [signal.SIGINT] + ([signal.SIGTERM] if hasattr(signal, "SIGTERM") else [])


def _exit_now(signum: int, frame: Any) -> None:
    interrupted = signum == signal.SIGINT
    line = b"acetadesk: interrupted\n" if interrupted else b"acetadesk: terminated\n"
    with contextlib.suppress(OSError):
        os.write(2, line)
    os._exit(INTERRUPTED_STATUS if interrupted else TERMINATED_STATUS)


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated()


def install_startup_handlers() -> dict[int, Any]:
    """Exit at once on Ctrl+C or SIGTERM (while the program starts); the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, _exit_now) for sig in _wanted()}


def install_run_handlers() -> None:
    """Ctrl+C raises KeyboardInterrupt, SIGTERM raises Terminated (while a command runs)."""
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, _raise_terminated)


def restore_handlers(previous: dict[int, Any]) -> None:
    """Put back the handlers `install_startup_handlers` replaced."""
    for sig, handler in previous.items():
        signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
