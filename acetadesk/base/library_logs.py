"""Third-party log noise (ITK's C++ warnings, pydicom's logger) kept off the user's terminal.

ITK prints its warnings ("NiftiImageIO ... has unexpected scales in sform") straight to stderr from
C++; pydicom logs errors with tracebacks of its own. Both go to the program's log instead: ITK's
through a SimpleITK logger that forwards to Python logging, pydicom's through its logger, which
stops propagating to the terminal's handler (`route_library_logs`).
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger("acetadesk.itk")

LIBRARY_LOGGERS = ("pydicom", "pynetdicom", "PIL", "trimesh", "pyvista")
"""Loggers of libraries whose messages go to the log file, never to the terminal."""

LIBRARY_PATHS = (
    "pydicom",
    "pynetdicom",
    "SimpleITK",
    "pyvista",
    "vtkmodules",
    "trimesh",
    "PIL",
    "gdcm",
    "pylibjpeg",
)
"""Python warnings raised inside these packages are logged, not printed ('End of file reached
before delimiter' from pydicom on every damaged file)."""

_lock = threading.Lock()
_installed: object | None = None


def _itk_logger():
    """SimpleITK's global logger: every ITK message becomes a debug/info record of ours."""
    import SimpleITK as sitk

    class ItkToLogging(sitk.LoggerBase):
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

    return ItkToLogging()


def install_itk_logger() -> None:
    """Send ITK's messages to Python logging (once per process)."""
    global _installed
    with _lock:
        if _installed is None:
            logger = _itk_logger()
            logger.SetAsGlobalITKLogger()
            _installed = logger


_stderr_lock = threading.RLock()


@contextmanager
def native_stderr_to_log(logger: logging.Logger = log) -> Iterator[None]:
    """Within the block, text that C code writes to file descriptor 2 (the NIfTI library's
    '** ERROR: nifti_convert_nhdr2nim: bad dim[0]') goes to the log instead of the terminal."""
    import tempfile

    with _stderr_lock:
        try:
            saved = os.dup(2)
        except OSError:  # no file descriptor 2 (a windowed program on Windows)
            yield
            return
        with tempfile.TemporaryFile() as sink:
            try:
                os.dup2(sink.fileno(), 2)
                yield
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                sink.seek(0)
                text = sink.read().decode("utf-8", "replace").strip()
                if text:
                    logger.info("library output: %s", text[:4000])


@contextmanager
def quiet_itk() -> Iterator[None]:
    """Within the block, ITK's warnings and its C libraries' prints go to the log, not to stderr."""
    install_itk_logger()
    with native_stderr_to_log():
        yield


def route_library_logs(handler: logging.Handler | None = None) -> None:
    """Stop library loggers and warnings from reaching the terminal; with `handler`, write them there."""
    for name in ("acetadesk.libraries", *LIBRARY_LOGGERS):
        logger = logging.getLogger(name)
        logger.propagate = False
        if handler is not None and handler not in logger.handlers:
            logger.addHandler(handler)
    if "SimpleITK" in sys.modules:  # else the readers install it when they first read (quiet_itk)
        install_itk_logger()
    _install_warning_router()


def _install_warning_router() -> None:
    """Warnings raised in library code go to the log; the program's own still show as before."""
    if getattr(warnings.showwarning, "_acetadesk_router", False):
        return
    previous = warnings.showwarning
    libraries = logging.getLogger("acetadesk.libraries")

    def show(message, category, filename, lineno, file=None, line=None):
        if any(f"/{name}/" in str(filename).replace("\\", "/") for name in LIBRARY_PATHS):
            libraries.info("%s: %s (%s:%s)", category.__name__, message, filename, lineno)
        else:
            previous(message, category, filename, lineno, file, line)

    show._acetadesk_router = True  # type: ignore[attr-defined]  # noqa: SLF001 (our own marker)
    warnings.showwarning = show
