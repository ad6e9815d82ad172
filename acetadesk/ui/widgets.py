"""Small widgets the panels share: titled groups, tool buttons, a collapsible box, a HU slider."""

from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSlider,
    QSpinBox,
    QToolButton,
    QVBoxLayout,
    QWidget,
)


def group(title: str, tooltip: str = "") -> tuple[QGroupBox, QVBoxLayout]:
    """A titled group and its layout."""
    box = QGroupBox(title)
    if tooltip:
        box.setToolTip(tooltip)
    layout = QVBoxLayout(box)
    layout.setContentsMargins(8, 6, 8, 6)
    layout.setSpacing(4)
    return box, layout


def button(text: str, tooltip: str = "", checkable: bool = False, name: str = "") -> QPushButton:
    """A push button with a tooltip (and an object name tests can find)."""
    b = QPushButton(text)
    b.setToolTip(tooltip)
    b.setCheckable(checkable)
    if name:
        b.setObjectName(name)
    return b


def row(*widgets: QWidget, stretch: bool = False) -> QWidget:
    """Widgets side by side."""
    w = QWidget()
    lay = QHBoxLayout(w)
    lay.setContentsMargins(0, 0, 0, 0)
    lay.setSpacing(4)
    for x in widgets:
        lay.addWidget(x)
    if stretch:
        lay.addStretch(1)
    return w


def note(text: str) -> QLabel:
    """A wrapped, quiet explanation."""
    lab = QLabel(text)
    lab.setWordWrap(True)
    lab.setStyleSheet("color: #666;")
    return lab


class Collapsible(QWidget):
    """A header that shows or hides its content (the filter's 'Advanced' parameters)."""

    def __init__(
        self, title: str, content: QWidget, expanded: bool = False, parent: QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self.toggle = QToolButton()
        self.toggle.setText(title)
        self.toggle.setCheckable(True)
        self.toggle.setChecked(expanded)
        self.toggle.setObjectName(f"toggle_{title.lower()}")
        self.toggle.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextBesideIcon)
        self.toggle.setArrowType(Qt.ArrowType.DownArrow if expanded else Qt.ArrowType.RightArrow)
        self.toggle.setStyleSheet("QToolButton { border: none; font-weight: bold; }")
        self.toggle.toggled.connect(self.set_expanded)
        self.content = content
        content.setVisible(expanded)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.toggle)
        lay.addWidget(content)

    def set_expanded(self, on: bool) -> None:
        """Show or hide the content."""
        self.toggle.setChecked(on)
        self.toggle.setArrowType(Qt.ArrowType.DownArrow if on else Qt.ArrowType.RightArrow)
        self.content.setVisible(on)


class HuSlider(QWidget):
    """A slider with a spin box for a value in HU, kept in step with each other."""

    valueChanged = Signal(int)

    def __init__(
        self, label: str, lo: int, hi: int, value: int, tooltip: str, parent: QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setRange(lo, hi)
        self.slider.setValue(value)
        self.spin = QSpinBox()
        self.spin.setRange(lo, hi)
        self.spin.setValue(value)
        self.spin.setSuffix(" HU")
        self.spin.setKeyboardTracking(False)
        for w in (self.slider, self.spin):
            w.setToolTip(tooltip)
        self.slider.valueChanged.connect(self._from_slider)
        self.spin.valueChanged.connect(self._from_spin)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        name = QLabel(label)
        name.setMinimumWidth(44)
        lay.addWidget(name)
        lay.addWidget(self.slider, 1)
        lay.addWidget(self.spin)

    def value(self) -> int:
        """The current value."""
        return self.slider.value()

    def set_value(self, v: int) -> None:
        """Set without emitting (mirroring the model)."""
        for w in (self.slider, self.spin):
            w.blockSignals(True)
            w.setValue(int(v))
            w.blockSignals(False)

    def _from_slider(self, v: int) -> None:
        self.spin.blockSignals(True)
        self.spin.setValue(v)
        self.spin.blockSignals(False)
        self.valueChanged.emit(v)

    def _from_spin(self, v: int) -> None:
        self.slider.blockSignals(True)
        self.slider.setValue(v)
        self.slider.blockSignals(False)
        self.valueChanged.emit(v)
