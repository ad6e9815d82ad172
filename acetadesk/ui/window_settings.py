"""The main window's remembered state: geometry, splitters, display, thresholds, printer, recent cases.

Each function takes the `MainWindow` typed as the `WindowParts` it uses (main_window imports this
module, and an import back would be a cycle).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QDateTime, Qt
from PySide6.QtWidgets import QSplitter

from acetadesk.ui.print_controller import default_target
from acetadesk.ui.settings import first_window_size
from acetadesk.ui.window_parts import WindowParts


def _splitters(w: WindowParts) -> tuple[tuple[str, QSplitter], ...]:
    return (
        ("window/main", w.main_split),
        ("window/grid", w.grid),
        ("window/top", w.view_rows[0]),
        ("window/bottom", w.view_rows[1]),
    )


def restore_settings(w: WindowParts) -> None:
    """The layout, display, thresholds and printer choices of the last session."""
    s = w.settings
    geo = s.get_bytes("window/geometry")
    if geo is None or not w.restoreGeometry(geo):
        first_geometry(w)
    for key, split in _splitters(w):
        state = s.get_bytes(key)
        if state is not None:
            split.restoreState(state)
    d = w.c.display
    d.window = s.get("display/window", d.window)
    d.level = s.get("display/level", d.level)
    d.lower_hu = s.get("threshold/lower_hu", d.lower_hu)
    d.upper_hu = s.get("threshold/upper_hu", d.upper_hu)
    w.panels["segment"].mirror_threshold()
    w.panels["view"].refresh()
    port = s.get("printer/port", "")
    if port:
        w.panels["print"].port.setEditText(port)
    hh, mm = s.get("printer/target_hour", 7), s.get("printer/target_minute", 30)

    w.printing.target_time = default_target(hour=hh, minute=mm)
    w.panels["print"].target.setDateTime(QDateTime(w.printing.target_time))
    flavor = w.panels["print"].flavor
    flavor.setCurrentIndex(max(0, flavor.findData(s.get("printer/flavor", "marlin"))))
    w.panels["load"].set_recent(s.recent())
    fill_recent_menu(w)


def first_geometry(w: WindowParts) -> None:
    """The first start: maximised on a laptop-sized screen, else most of it, centred."""
    area = w.screen().availableGeometry()
    size = first_window_size(area.width(), area.height())
    if size is None:  # un-maximised, it still fits the screen
        width, height = min(w.width(), area.width() * 9 // 10), min(w.height(), area.height() * 9 // 10)
        w.resize(width, height)
        w.setWindowState(w.windowState() | Qt.WindowState.WindowMaximized)
        return
    w.resize(*size)
    w.move(area.center() - w.rect().center())


def save_settings(w: WindowParts) -> None:
    """Window layout, display, thresholds, printer choices."""
    s = w.settings
    s.qs.setValue("window/geometry", w.saveGeometry())
    for key, split in _splitters(w):
        s.qs.setValue(key, split.saveState())
    d = w.c.display
    s.set("display/window", d.window)
    s.set("display/level", d.level)
    s.set("threshold/lower_hu", d.lower_hu)
    s.set("threshold/upper_hu", d.upper_hu)
    s.set("printer/port", w.panels["print"].port.currentText())
    s.set("printer/flavor", w.panels["print"].flavor.currentData())
    t = w.printing.target_time
    s.set("printer/target_hour", t.hour)
    s.set("printer/target_minute", t.minute)
    s.sync()


def fill_recent_menu(w: WindowParts) -> None:
    """File > Recent from the settings' list."""
    w.recent_menu.clear()
    for path in w.settings.recent():
        act = w.recent_menu.addAction(Path(path).name)
        act.setToolTip(path)
        act.triggered.connect(lambda _=False, p=path: w.c.open_path(p))
    w.recent_menu.setEnabled(bool(w.settings.recent()))


def add_recent(w: WindowParts, path: str) -> None:
    """`path` first in the recent list, the menu and the Load step's list."""
    items = w.settings.add_recent(path)
    w.panels["load"].set_recent(items)
    fill_recent_menu(w)
