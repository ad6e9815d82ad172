"""Step 2, View: window/level and presets, navigation and measuring tools, crosshair."""

from __future__ import annotations

from PySide6.QtWidgets import (
    QButtonGroup,
    QCheckBox,
    QDoubleSpinBox,
    QFormLayout,
    QLabel,
    QVBoxLayout,
    QWidget,
)

from acetadesk.imaging.slices import WINDOW_PRESETS
from acetadesk.ui.widgets import button, group, note, row


class ViewPanel(QWidget):
    """How the slices look and what the left mouse button does while looking."""

    def __init__(self, controller, slice_views: dict, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.c = controller
        self.views = slice_views
        self.setObjectName("panel_view")
        lay = QVBoxLayout(self)

        box, bl = group("Window / level", "Grey scale of the slices (also: right-drag on a slice)")
        presets = []
        for i, name in enumerate(WINDOW_PRESETS):
            b = button(
                name,
                f"Window {WINDOW_PRESETS[name][0]:g} HU, level {WINDOW_PRESETS[name][1]:g} HU"
                f" (shortcut F{i + 5})",
                name=f"preset_{name.lower().replace(' ', '_')}",
            )
            b.clicked.connect(lambda _=False, n=name: controller.set_preset(n))
            presets.append(b)
        bl.addWidget(row(*presets))
        form = QFormLayout()
        self.window_hu = QDoubleSpinBox(decimals=0, minimum=1, maximum=6000, suffix=" HU", singleStep=50)
        self.level_hu = QDoubleSpinBox(decimals=0, minimum=-1500, maximum=3000, suffix=" HU", singleStep=25)
        self.window_hu.setToolTip("Width of the grey ramp")
        self.level_hu.setToolTip("Centre of the grey ramp")
        for w in (self.window_hu, self.level_hu):
            w.setKeyboardTracking(False)
            w.valueChanged.connect(self._edited)
        form.addRow("Window", self.window_hu)
        form.addRow("Level", self.level_hu)
        bl.addLayout(form)
        lay.addWidget(box)

        box, bl = group("Mouse tool")
        self.tools = QButtonGroup(self)
        self.navigate = button(
            "Crosshair", "Left-click or drag moves the linked crosshair (N)", True, name="tool_navigate"
        )
        self.measure = button(
            "Measure", "Drag a line on a slice to measure a distance in mm (M)", True, name="tool_measure"
        )
        for b, t in ((self.navigate, "navigate"), (self.measure, "measure")):
            self.tools.addButton(b)
            b.clicked.connect(lambda _=False, tool=t: controller.set_tool(tool))
        self.tools.setExclusive(False)
        bl.addWidget(row(self.navigate, self.measure))
        self.measured = QLabel("Distance: –")
        self.measured.setObjectName("measured_label")
        bl.addWidget(self.measured)
        self.crosshair = QCheckBox("Show the crosshair")
        self.crosshair.setChecked(True)
        self.crosshair.toggled.connect(lambda on: controller.set_display(show_crosshair=on))
        bl.addWidget(self.crosshair)
        reset = button("Fit all slices", "Undo zoom and pan in every slice view (double-click a view)")
        reset.clicked.connect(lambda: [v.reset_view() for v in self.views.values()])
        bl.addWidget(reset)
        bl.addWidget(
            note(
                "Wheel: scroll slices (Shift: 5 at a time) · Ctrl+wheel: zoom · "
                "middle-drag: pan · right-drag: window/level."
            )
        )
        lay.addWidget(box)
        lay.addStretch(1)

        controller.displayChanged.connect(self.refresh)
        controller.toolChanged.connect(self.refresh)
        for v in self.views.values():
            v.installEventFilter(self)
        self.refresh()

    def eventFilter(self, obj, event) -> bool:
        from PySide6.QtCore import QEvent

        if event.type() == QEvent.Type.MouseButtonRelease:
            self.show_measurement()
        return False

    def show_measurement(self) -> None:
        """Show the latest measurement of any view."""
        for v in self.views.values():
            if v.measure is not None:
                self.measured.setText(f"Distance: {v.measured_mm():.1f} mm ({v.view})")

    def _edited(self) -> None:
        self.c.set_window(self.window_hu.value(), self.level_hu.value())

    def refresh(self) -> None:
        """Mirror the controller."""
        d = self.c.display
        for w, v in ((self.window_hu, d.window), (self.level_hu, d.level)):
            w.blockSignals(True)
            w.setValue(v)
            w.blockSignals(False)
        self.navigate.setChecked(self.c.tool == "navigate")
        self.measure.setChecked(self.c.tool == "measure")
