"""The "From PACS" dialog: search a PACS node, retrieve a series with progress and Cancel, open it.

The results list the studies with their series; the series opens as a folder is opened; the
Received tab lists what was pushed to us.

Searches and retrieves run in the dialog's own job queue (`ui.workers.JobHost`), off the UI thread;
the window's other work goes on meanwhile. A search keeps at most `SEARCH_LIMIT` studies and says
so when there were more.
"""

from __future__ import annotations

import datetime as dt

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QDialog,
    QGridLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QTabWidget,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from acetadesk.base.errors import PacsError
from acetadesk.pacs.nodes import PacsNode
from acetadesk.pacs.query import FindResult, QueryCriteria, SeriesMatch
from acetadesk.ui.pacs.received import ReceivedTab, _date, line
from acetadesk.ui.pacs.service import PacsService
from acetadesk.ui.widgets import button, group, row
from acetadesk.ui.workers import JobHost

SEARCH_LIMIT = 200
COLUMNS = ("Patient / series", "Patient ID", "Date", "Description", "Modality", "Images", "Accession")
SERIES_ROLE = Qt.ItemDataRole.UserRole


class PacsDialog(QDialog):
    """Search, retrieve, and the received series."""

    def __init__(self, controller, service: PacsService, window=None) -> None:
        super().__init__(window)
        self.setObjectName("pacs_dialog")
        self.setWindowTitle("From PACS")
        self.c = controller
        self.service = service
        self.window_ = window
        self.host = JobHost("acetadesk-pacs-", self)
        self.found: FindResult | None = None
        lay = QVBoxLayout(self)

        self.node = QComboBox()
        self.node.setObjectName("pacs_node")
        self.node.setMinimumWidth(320)
        self.settings_button = button(
            "Settings...", "PACS nodes, our AE title and port, the listener", name="button_pacs_settings"
        )
        self.settings_button.clicked.connect(self.open_settings)
        lay.addWidget(row(QLabel("PACS"), self.node, self.settings_button, stretch=True))

        self.tabs = QTabWidget()
        self.tabs.setObjectName("pacs_tabs")
        self.tabs.addTab(self._search_tab(), "Search the PACS")
        self.received = ReceivedTab(service, self._confirm)
        self.received.openRequested.connect(self._open_folder)
        self.tabs.addTab(self.received, "Received")
        self.tabs.currentChanged.connect(lambda i: self.received.refresh() if i == 1 else None)
        lay.addWidget(self.tabs, 1)

        self.stage = QLabel("")
        self.stage.setObjectName("pacs_stage")
        self.bar = QProgressBar()
        self.bar.setObjectName("pacs_progress")
        self.bar.setRange(0, 1000)
        self.cancel = QPushButton("Cancel")
        self.cancel.setObjectName("button_pacs_cancel")
        self.cancel.setToolTip("Stop the search or the retrieve; the images already here are kept")
        self.cancel.clicked.connect(self.host.cancel)
        close = QPushButton("Close")
        close.clicked.connect(self.hide)
        lay.addWidget(line(self.stage, self.bar, self.cancel, close))
        self.host.progress.connect(self._progress)
        self.host.failed.connect(self._failed)
        self.host.status.connect(self._status)
        self.host.busyChanged.connect(self._busy)
        service.settingsChanged.connect(self._fill_nodes)
        self._fill_nodes()
        self._busy(False)
        self.resize(1100, 640)

    # --- construction -------------------------------------------------------------------------------
    def _search_tab(self) -> QWidget:
        tab = QWidget()
        lay = QVBoxLayout(tab)
        box, bl = group("Search", "Empty fields match everything; * and ? are wildcards in the name")
        grid = QGridLayout()
        self.fields: dict[str, QLineEdit] = {}
        for i, (key, title, hint) in enumerate(
            (
                ("patient_id", "Patient ID", ""),
                ("patient_name", "Patient name", "DOE^JOHN or DOE*"),
                ("accession", "Accession number", ""),
                ("study_date", "Study date", "YYYYMMDD or YYYYMMDD-YYYYMMDD"),
            )
        ):
            edit = QLineEdit()
            edit.setObjectName(f"pacs_{key}")
            edit.setPlaceholderText(hint)
            edit.returnPressed.connect(self.search)
            self.fields[key] = edit
            grid.addWidget(QLabel(title), i // 2, (i % 2) * 2)
            grid.addWidget(edit, i // 2, (i % 2) * 2 + 1)
        self.modality = QComboBox()
        self.modality.setObjectName("pacs_modality")
        self.modality.addItems(["CT", "All modalities"])
        today = button("Today", "Studies of today")
        week = button("Last 7 days", "Studies of the last week")
        today.clicked.connect(lambda: self._days(0))
        week.clicked.connect(lambda: self._days(7))
        self.search_button = button("Search", "Ask the PACS (C-FIND)", name="button_pacs_search")
        self.search_button.setDefault(True)
        self.search_button.clicked.connect(self.search)
        grid.addWidget(QLabel("Modality"), 2, 0)
        grid.addWidget(row(self.modality, today, week, stretch=True), 2, 1)
        grid.addWidget(self.search_button, 2, 3, alignment=Qt.AlignmentFlag.AlignRight)
        bl.addLayout(grid)
        lay.addWidget(box)

        self.tree = QTreeWidget()
        self.tree.setObjectName("pacs_results")
        self.tree.setColumnCount(len(COLUMNS))
        self.tree.setHeaderLabels(COLUMNS)
        self.tree.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.tree.setAlternatingRowColors(True)
        header = self.tree.header()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(3, QHeaderView.ResizeMode.Stretch)
        self.tree.itemSelectionChanged.connect(self._selection)
        self.tree.itemDoubleClicked.connect(
            lambda item, _col: self.retrieve() if item.data(0, SERIES_ROLE) else None
        )
        lay.addWidget(self.tree, 1)
        self.summary = QLabel("Choose a PACS and search.")
        self.summary.setObjectName("pacs_summary")
        self.summary.setWordWrap(True)
        self.retrieve_button = button(
            "Retrieve and open",
            "Fetch the selected series into this computer and open it",
            name="button_pacs_retrieve",
        )
        self.retrieve_button.clicked.connect(self.retrieve)
        lay.addWidget(line(self.summary, self.retrieve_button))
        return tab

    def _fill_nodes(self) -> None:
        current = self.node.currentText()
        self.node.clear()
        for n in self.service.settings.nodes:
            self.node.addItem(f"{n.name}  ({n.ae_title} at {n.host}:{n.port})", n.name)
        if current:
            i = self.node.findText(current)
            if i >= 0:
                self.node.setCurrentIndex(i)
        if not self.service.settings.nodes:
            self.summary.setText("No PACS yet: add one in Settings (its AE title, host and port).")
        if self.service.settings_error:
            self.summary.setText(self.service.settings_error)
        self._busy(self.host.busy)

    def _days(self, days: int) -> None:
        today = dt.date.today()
        start = today - dt.timedelta(days=days)
        self.fields["study_date"].setText(f"{start:%Y%m%d}-{today:%Y%m%d}" if days else f"{today:%Y%m%d}")

    # --- state --------------------------------------------------------------------------------------
    def current_node(self) -> PacsNode | None:
        """The node chosen in the list."""
        name = self.node.currentData()
        return next((n for n in self.service.settings.nodes if n.name == name), None)

    def selected_series(self) -> SeriesMatch | None:
        """The series selected in the results."""
        items = self.tree.selectedItems()
        return items[0].data(0, SERIES_ROLE) if items else None

    def _busy(self, busy: bool) -> None:
        for w in (self.bar, self.cancel):
            w.setVisible(busy)
        if not busy:
            self.bar.setValue(0)
            self.stage.setText("")  # the job's last stage is over; its outcome is in the summary
        self.search_button.setEnabled(not busy and self.current_node() is not None)
        self.node.setEnabled(not busy)
        self._selection()

    def _selection(self) -> None:
        self.retrieve_button.setEnabled(not self.host.busy and self.selected_series() is not None)

    def _progress(self, _job: str, stage: str, fraction: float) -> None:
        self.stage.setText(stage)
        self.bar.setValue(int(1000 * fraction))

    def _failed(self, title: str, message: str, _details: str) -> None:
        self.stage.setText(f"{title}: {message}")
        self.summary.setText(message)

    def _status(self, text: str) -> None:
        self.stage.setText(text)

    # --- actions ------------------------------------------------------------------------------------
    def criteria(self) -> QueryCriteria:
        """The search fields as checked criteria (raises PacsError)."""
        f = {k: e.text() for k, e in self.fields.items()}
        modality = "CT" if self.modality.currentIndex() == 0 else ""
        return QueryCriteria(
            f["patient_id"], f["patient_name"], f["accession"], f["study_date"], modality
        ).checked()

    def search(self) -> None:
        """Ask the PACS for the studies and series matching the fields."""
        from acetadesk.pacs.query import find

        node = self.current_node()
        if node is None or self.host.busy:
            return
        try:
            criteria = self.criteria()
        except PacsError as exc:
            self.summary.setText(str(exc))
            return
        settings = self.service.settings
        tls = self.service.tls_for(node.tls)
        self.summary.setText(f"Searching {node.label()}...")
        self.tree.clear()
        job = self.host.run(
            f"Search {node.name}",
            lambda task: find(node, settings.our_ae, criteria, limit=SEARCH_LIMIT, tls=tls, task=task),
            self.show_results,
            on_fail=lambda: self.summary.setText("Search cancelled.") if job.cancelled else None,
        )

    def show_results(self, result: FindResult) -> None:
        """Fill the results: one row per study, its series below it."""
        self.found = result
        self.tree.clear()
        for st in result.studies:
            top = QTreeWidgetItem(
                [
                    st.patient_name or "(no name)",
                    st.patient_id,
                    _date(st.study_date),
                    st.description or "(no study description)",
                    st.modalities,
                    str(sum(s.images or 0 for s in st.series)),
                    st.accession,
                ]
            )
            font = top.font(0)
            font.setBold(True)
            top.setFont(0, font)
            for s in st.series:
                number = f"series {s.series_number}" if s.series_number is not None else "series"
                child = QTreeWidgetItem(
                    [number, "", _date(s.series_date), s.description or "(no description)", s.modality,
                     "?" if s.images is None else str(s.images), ""]
                )  # fmt: skip
                child.setData(0, SERIES_ROLE, s)
                child.setTextAlignment(5, Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                top.addChild(child)
            top.setTextAlignment(5, Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
            self.tree.addTopLevelItem(top)
            top.setExpanded(True)
        self.summary.setText(result.summary() + ".")
        for i in range(self.tree.topLevelItemCount()):
            study = self.tree.topLevelItem(i)
            first = study.child(0) if study is not None else None
            if first is not None:
                self.tree.setCurrentItem(first)  # the newest study's first CT series
                break

    def retrieve(self) -> None:
        """Fetch the selected series into the received-images folder, then open it."""
        from acetadesk.pacs.cache import series_folder
        from acetadesk.pacs.retrieve import retrieve_series

        node, series = self.current_node(), self.selected_series()
        if node is None or series is None or self.host.busy:
            return
        settings = self.service.settings
        lis = settings.listener
        dest = series_folder(self.service.cache, series.series_uid)
        listener = self.service.listener
        receiver = listener if node.retrieve == "move" and self.service.listening else None
        if receiver is not None and listener is not None and listener.our_ae != settings.our_ae:
            receiver = None
        tls = self.service.tls_for(node.tls)

        def run(task):
            return retrieve_series(
                node, settings.our_ae, series.series_uid, dest, study_uid=series.study_uid,
                method=node.retrieve, our_port=lis.port, our_host=lis.host, receiver=receiver, tls=tls,
                max_bytes=int(lis.max_gb * 1e9), cap_root=self.service.cache, task=task,
            )  # fmt: skip

        self.summary.setText(f"Retrieving {series.description or 'the series'} from {node.name}...")
        job = self.host.run(
            f"Retrieve from {node.name}", run, self._retrieved, on_fail=lambda: self._not_retrieved(job)
        )

    def _not_retrieved(self, job) -> None:
        self.received.refresh()
        if job.cancelled:
            self.summary.setText(
                "Retrieve cancelled: the images that arrived are kept and the series is marked incomplete; "
                "Retrieve it again to fetch the rest."
            )

    def _retrieved(self, result) -> None:
        self.summary.setText(result.summary())
        self.received.refresh()
        if result.complete:
            self._open_folder(str(result.folder))

    def _open_folder(self, folder: str) -> None:
        self.hide()
        self.c.open_path(folder)

    def open_settings(self) -> None:
        """The PACS settings dialog."""
        from acetadesk.ui.pacs.settings_dialog import PacsSettingsDialog

        self.settings_dialog = PacsSettingsDialog(self.service, self)
        self.settings_dialog.open()

    def _confirm(self, title: str, question: str) -> bool:
        confirm = getattr(self.window_, "confirm", None)
        return bool(confirm(title, question)) if confirm is not None else False

    def shutdown(self) -> None:
        """Stop the dialog's jobs (the window closes)."""
        self.host.shutdown(30000)
