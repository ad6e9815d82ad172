"""The "Received" tab: the series pushed to us (and those retrieved), Open, Delete, the listener.

"Delete this patient's images" is for when the case is done. Patients are shown on screen only.
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from acetadesk.base.errors import PacsError
from acetadesk.pacs.cache import CachedSeries, delete_patient, list_series
from acetadesk.ui.pacs.service import PacsService
from acetadesk.ui.widgets import button, row

COLUMNS = ("Received", "Patient", "Patient ID", "Study date", "Modality", "Images", "Description", "State")


def line(first: QWidget, *rest: QWidget) -> QWidget:
    """Widgets side by side, the first one taking the free width (a message before its buttons)."""
    w = QWidget()
    lay = QHBoxLayout(w)
    lay.setContentsMargins(0, 0, 0, 0)
    lay.addWidget(first, 1)
    for x in rest:
        lay.addWidget(x)
    return w


def _date(value: str) -> str:
    return f"{value[:4]}-{value[4:6]}-{value[6:]}" if len(value) == 8 and value.isdigit() else value


class ReceivedTab(QWidget):
    """What is in the received-images folder."""

    openRequested = Signal(str)  # a series folder

    def __init__(
        self, service: PacsService, confirm: Callable[[str, str], bool], parent: QWidget | None = None
    ):
        super().__init__(parent)
        self.service = service
        self.confirm = confirm
        self.series: list[CachedSeries] = []
        lay = QVBoxLayout(self)
        self.listener_state = QLabel("")
        self.listener_state.setObjectName("pacs_listener_state")
        self.listener_state.setWordWrap(True)
        self.listen = button(
            "Start listening", "Receive what the allowed scanners and PACS send", name="button_pacs_listen"
        )
        self.listen.clicked.connect(self._toggle)
        lay.addWidget(line(self.listener_state, self.listen))
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setObjectName("pacs_received_table")
        self.table.setHorizontalHeaderLabels(COLUMNS)
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        header = self.table.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(6, QHeaderView.ResizeMode.Stretch)
        self.table.doubleClicked.connect(self._open)
        self.table.itemSelectionChanged.connect(self._selection)
        lay.addWidget(self.table, 1)
        self.open = button(
            "Open", "Open the selected series as the case's CT", name="button_pacs_open_received"
        )
        self.delete = button(
            "Delete this patient's images",
            "When the case is done: remove every received series of the selected patient",
            name="button_pacs_delete_patient",
        )
        self.open.clicked.connect(self._open)
        self.delete.clicked.connect(self._delete)
        self.message = QLabel("")
        self.message.setObjectName("pacs_received_message")
        self.message.setWordWrap(True)
        lay.addWidget(row(self.open, self.delete, stretch=True))
        lay.addWidget(self.message)
        service.listenerChanged.connect(self._listener_changed)
        service.seriesReceived.connect(self._series_received)
        self._listener_changed()
        self._selection()

    def refresh(self) -> None:
        """List the folder again."""
        self.series = list_series(self.service.cache)
        self.table.setRowCount(len(self.series))
        for r, s in enumerate(self.series):
            state = "complete" if s.complete else "incomplete (not loadable)"
            texts = (
                s.when(),
                s.patient.name or "–",
                s.patient.patient_id or "–",
                _date(s.patient.study_date),
                s.modality or "?",
                str(s.images),
                s.description or "(no description)",
                state,
            )
            for col, text in enumerate(texts):
                item = QTableWidgetItem(text)
                if col == 5:
                    item.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                self.table.setItem(r, col, item)
        self._selection()

    def _current(self) -> CachedSeries | None:
        rows = self.table.selectionModel().selectedRows()
        return self.series[rows[0].row()] if rows and rows[0].row() < len(self.series) else None

    def _selection(self) -> None:
        s = self._current()
        self.open.setEnabled(s is not None and s.complete)
        self.delete.setEnabled(s is not None)

    def _open(self, *_args) -> None:
        s = self._current()
        if s is not None and s.complete:
            self.openRequested.emit(str(s.folder))

    def _delete(self) -> None:
        s = self._current()
        if s is None:
            return
        pid, name = s.patient_key
        same = [x for x in self.series if x.patient_key == (pid, name)]
        who = f"{name or '(no name)'} (ID {pid or 'none'})"
        if not self.confirm(
            "Delete received images",
            f"Delete the {len(same)} received series of {who} from this computer? They stay on the PACS.",
        ):
            return
        try:
            series, files = delete_patient(self.service.cache, pid, name)
        except (PacsError, OSError) as exc:
            self.message.setText(str(exc))
            return
        self.message.setText(f"Deleted {series} series ({files} files) of {who}.")
        self.refresh()

    def _toggle(self) -> None:
        try:
            if self.service.listening:
                self.service.stop_listener()
            else:
                self.service.start_listener()
        except PacsError as exc:
            self.message.setText(str(exc))

    def _listener_changed(self) -> None:
        self.listener_state.setText(self.service.status())
        self.listen.setText("Stop listening" if self.service.listening else "Start listening")

    def _series_received(self, series) -> None:
        state = "" if series.complete else " (incomplete: the sender broke off)"
        what = f'"{series.description}"' if series.description else "a series"
        self.message.setText(f"Received {series.images} images of {what} from {series.calling_ae}{state}.")
        self.refresh()
