"""`acetadesk monitor`: the print-room view as a window of its own (for the print-room computer)."""

from __future__ import annotations

from PySide6.QtWidgets import QMainWindow, QMessageBox

from acetadesk.ui.panels.printroom_panel import PrintRoomPanel
from acetadesk.ui.print_controller import PrintController


class MonitorWindow(QMainWindow):
    """Every job of the record, the running job, and the printer's controls."""

    def __init__(self, printing: PrintController | None = None) -> None:
        super().__init__()
        self.setObjectName("monitor_window")
        self.own = printing is None  # a monitor of its own connects to the printer itself
        self.printing = printing or PrintController(None, self)
        self.setWindowTitle("AcetaDesk print room")
        self.panel = PrintRoomPanel(self.printing, with_connect=self.own)
        self.setCentralWidget(self.panel)
        self.resize(1100, 760)
        self.printing.failed.connect(lambda title, msg, _d: self._warn(title, msg))
        self.printing.status.connect(lambda text: self.statusBar().showMessage(text, 8000))

    def _warn(self, title: str, message: str) -> None:
        box = QMessageBox(QMessageBox.Icon.Warning, title, message, QMessageBox.StandardButton.Ok, self)
        box.open()

    def confirm(self, title: str, question: str) -> bool:
        """Ask a yes/no question (tests replace this)."""
        return QMessageBox.question(self, title, question) == QMessageBox.StandardButton.Yes

    def closeEvent(self, e) -> None:
        if self.own and self.printing.printing:
            if not self.confirm(
                "A print is running",
                "This window sends the running print. Closing cancels "
                "it (heaters off, head parked).\n\nClose and cancel the print?",
            ):
                e.ignore()
                return
            self.printing.cancel_and_wait()
        if self.own:
            self.printing.shutdown()
        super().closeEvent(e)
