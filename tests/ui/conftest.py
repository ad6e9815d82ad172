"""Fixtures of the GUI tests: a small phantom CT, the real window under Xvfb, waits and screenshots.

The window is closed (and its 3D plotter with it) in teardown: a leaked plotter crashes the next
test. Every test here carries a timeout with pytest-timeout's "thread" method: a GUI thread blocked
in a C mutex (a deadlock) cannot be interrupted by the default "signal" method, the thread method
dumps every thread's stack and ends the process, so that a hang is a failure with its stacks
instead of a stalled CI run. The core tests elsewhere keep the configured method.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
SCREENSHOTS = "screenshots"
PHANTOM_SPACING_MM = (1.5, 1.5, 1.5)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every test under tests/ui times out with the "thread" method (its own timeout is kept)."""
    for item in items:
        if HERE not in item.path.parents:
            continue  # the hook sees the whole session's items
        marker = item.get_closest_marker("timeout")
        timeout = None
        if marker is not None:
            timeout = marker.kwargs.get("timeout", marker.args[0] if marker.args else None)
        if timeout is None:
            timeout = float(config.getini("timeout") or 0)
        item.add_marker(pytest.mark.timeout(timeout, method="thread"), append=False)


@pytest.fixture(scope="package", autouse=True)
def _normal_collector_after_gui_tests():
    """The window's GUI-thread collector stops after these tests: the core tests get Python's own."""
    yield
    from acetadesk.ui import gc_guard

    gc_guard.uninstall()


@pytest.fixture(scope="session")
def phantom_dicom(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The project's synthetic fractured hemipelvis as a DICOM series, at 1.5 mm to keep tests fast."""
    from acetadesk.sample.phantom import PhantomSpec, write_phantom_case

    folder = tmp_path_factory.mktemp("phantom_dicom")
    return write_phantom_case(folder, PhantomSpec(spacing=PHANTOM_SPACING_MM))


@pytest.fixture(scope="session")
def screenshot_dir(artifacts_dir: Path) -> Path:
    """tests/_artifacts/screenshots (the README's pictures come from here)."""
    folder = artifacts_dir / SCREENSHOTS
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def fast_filter_parameters():
    """Coarser than the paper (1.5 mm instead of 0.5 mm remesh): seconds instead of minutes."""
    from acetadesk.surface.pipeline import FilterParameters

    return FilterParameters(
        resolution_mm=1.5,
        gap_mm=1.5,
        working_resolution_mm=2.0,
        envelope_resolution_mm=4.0,
        shell_voxel_mm=0.75,
        iterations_before=2,
        iterations_after=4,
    )


class WindowDriver:
    """The real main window and helpers to wait for it and photograph it."""

    def __init__(self, qtbot, window, screenshot_dir: Path) -> None:
        self.qtbot = qtbot
        self.w = window
        self.c = window.c
        self.shots = screenshot_dir
        self.answers: list[bool] = []
        self.questions: list[str] = []
        window.confirm = self._confirm  # yes/no questions come from the test, never a blocking dialog

    def _confirm(self, title: str, question: str) -> bool:
        self.questions.append(f"{title}: {question}")
        return self.answers.pop(0) if self.answers else False

    def wait(self, condition: Callable[[], bool], timeout_s: float = 60.0, what: str = "") -> None:
        """Process events until `condition()` holds (fails with the window's messages otherwise)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.qtbot.wait(20)
            if condition():
                return
        raise AssertionError(f"timed out waiting for {what or condition}; messages: {self.w.messages}")

    def settle(self) -> None:
        """Process events until every 0 ms timer queued so far has fired (the views hand clicks on
        with one): a check after this sees what a click did, without a fixed wait."""
        from PySide6.QtCore import QTimer

        fired: list[int] = []
        QTimer.singleShot(0, lambda: fired.append(1))
        self.qtbot.waitUntil(lambda: bool(fired), timeout=5000)

    def idle(self, timeout_s: float = 120.0) -> None:
        """Wait until no job of the session or the printing runs."""
        self.wait(
            lambda: not self.c.busy and not self.c.previews.busy and not self.w.printing.busy,
            timeout_s,
            "the window to be idle",
        )

    def wait_3d(self, timeout_s: float = 30.0) -> None:
        """Wait until the 3D segmentation preview shows the current label map."""
        lm = self.c.labelmap
        self.wait(
            lambda: (
                not self.c.busy
                and lm is not None
                and self.c.ws.surface_revision == lm.revision
                and not self.c.previews.busy
            ),
            timeout_s,
            "the 3D preview to catch up",
        )

    def shot(self, name: str) -> Path:
        """Save what the screen shows of the window (3D view included) as NAME.png."""
        from PySide6.QtWidgets import QApplication

        self.w.raise_()
        self.qtbot.wait(150)
        self.w.view3d.plotter.render()
        self.qtbot.wait(100)
        image = QApplication.primaryScreen().grabWindow(self.w.winId())
        path = self.shots / f"{name}.png"
        assert image.save(str(path)), f"could not save {path}"
        return path

    def errors(self) -> list[tuple[str, str]]:
        """Messages the window showed."""
        return list(self.w.messages)


def open_window(qtbot, screenshot_dir: Path) -> WindowDriver:
    """A new main window, shown at a fixed size and active (keyboard shortcuts need that)."""
    if not os.environ.get("DISPLAY"):
        pytest.skip("the GUI tests need an X server (pytest-xvfb starts one)")
    from acetadesk.ui.app import make_app
    from acetadesk.ui.main_window import MainWindow

    make_app()
    w = MainWindow()
    w.resize(1560, 960)
    w.move(0, 0)
    w.show()
    qtbot.waitExposed(w)
    w.activateWindow()
    qtbot.waitUntil(lambda: w.isActiveWindow(), timeout=3000)
    return WindowDriver(qtbot, w, screenshot_dir)


def close_window(driver: WindowDriver) -> None:
    """Close a window for good: its jobs, its printer connection and its 3D plotter (once)."""
    if getattr(driver, "closed", False):
        return
    driver.closed = True
    w = driver.w
    w._closing_ok = True
    if w.isVisible():
        w.close()
    w.printing.shutdown()
    w.view3d.close_plotter()
    driver.qtbot.wait(50)
    w.deleteLater()
    driver.qtbot.wait(50)


@pytest.fixture
def window(qtbot, screenshot_dir):
    """The main window; closed with its plotter afterwards."""
    driver = open_window(qtbot, screenshot_dir)
    yield driver
    close_window(driver)


@pytest.fixture
def loaded(window, phantom_dicom):
    """The main window with the phantom loaded and thresholded at the sample's 250 HU."""
    from acetadesk.sample.phantom import SAMPLE_LOWER_HU
    from acetadesk.segmentation.threshold import BONE_UPPER_HU

    c = window.c
    c.open_path(phantom_dicom)
    window.wait(lambda: c.volume is not None and not c.busy, 60, "the CT to load")
    c.edit("threshold", lower_hu=SAMPLE_LOWER_HU, upper_hu=BONE_UPPER_HU)
    window.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 30, "the threshold")
    return window
