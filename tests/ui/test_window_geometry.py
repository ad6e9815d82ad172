"""The window's size on a first start and its layout remembered between sessions."""

from __future__ import annotations

import pytest
from PySide6.QtCore import Qt

from acetadesk.ui.settings import FIRST_SIZE_FRACTION, MAXIMISE_BELOW_PX, first_window_size

from .conftest import WindowDriver, close_window, open_window


@pytest.mark.parametrize(
    ("screen", "maximised"),
    [((1366, 728), True), ((1600, 1000), True), ((1920, 1040), True), ((2560, 1400), False)],
)
def test_first_start_is_maximised_on_small_screens(screen, maximised):
    size = first_window_size(*screen)
    assert (size is None) == maximised
    if not maximised:
        assert size == (round(screen[0] * FIRST_SIZE_FRACTION), round(screen[1] * FIRST_SIZE_FRACTION))
        assert size[0] >= MAXIMISE_BELOW_PX[0] * FIRST_SIZE_FRACTION


@pytest.mark.gui
@pytest.mark.timeout(90)
def test_geometry_and_splitters_are_remembered(qtbot, screenshot_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("ACETADESK_HOME", str(tmp_path / "fresh"))  # no settings yet: a first start
    first = open_window(qtbot, screenshot_dir)
    try:
        w = first.w
        assert w.isMaximized()  # pytest-xvfb's screen is 1600 x 1000
        top = w.view_rows[0]
        assert top.widget(1) is w.view3d
        axial, view3d = top.sizes()
        assert view3d > 1.4 * axial  # the 3D view is the larger pane, not a quarter of the grid
        assert w.view3d.width() > 0.35 * w.width() and w.view3d.height() > 0.5 * w.grid.height()
        w.setWindowState(Qt.WindowState.WindowNoState)
        w.resize(1210, 810)
        qtbot.waitUntil(lambda: w.width() == 1210, timeout=3000)
        top.setSizes([500, 500])
        dragged = top.sizes()
    finally:
        close_window(first)
    from acetadesk.ui.main_window import MainWindow

    second = WindowDriver(qtbot, MainWindow(), screenshot_dir)  # not resized by the fixture
    try:
        w = second.w
        assert not w.isMaximized() and w.size().toTuple() == (1210, 810)
        w.show()
        qtbot.waitExposed(w)
        assert w.size().toTuple() == (1210, 810)
        assert abs(w.view_rows[0].sizes()[0] - dragged[0]) <= 2
    finally:
        close_window(second)
