"""Windows open a CT and close while other threads allocate: no Qt object is finalised off the GUI thread.

Issue 12: Python's cyclic collector ran in the job thread that read a dropped DICOM folder and
finalised a QObject from an old reference cycle; the QObject's destructor then deadlocked with the
GUI thread. Here the thresholds are turned down so that the collector would run every few
allocations, two plain threads allocate cycles non-stop, and each window loads the phantom (its
header reading allocates on a job thread, as in the report) and is closed. QObjects left in
reference cycles record the thread that finalises them: it must be the GUI thread, every time.
Without the GUI-thread collector this fails (or hangs: the thread timeout then ends it with stacks).
"""

from __future__ import annotations

import gc
import threading
import time
from typing import ClassVar

import pytest
from PySide6.QtCore import QObject

from tests.ui.conftest import close_window, open_window

pytestmark = [pytest.mark.gui]

WINDOWS = 3
COARSE_SPACING_MM = (4.0, 4.0, 4.0)  # a small series: the test is about threads, not voxels
ORPHANS_PER_WINDOW = 50
STRESS_THRESHOLDS = (100, 1, 1)


class _Orphan(QObject):
    """A QObject kept alive only by a reference cycle (a signal's lambda capturing its owner)."""

    finalised_in: ClassVar[list[int]] = []

    def __init__(self) -> None:
        super().__init__()
        self.me = self

    def __del__(self) -> None:
        _Orphan.finalised_in.append(threading.get_ident())


def _allocate(stop: threading.Event) -> None:
    while not stop.wait(0.001):  # a breath between batches: the GUI and the load still run
        for _ in range(50):
            loop: list = []
            loop.append(loop)  # garbage only the cyclic collector frees


@pytest.fixture(scope="module")
def coarse_dicom(tmp_path_factory: pytest.TempPathFactory):
    """The phantom as a small DICOM series (about 60 slices)."""
    from acetadesk.sample.phantom import PhantomSpec, write_phantom_case

    return write_phantom_case(tmp_path_factory.mktemp("coarse"), PhantomSpec(spacing=COARSE_SPACING_MM))


@pytest.mark.timeout(60)
def test_windows_load_and_close_while_threads_allocate(qtbot, screenshot_dir, coarse_dicom):
    # the imports come before the stress: they are not under test
    import acetadesk.imaging.load
    import acetadesk.ui.main_window  # noqa: F401

    gui = threading.get_ident()
    _Orphan.finalised_in.clear()
    old = gc.get_threshold()
    stop = threading.Event()
    threads = [threading.Thread(target=_allocate, args=(stop,), daemon=True) for _ in range(2)]
    gc.set_threshold(*STRESS_THRESHOLDS)
    try:
        for t in threads:
            t.start()
        for _ in range(WINDOWS):
            driver = open_window(qtbot, screenshot_dir)
            c = driver.c
            for _ in range(ORPHANS_PER_WINDOW):
                _Orphan()
            c.open_path(coarse_dicom)
            driver.wait(lambda c=c: c.volume is not None and not c.busy, 30, "the CT to load")
            close_window(driver)
            del driver, c
        deadline = time.monotonic() + 10.0
        while len(_Orphan.finalised_in) < WINDOWS * ORPHANS_PER_WINDOW and time.monotonic() < deadline:
            qtbot.wait(50)
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        gc.set_threshold(*old)
    elsewhere = [t for t in _Orphan.finalised_in if t != gui]
    assert not elsewhere, (
        f"{len(elsewhere)} of {len(_Orphan.finalised_in)} QObjects were finalised by the collector "
        "off the GUI thread"
    )
    assert len(_Orphan.finalised_in) == WINDOWS * ORPHANS_PER_WINDOW, "the GUI thread never collected"
