"""Third-party log noise (ITK's C++ warnings, pydicom's logger) kept off the user's terminal.

ITK prints its warnings ("NiftiImageIO ... has unexpected scales in sform") straight to stderr from
C++; pydicom logs errors with tracebacks of its own. Both go to the program's log instead: ITK's
through a SimpleITK logger that forwards to Python logging, pydicom's through its logger, which
stops propagating to the terminal's handler (`route_library_logs`).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import SimpleITK as sitk

log = logging.getLogger("acetadesk.itk")

LIBRARY_LOGGERS = ("pydicom", "PIL", "trimesh", "pyvista")
"""Loggers of libraries whose messages go to the log file, never to the terminal."""

_lock = threading.Lock()
_installed: sitk.LoggerBase | None = None


class _ItkToLogging(sitk.LoggerBase):
    """SimpleITK's global logger: every ITK message becomes a debug/warning record of ours."""

    def DisplayText(self, t: str) -> None:
        log.debug("%s", t.strip())

    def DisplayErrorText(self, t: str) -> None:
        log.info("ITK error: %s", t.strip())

    def DisplayWarningText(self, t: str) -> None:
        log.info("ITK warning: %s", t.strip())

    def DisplayGenericOutputText(self, t: str) -> None:
        log.debug("%s", t.strip())

    def DisplayDebugText(self, t: str) -> None:
        log.debug("%s", t.strip())


def install_itk_logger() -> None:
    """Send ITK's messages to Python logging (once per process)."""
    global _installed
    with _lock:
        if _installed is None:
            logger = _ItkToLogging()
            logger.SetAsGlobalITKLogger()
            _installed = logger


@contextmanager
def quiet_itk() -> Iterator[None]:
    """Within the block, ITK's warnings go to the log, not to stderr."""
    install_itk_logger()
    yield


def route_library_logs(handler: logging.Handler | None = None) -> None:
    """Stop library loggers from reaching the terminal; with `handler`, write them there instead."""
    for name in LIBRARY_LOGGERS:
        logger = logging.getLogger(name)
        logger.propagate = False
        if handler is not None and handler not in logger.handlers:
            logger.addHandler(handler)
    install_itk_logger()
