"""A status line of fixed height: its text wraps into a set number of lines and is cut with "…"
beyond them (the whole text in its tooltip), so that the buttons below it never move as it grows."""

from __future__ import annotations

from PySide6.QtCore import QRect, Qt
from PySide6.QtWidgets import QLabel, QSizePolicy, QWidget


class StatusLabel(QLabel):
    """A wrapped label `lines` lines high whatever its text (see the module's description)."""

    def __init__(self, lines: int = 2, name: str = "", parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.lines = lines
        self._full = ""
        if name:
            self.setObjectName(name)
        self.setWordWrap(True)
        self.setAlignment(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop)
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Fixed)
        self._fix_height()

    @property
    def full_text(self) -> str:
        """The whole text (what is shown may be cut)."""
        return self._full

    def setText(self, text: str) -> None:
        self._full = text
        self.setToolTip(text or "")
        self._show()

    def changeEvent(self, e) -> None:
        super().changeEvent(e)
        if e.type() in (e.Type.FontChange, e.Type.StyleChange):
            self._fix_height()
            self._show()

    def resizeEvent(self, e) -> None:
        super().resizeEvent(e)
        self._show()

    def _fix_height(self) -> None:
        m = self.contentsMargins()
        self.setFixedHeight(self.fontMetrics().lineSpacing() * self.lines + m.top() + m.bottom() + 2)

    def _fits(self, text: str, width: int) -> bool:
        flags = int(Qt.TextFlag.TextWordWrap)
        fm = self.fontMetrics()
        rect = fm.boundingRect(QRect(0, 0, width, 100000), flags, text)
        return rect.height() < (self.lines + 0.5) * fm.lineSpacing()  # whole lines, whatever leading

    def _show(self) -> None:
        self.ensurePolished()  # a style sheet's font counts
        self._fix_height()
        text = self._full
        width = max(20, self.contentsRect().width())
        if text and not self._fits(text, width):
            words = text.split(" ")
            low, high = 0, len(words)  # the most words that fit with "…"
            while low < high:
                mid = (low + high + 1) // 2
                if self._fits(" ".join(words[:mid]) + " …", width):
                    low = mid
                else:
                    high = mid - 1
            text = " ".join(words[:low]) + " …"
        super().setText(text)
