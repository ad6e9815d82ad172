"""Python's cyclic garbage collector, run on the GUI thread only while the Qt application lives.

The collector normally runs in whichever thread happens to allocate when a generation's count
passes its threshold: a job thread reading DICOM headers could then finalise a Qt object left in
an old reference cycle, and `QObject::~QObject` off the GUI thread deadlocks against the GUI
thread (shiboken wants the GIL the GUI thread holds while it waits on a Qt mutex; issue 12). So
while the window runs, the automatic collector is off and a timer on the GUI thread collects the
generations whose counts passed their thresholds (the cadence Python itself would follow, only
on the right thread). pyqtgraph ships a helper of the same idea. The CLI and the headless
pipeline never start Qt and keep the normal collector.
"""

from __future__ import annotations

import gc
import logging
import threading

from PySide6.QtCore import QObject, QTimer

log = logging.getLogger(__name__)

CHECK_INTERVAL_MS = 200  # counts are compared with the thresholds this often; a check costs ~1 us

_guard: GuiGarbageCollector | None = None


class GuiGarbageCollector(QObject):
    """Switches the automatic collector off and collects from a QTimer on the GUI thread."""

    def __init__(self, interval_ms: int = CHECK_INTERVAL_MS, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._thread = threading.get_ident()
        self._was_enabled = gc.isenabled()
        self.collections = [0, 0, 0]  # per generation, for tests and the log
        self._timer = QTimer(self, interval=interval_ms)
        self._timer.timeout.connect(self.check)
        gc.disable()
        self._timer.start()

    def check(self) -> int:
        """Collect the oldest generation whose count passed its threshold (Python's own rule)."""
        if threading.get_ident() != self._thread:  # never: a QTimer fires on its own thread
            return -1
        t0, t1, t2 = gc.get_threshold()
        c0, c1, c2 = gc.get_count()
        generation = -1
        if c0 > t0 > 0:
            generation = 0
            if c1 > t1:
                generation = 1
                if c2 > t2:
                    generation = 2
        if generation >= 0:
            gc.collect(generation)
            self.collections[generation] += 1
        return generation

    def stop(self) -> None:
        """Collect everything on this thread, then give the automatic collector back."""
        self._timer.stop()
        gc.collect()
        if self._was_enabled:
            gc.enable()


def install(app: QObject) -> GuiGarbageCollector:
    """Start collecting on the GUI thread for the life of `app` (once; returns the running guard)."""
    global _guard
    if _guard is None:
        _guard = GuiGarbageCollector(parent=app)
        app.aboutToQuit.connect(uninstall)  # type: ignore[attr-defined]
        log.debug("cyclic garbage collection moved to the GUI thread")
    return _guard


def uninstall() -> None:
    """Stop the guard (the application quits, or the GUI tests are over): normal collection again."""
    global _guard
    if _guard is not None:
        guard, _guard = _guard, None
        guard.stop()
        guard.deleteLater()


def active() -> GuiGarbageCollector | None:
    """The running guard, if the Qt application installed one."""
    return _guard
