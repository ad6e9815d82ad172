"""Step 3, Segment: threshold with a live preview, islands, scissors, brushes, crop box, side, undo.

The buttons, tooltips and setting widgets come from the tools' own declarations
(`acetadesk.workspace.tools`): the tools laid out here by hand have their familiar boxes, and any
other tool gets a button and generic setting widgets in "More tools", so a new tool needs no code
here. Each tool forwards to the controller, which runs the core's edit off the UI thread as one
undo step. The threshold sliders only move the preview on the shown slices; "Apply" thresholds the CT.
"""

from __future__ import annotations

from PySide6.QtWidgets import (
    QCheckBox,
    QDoubleSpinBox,
    QGridLayout,
    QLabel,
    QListWidget,
    QPushButton,
    QRadioButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from acetadesk.segmentation.threshold import BONE_LOWER_HU, BONE_UPPER_HU
from acetadesk.ui.widgets import HuSlider, button, group, note, row
from acetadesk.workspace.tools import TOOLS, Gesture, Setting, Tool

LAID_OUT = frozenset(
    {
        "threshold",
        "separate",
        "take_back",
        "keep_island",
        "remove_island",
        "small_islands",
        "largest",
        "scissors",
        "paint",
        "erase",
        "crop",
        "side",
        "fragment_seed",
    }
)
"""The tools this panel places in boxes of their own; every other tool goes to "More tools"."""


class SegmentPanel(QWidget):
    """Separate one hemipelvis from everything else."""

    def __init__(self, controller, start_3d_scissors, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.c = controller
        self.setObjectName("panel_segment")
        lay = QVBoxLayout(self)
        lay.setSpacing(6)
        self.tool_buttons: dict[str, QPushButton] = {}

        box, bl = group("Threshold", "The paper: lower cut-off 200-350 HU, per patient bone density")
        self.lower_hu = HuSlider(
            "Lower",
            -1024,
            3071,
            int(BONE_LOWER_HU),
            "Voxels from this value up are bone (200-350 HU in the paper)",
        )
        self.upper_hu = HuSlider("Upper", -1024, 3071, int(BONE_UPPER_HU), "Voxels above this are left out")
        self.lower_hu.setObjectName("threshold_lower")
        self.upper_hu.setObjectName("threshold_upper")
        self.lower_hu.valueChanged.connect(self._threshold_moved)
        self.upper_hu.valueChanged.connect(self._threshold_moved)
        bl.addWidget(self.lower_hu)
        bl.addWidget(self.upper_hu)
        self.preview = QCheckBox("Preview on the slices (yellow)")
        self.preview.setObjectName("threshold_preview")
        self.preview.setToolTip("Shows the threshold on the slices as you move the sliders")
        self.preview.toggled.connect(lambda on: controller.set_display(preview=on))
        self.apply = button(
            "Apply threshold",
            "Threshold the whole CT into the segmentation (one undo step)",
            name="button_apply_threshold",
        )
        self.apply.clicked.connect(self._apply_threshold)
        bl.addWidget(row(self.preview, self.apply))
        lay.addWidget(box)

        box, bl = group(
            "Separate (one click)",
            "Keep one hemipelvis with all its fragments; the femoral head, sacrum and other side go",
        )
        self.side_right = QRadioButton("Patient's right")
        self.side_left = QRadioButton("Patient's left")
        self.side_right.setObjectName("separate_side_right")
        self.side_left.setObjectName("separate_side_left")
        self.side_right.setChecked(True)
        self.side_right.toggled.connect(self._side_chosen)
        bl.addWidget(row(self.side_right, self.side_left, stretch=True))
        self.separate = button(
            "Separate the right hemipelvis",
            "Keep this hemipelvis; the removed parts show faint in 3D and can be taken back (one undo step)",
            name="button_separate",
        )
        self.separate.clicked.connect(self._separate)
        bl.addWidget(self.separate)
        self.parts_box = QWidget()
        self.parts_box.setObjectName("separation_parts")
        self.parts_layout = QVBoxLayout(self.parts_box)
        self.parts_layout.setContentsMargins(0, 0, 0, 0)
        self.parts_layout.setSpacing(2)
        self.part_rows: dict[str, tuple[QLabel, QPushButton]] = {}
        bl.addWidget(self.parts_box)
        lay.addWidget(box)

        box, bl = group("Pieces (islands)", "Pieces touching only at an edge or corner stay apart")
        bl.addWidget(row(self._tool("keep_island"), self._tool("remove_island")))
        self.min_mm3 = _spin_widget(TOOLS["small_islands"].settings["min_mm3"])
        small = self._apply_button("small_islands", "button_remove_small")
        small.clicked.connect(self._remove_small)
        largest = self._apply_button("largest", "button_keep_largest")
        largest.clicked.connect(self._keep_largest)
        bl.addWidget(row(QLabel("Size"), self.min_mm3, small))
        bl.addWidget(largest)
        lay.addWidget(box)

        box, bl = group("Scissors", "Cuts through the whole volume along the view direction")
        cut3d = button(
            "Draw in 3D",
            "Draw a closed outline in the 3D view: cut along the line of sight",
            name="button_scissors_3d",
        )
        cut3d.clicked.connect(start_3d_scissors)
        bl.addWidget(row(self._tool("scissors"), cut3d))
        self.erase_inside = QRadioButton("Erase inside")
        self.keep_inside = QRadioButton("Keep inside")
        self.erase_inside.setChecked(True)
        self.erase_inside.toggled.connect(self._parameters_edited)
        bl.addWidget(row(self.erase_inside, self.keep_inside, stretch=True))
        lay.addWidget(box)

        box, bl = group("Brush")
        self.radius = _spin_widget(TOOLS["paint"].settings["radius_mm"])
        self.radius.valueChanged.connect(self._parameters_edited)
        bl.addWidget(row(self._tool("paint"), self._tool("erase"), QLabel("Radius"), self.radius))
        lay.addWidget(box)

        box, bl = group("Crop box", "Keep only what lies inside an axis-aligned box (patient mm)")
        grid = QGridLayout()
        self.box_spins = []
        for r, axis in enumerate(("x (R→L)", "y (A→P)", "z (I→S)")):
            grid.addWidget(QLabel(axis), r, 0)
            for c in range(2):
                s = QDoubleSpinBox(decimals=1, minimum=-2000, maximum=2000, suffix=" mm")
                s.setKeyboardTracking(False)
                s.valueChanged.connect(self._box_edited)
                grid.addWidget(s, r, c + 1)
                self.box_spins.append(s)
        bl.addLayout(grid)
        reset = button("Whole CT", "Reset the box to the whole CT")
        reset.clicked.connect(self._reset_box)
        crop = button("Apply crop", "Clear everything outside the box", name="button_apply_crop")
        crop.clicked.connect(self._crop)
        bl.addWidget(row(self._tool("crop"), reset, crop))
        lay.addWidget(box)

        box, bl = group("Side", "Keep one hemipelvis: cut at the mid-sagittal plane")
        self.at_cursor = QCheckBox("Cut at the crosshair")
        self.at_cursor.setToolTip("Cut at the crosshair's x; otherwise at the estimated mid-sagittal plane")
        left = button(
            "Keep patient's left",
            "Keep the half on the patient's left (right of the axial view)",
            name="button_keep_left",
        )
        right = button(
            "Keep patient's right", "Keep the half on the patient's right", name="button_keep_right"
        )
        left.clicked.connect(self._keep_left)
        right.clicked.connect(self._keep_right)
        bl.addWidget(row(right, left))
        bl.addWidget(self.at_cursor)
        self.at_cursor.toggled.connect(self._parameters_edited)
        self.min_mm3.valueChanged.connect(self._parameters_edited)
        lay.addWidget(box)

        from acetadesk.ui.panels.fragments_section import FragmentsSection

        self.fragments = FragmentsSection(controller, self._tool("fragment_seed"))
        lay.addWidget(self.fragments.box)

        box, bl = group("History")
        self.undo = button("Undo", "Undo the last edit (Ctrl+Z)", name="button_undo")
        self.redo = button("Redo", "Redo (Ctrl+Y)", name="button_redo")
        self.undo.clicked.connect(controller.undo)
        self.redo.clicked.connect(controller.redo)
        bl.addWidget(row(self.undo, self.redo))
        self.history = QListWidget()
        self.history.setObjectName("history_list")
        self.history.setMaximumHeight(110)
        bl.addWidget(self.history)
        self.count = QLabel("Segmentation: empty")
        self.count.setObjectName("segmentation_count")
        bl.addWidget(self.count)
        bl.addWidget(
            note(
                "The paper keeps one hemipelvis: threshold, then separate it from the femoral "
                "head, the sacrum, the other side and artefacts."
            )
        )
        lay.addWidget(box)
        self.generic: dict[
            str, dict[str, QCheckBox | QSpinBox | QDoubleSpinBox]
        ] = {}  # tool -> setting -> widget
        more = [t for name, t in TOOLS.items() if name not in LAID_OUT]
        if more:
            box, bl = group("More tools")
            for t in more:
                bl.addWidget(self._generic_tool(t))
            lay.addWidget(box)
        lay.addStretch(1)

        controller.maskChanged.connect(self.refresh)
        controller.volumeChanged.connect(self.refresh)
        controller.volumeChanged.connect(self.refresh_box)  # the whole CT until a box is drawn
        controller.displayChanged.connect(self.refresh_box)
        controller.toolChanged.connect(self.refresh_tools)
        controller.busyChanged.connect(self.refresh)
        controller.caseChanged.connect(self.mirror_threshold)
        controller.caseChanged.connect(self.refresh_parameters)
        controller.volumeChanged.connect(self.refresh_parameters)
        controller.partsChanged.connect(self.refresh_parts)

    # --- the tools' settings live in the workspace; these widgets mirror them ---------------------
    def _parameters_edited(self, *_args) -> None:
        c = self.c
        c.set_tool_parameters("brush", radius_mm=float(self.radius.value()))
        c.set_tool_parameters("scissors", erase_inside=self.erase_inside.isChecked())
        c.set_tool_parameters("small_islands", min_mm3=float(self.min_mm3.value()))
        c.set_tool_parameters("side", at_cursor=self.at_cursor.isChecked())

    # --- a tool laid out by its declaration alone ----------------------------------------------------
    def _generic_tool(self, t: Tool) -> QWidget:
        widgets = {name: _setting_widget(s) for name, s in t.settings.items()}
        self.generic[t.name] = widgets
        parts: list[QWidget] = []
        for name, w in widgets.items():
            s = t.settings[name]
            if not isinstance(w, QCheckBox):
                parts.append(QLabel(s.label))
            parts.append(w)
            signal = w.toggled if isinstance(w, QCheckBox) else w.valueChanged
            signal.connect(lambda *_a, tool=t: self._generic_edited(tool))
        if t.gesture is Gesture.BUTTON:
            b = self._apply_button(t.name, f"button_{t.name}")
            b.clicked.connect(lambda _on=False, name=t.name: self.c.edit(name))
        else:
            b = self._tool(t.name)
        return row(b, *parts, stretch=True)

    def _generic_edited(self, t: Tool) -> None:
        values = {name: _widget_value(w) for name, w in self.generic[t.name].items()}
        if values:
            self.c.set_tool_parameters(t.key, **values)

    def _chosen_side(self) -> str:
        return "left" if self.side_left.isChecked() else "right"

    def _side_chosen(self, *_args) -> None:
        self._show_side()
        self.c.set_tool_parameters("separate", side=self._chosen_side())  # saved with the case

    def _show_side(self) -> None:
        self.separate.setText(f"Separate the {self._chosen_side()} hemipelvis")

    def _separate(self) -> None:
        self.c.separate(self._chosen_side())  # the choice is saved with the case

    def refresh_parts(self) -> None:
        """The separation's removed parts, each with its volume and "Take back" (or taken back)."""
        while self.parts_layout.count():
            item = self.parts_layout.takeAt(0)
            old = item.widget() if item is not None else None
            if old is not None:
                old.deleteLater()
        self.part_rows = {}
        for part, taken in self.c.ws.removed_parts():
            text = QLabel(f"{part.describe()} {'taken back' if taken else 'removed'}")
            text.setObjectName(f"separated_{part.label}")
            back = button("Take back", f"Add the {part.name} back to the segmentation (one undo step)")
            back.setObjectName(f"take_back_{part.label}")
            back.setProperty("taken", taken)
            back.setEnabled(not taken and not self.c.working)
            back.clicked.connect(lambda _on=False, name=part.name: self.c.take_back(name))
            self.parts_layout.addWidget(row(text, back, stretch=True))
            self.part_rows[part.name] = (text, back)

    def refresh_parameters(self) -> None:
        """Show the tools' settings of the open case (a reopened case brings its own)."""
        side = self.c.ws.separation_side()
        for radio, on in ((self.side_right, side == "right"), (self.side_left, side == "left")):
            radio.blockSignals(True)
            radio.setChecked(on)
            radio.blockSignals(False)
        self._show_side()
        p = self.c.tool_parameters
        for widget, value in (
            (self.radius, p["brush"]["radius_mm"]),
            (self.min_mm3, p["small_islands"]["min_mm3"]),
        ):
            widget.blockSignals(True)
            _set_widget_value(widget, float(value))
            widget.blockSignals(False)
        for name, widgets in self.generic.items():
            saved = p.get(TOOLS[name].key, {})
            for setting, w in widgets.items():
                if setting in saved:
                    w.blockSignals(True)
                    _set_widget_value(w, saved[setting])
                    w.blockSignals(False)
        for toggle, on in (
            (self.erase_inside, bool(p["scissors"]["erase_inside"])),
            (self.keep_inside, not p["scissors"]["erase_inside"]),
            (self.at_cursor, bool(p["side"]["at_cursor"])),
        ):
            toggle.blockSignals(True)
            toggle.setChecked(on)
            toggle.blockSignals(False)

    def _apply_threshold(self) -> None:
        self.c.edit("threshold", lower_hu=float(self.lower_hu.value()), upper_hu=float(self.upper_hu.value()))

    def _remove_small(self) -> None:
        self.c.edit("small_islands", min_mm3=float(self.min_mm3.value()))

    def _keep_largest(self) -> None:
        self.c.edit("largest", count=1)

    def _crop(self) -> None:
        self.c.edit("crop")

    def _keep_left(self) -> None:
        self.c.edit("side", side="left", at_cursor=self.at_cursor.isChecked())

    def _keep_right(self) -> None:
        self.c.edit("side", side="right", at_cursor=self.at_cursor.isChecked())

    def _tool(self, tool: str) -> QPushButton:
        """The checkable button that makes a gesture tool the mouse tool."""
        t = TOOLS[tool]
        b = button(t.button or t.title, t.tooltip, checkable=True, name=f"tool_{tool}")
        b.clicked.connect(lambda on, name=tool: self.c.set_tool(name if on else "navigate"))
        self.tool_buttons[tool] = b
        return b

    def _apply_button(self, tool: str, name: str) -> QPushButton:
        """The button that applies a tool with its settings."""
        t = TOOLS[tool]
        return button(t.button or t.title, t.tooltip, name=name)

    def _threshold_moved(self, _v: int) -> None:
        lo, hi = self.lower_hu.value(), self.upper_hu.value()
        if not self.preview.isChecked():
            self.preview.setChecked(True)  # moving a slider means: show me
        self.c.set_threshold(lo, hi)

    def mirror_threshold(self) -> None:
        d = self.c.display
        self.lower_hu.set_value(int(d.lower_hu))
        self.upper_hu.set_value(int(d.upper_hu))

    def _box_edited(self) -> None:
        self.c.set_crop_box([s.value() for s in self.box_spins])

    def _reset_box(self) -> None:
        if self.c.volume is not None:
            self.c.set_crop_box(self.c.volume.physical_bounds())

    def refresh_box(self) -> None:
        """Mirror the crop box and the preview flag."""
        box = self.c.crop_box
        if box is not None:
            for s, v in zip(self.box_spins, box, strict=True):
                s.blockSignals(True)
                s.setValue(v)
                s.blockSignals(False)
        self.preview.blockSignals(True)
        self.preview.setChecked(self.c.display.preview)
        self.preview.blockSignals(False)

    def refresh_tools(self, tool: str) -> None:
        """Check the active tool's button only."""
        for t, b in self.tool_buttons.items():
            b.setChecked(t == tool)

    def refresh(self, *_args) -> None:
        """Mirror the label map: history, undo/redo state, size."""
        lm = self.c.labelmap
        busy = self.c.working
        self.undo.setEnabled(bool(lm and lm.can_undo) and not busy)
        self.redo.setEnabled(bool(lm and lm.can_redo) and not busy)
        self.apply.setEnabled(lm is not None and not busy)
        self.separate.setEnabled(bool(lm and lm.voxel_count) and not busy)
        for _text, back in self.part_rows.values():
            back.setEnabled(not busy and back.property("taken") is not True)
        if lm is None:
            return
        self.history.clear()
        self.history.addItems(lm.history())
        self.history.scrollToBottom()
        n = lm.voxel_count
        self.count.setText(
            f"Segmentation: {n:,} voxels, {lm.volume_mm3 / 1000:.1f} cm³" if n else "Segmentation: empty"
        )
        self.mirror_threshold()


def _setting_widget(s: Setting) -> QCheckBox | QSpinBox | QDoubleSpinBox:
    """A widget for one tool setting: a check box, a whole-number or a decimal spin box."""
    if isinstance(s.default, bool):
        box = QCheckBox(s.label)
        box.setChecked(s.default)
        box.setToolTip(s.tip)
        return box
    return _spin_widget(s)


def _spin_widget(s: Setting) -> QSpinBox | QDoubleSpinBox:
    """A whole-number or a decimal spin box for one numeric tool setting."""
    spin: QSpinBox | QDoubleSpinBox
    if isinstance(s.default, int):
        spin = QSpinBox()
        spin.setRange(int(s.minimum if s.minimum is not None else 0), int(s.maximum or 1_000_000))
    else:
        spin = QDoubleSpinBox(decimals=s.decimals)
        spin.setRange(float(s.minimum if s.minimum is not None else -1e9), float(s.maximum or 1e9))
    spin.setValue(s.default if s.default is not None else 0)
    spin.setSuffix(s.suffix)
    spin.setToolTip(s.tip)
    return spin


def _widget_value(w: QWidget):
    if isinstance(w, QCheckBox):
        return w.isChecked()
    if isinstance(w, QSpinBox):
        return int(w.value())
    assert isinstance(w, QDoubleSpinBox)
    return float(w.value())


def _set_widget_value(w: QWidget, value: float) -> None:
    if isinstance(w, QCheckBox):
        w.setChecked(bool(value))
    elif isinstance(w, QSpinBox):
        w.setValue(int(value))  # a saved setting may come back from JSON as a float
    elif isinstance(w, QDoubleSpinBox):
        w.setValue(float(value))
