"""Keeping the computer awake while it prints (a ward laptop going to sleep kills a USB print).

Linux: ``systemd-inhibit`` holding a sleep/idle lock; Windows: ``SetThreadExecutionState``;
macOS: ``caffeinate``. Where none works the print goes on and a warning says so.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys
from types import TracebackType

log = logging.getLogger(__name__)

_ES_CONTINUOUS = 0x80000000
_ES_SYSTEM_REQUIRED = 0x00000001


class SleepInhibitor:
    """A context manager (and start/stop object) that keeps the system from sleeping."""

    def __init__(self, reason: str = "AcetaDesk is printing over USB") -> None:
        self.reason = reason
        self.method = "none"
        self._proc: subprocess.Popen | None = None

    def start(self) -> str:
        """Take the lock; return the method (``systemd-inhibit``, ``windows``, ``caffeinate``, ``none``)."""
        if self.method != "none":
            return self.method
        try:
            if sys.platform == "win32":
                import ctypes

                ok = ctypes.windll.kernel32.SetThreadExecutionState(  # type: ignore[attr-defined]
                    _ES_CONTINUOUS | _ES_SYSTEM_REQUIRED
                )
                self.method = "windows" if ok else "none"
            elif sys.platform == "darwin" and shutil.which("caffeinate"):
                self._proc = subprocess.Popen(
                    ["caffeinate", "-i", "-w", str(os.getpid())],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                self.method = "caffeinate"
            elif shutil.which("systemd-inhibit"):
                self._proc = subprocess.Popen(
                    [
                        "systemd-inhibit",
                        "--what=sleep:idle",
                        "--who=AcetaDesk",
                        f"--why={self.reason}",
                        "--mode=block",
                        "cat",
                    ],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                try:
                    self._proc.wait(timeout=0.3)  # exits at once when logind is not there
                    self._proc = None
                    self.method = "none"
                except subprocess.TimeoutExpired:
                    self.method = "systemd-inhibit"
        except OSError as exc:
            log.warning("cannot keep the computer awake (%s); disable sleep by hand for long prints", exc)
            self.method = "none"
        if self.method == "none":
            log.warning("cannot keep the computer awake here; disable sleep by hand for long prints")
        return self.method

    def stop(self) -> None:
        """Release the lock."""
        if self._proc is not None:
            try:
                if self._proc.stdin:
                    self._proc.stdin.close()
                self._proc.terminate()
                self._proc.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                self._proc.kill()
            self._proc = None
        if self.method == "windows":
            import ctypes

            ctypes.windll.kernel32.SetThreadExecutionState(_ES_CONTINUOUS)  # type: ignore[attr-defined]
        self.method = "none"

    def __enter__(self) -> SleepInhibitor:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()
