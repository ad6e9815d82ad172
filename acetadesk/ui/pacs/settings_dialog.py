"""PACS settings: the nodes (name, AE title, host, port, C-GET or C-MOVE, TLS) with "Test" (C-ECHO),
our AE title, the listener's port, address, allowed senders and disk limit, and the TLS files.

Nothing is saved until every value is valid; a bad one is named in the dialog, which stays open.
"""

from __future__ import annotations

from dataclasses import replace

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QSpinBox,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from acetadesk.base.errors import PacsError
from acetadesk.pacs.nodes import ListenerSettings, PacsNode, PacsSettings, TlsFiles
from acetadesk.ui.pacs.service import PacsService
from acetadesk.ui.widgets import button, group, note, row
from acetadesk.ui.workers import JobHost

COLUMNS = ("Name", "AE title", "Host", "Port", "Retrieve", "TLS")
METHODS = {"get": "C-GET", "move": "C-MOVE"}


class PacsSettingsDialog(QDialog):
    """Edit and save the PACS settings."""

    def __init__(self, service: PacsService, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("pacs_settings")
        self.setWindowTitle("PACS settings")
        self.service = service
        self.host = JobHost("acetadesk-pacs-test-", self)
        s = service.settings
        lay = QVBoxLayout(self)

        box, bl = group("PACS nodes", "The PACS (or workstations) this computer queries and retrieves from")
        self.nodes = QTableWidget(0, len(COLUMNS))
        self.nodes.setObjectName("pacs_nodes")
        self.nodes.setHorizontalHeaderLabels(COLUMNS)
        self.nodes.verticalHeader().setVisible(False)
        self.nodes.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        header = self.nodes.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(2, QHeaderView.ResizeMode.Stretch)
        for node in s.nodes:
            self._add_row(node)
        self.nodes.setMinimumHeight(110)
        self.nodes.setMaximumHeight(160)
        bl.addWidget(self.nodes)
        self.add = button("Add", "A new PACS node", name="button_pacs_add")
        self.remove = button("Remove", "Remove the selected node", name="button_pacs_remove")
        self.test = button(
            "Test", "C-ECHO the selected node: is it there, does it accept us?", name="button_pacs_test"
        )
        self.add.clicked.connect(
            lambda: self._add_row(PacsNode("New PACS", "PACS", "pacs.hospital.org", 104))
        )
        self.remove.clicked.connect(self._remove_row)
        self.test.clicked.connect(self._test)
        bl.addWidget(row(self.add, self.remove, self.test, stretch=True))
        self.test_result = QLabel("")
        self.test_result.setObjectName("pacs_test_result")
        self.test_result.setWordWrap(True)
        bl.addWidget(self.test_result)
        lay.addWidget(box)

        box, bl = group("This computer", "How the PACS and the scanners know AcetaDesk")
        form = QFormLayout()
        self.our_ae = QLineEdit(s.our_ae)
        self.our_ae.setObjectName("pacs_our_ae")
        self.our_ae.setMaxLength(16)
        form.addRow("Our AE title", self.our_ae)
        lis = s.listener
        self.port = QSpinBox()
        self.port.setRange(1, 65535)
        self.port.setValue(lis.port)
        self.port.setObjectName("pacs_our_port")
        form.addRow("Our port (listener, C-MOVE)", self.port)
        self.listen_host = QLineEdit(lis.host)
        form.addRow("Listen on address", self.listen_host)
        self.allowed = QLineEdit(", ".join(lis.allowed))
        self.allowed.setObjectName("pacs_allowed")
        self.allowed.setPlaceholderText("CT_SCANNER, PACS (calling AE titles that may send us images)")
        form.addRow("Accept images from", self.allowed)
        self.max_gb = QDoubleSpinBox()
        self.max_gb.setRange(0.1, 10000.0)
        self.max_gb.setValue(lis.max_gb)
        self.max_gb.setSuffix(" GB")
        form.addRow("Disk for received images", self.max_gb)
        self.listen_tls = QCheckBox("The listener requires DICOM TLS")
        self.listen_tls.setChecked(lis.tls)
        form.addRow("", self.listen_tls)
        self.start_with_window = QCheckBox("Start the listener when AcetaDesk starts")
        self.start_with_window.setChecked(lis.start_with_window)
        form.addRow("", self.start_with_window)
        bl.addLayout(form)
        lay.addWidget(box)

        box, bl = group("DICOM TLS", "PEM files, for nodes marked TLS and a TLS listener")
        form = QFormLayout()
        self.tls_fields = {}
        for key, title in (
            ("ca_certificates", "CA certificates"),
            ("certificate", "Our certificate"),
            ("private_key", "Our private key"),
        ):
            edit = QLineEdit(getattr(s.tls, key))
            browse = button("...", f"Choose the {title.lower()} file")
            browse.setFixedWidth(36)
            browse.clicked.connect(lambda _=False, e=edit, t=title: self._browse(e, t))
            form.addRow(title, row(edit, browse))
            self.tls_fields[key] = edit
        bl.addLayout(form)
        bl.addWidget(note("Received images go to AcetaDesk's own folder, readable by this user only."))
        lay.addWidget(box)

        self.error = QLabel("")
        self.error.setObjectName("pacs_settings_error")
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #b00020;")
        lay.addWidget(self.error)
        buttons = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Save | QDialogButtonBox.StandardButton.Cancel
        )
        buttons.accepted.connect(self._save)
        buttons.rejected.connect(self.reject)
        lay.addWidget(buttons)
        self.host.failed.connect(lambda _name, message, _details: self._tested(message, ok=False))
        hint = self.sizeHint()
        self.resize(max(760, hint.width()), max(700, hint.height() + 60))  # room for a two-line answer

    # --- nodes table --------------------------------------------------------------------------------
    def _add_row(self, node: PacsNode) -> None:
        r = self.nodes.rowCount()
        self.nodes.insertRow(r)
        for col, text in enumerate((node.name, node.ae_title, node.host, str(node.port))):
            self.nodes.setItem(r, col, QTableWidgetItem(text))
        method = QComboBox()
        method.addItems(list(METHODS.values()))
        method.setCurrentText(METHODS[node.retrieve])
        self.nodes.setCellWidget(r, 4, method)
        tls = QTableWidgetItem()
        tls.setFlags(Qt.ItemFlag.ItemIsUserCheckable | Qt.ItemFlag.ItemIsEnabled)
        tls.setCheckState(Qt.CheckState.Checked if node.tls else Qt.CheckState.Unchecked)
        self.nodes.setItem(r, 5, tls)
        self.nodes.selectRow(r)

    def _remove_row(self) -> None:
        rows = sorted({i.row() for i in self.nodes.selectedIndexes()}, reverse=True)
        for r in rows:
            self.nodes.removeRow(r)

    def _node_at(self, r: int) -> PacsNode:
        def text(col: int) -> str:
            item = self.nodes.item(r, col)
            return item.text().strip() if item is not None else ""

        method = self.nodes.cellWidget(r, 4)
        retrieve = "move" if isinstance(method, QComboBox) and method.currentText() == "C-MOVE" else "get"
        tls_item = self.nodes.item(r, 5)
        tls = tls_item is not None and tls_item.checkState() == Qt.CheckState.Checked
        port = text(3)
        return PacsNode(text(0), text(1), text(2), int(port) if port.isdigit() else -1, retrieve, tls)

    def settings(self) -> PacsSettings:
        """What the dialog shows, checked (raises PacsError naming the bad value)."""
        nodes = [self._node_at(r) for r in range(self.nodes.rowCount())]
        allowed = [a.strip() for a in self.allowed.text().split(",") if a.strip()]
        listener = ListenerSettings(
            self.listen_host.text().strip(),
            self.port.value(),
            allowed,
            float(self.max_gb.value()),
            self.listen_tls.isChecked(),
            self.start_with_window.isChecked(),
        )
        tls = TlsFiles(**{k: e.text().strip() for k, e in self.tls_fields.items()})
        return PacsSettings(self.our_ae.text(), nodes, listener, tls).checked()

    # --- actions ------------------------------------------------------------------------------------
    def _browse(self, edit: QLineEdit, title: str) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, f"Choose the {title.lower()}", edit.text(), "PEM (*.pem *.crt *.key);;All files (*)"
        )
        if path:
            edit.setText(path)

    def _test(self) -> None:
        r = self.nodes.currentRow()
        if r < 0:
            self._tested("Select a node to test.", ok=False)
            return
        try:
            settings = self.settings()
            node = replace(self._node_at(r)).checked()
        except PacsError as exc:
            self._tested(str(exc), ok=False)
            return
        from acetadesk.pacs.query import echo

        tls = settings.tls if node.tls else None
        self.test_result.setText(f"Testing {node.label()}...")
        self.test.setEnabled(False)
        self.host.run(
            "Test",
            lambda task: echo(node, settings.our_ae, tls, task),
            lambda ms: self._tested(
                f"{node.label()} answered C-ECHO from {settings.our_ae} in {ms:.0f} ms.", ok=True
            ),
            on_fail=lambda: self.test.setEnabled(True),
        )

    def _tested(self, text: str, ok: bool) -> None:
        self.test.setEnabled(True)
        self.test_result.setStyleSheet("color: #1b5e20;" if ok else "color: #b00020;")
        self.test_result.setText(text)

    def _save(self) -> None:
        try:
            self.service.save(self.settings())
        except PacsError as exc:
            self.error.setText(str(exc))
            return
        self.accept()

    def done(self, result: int) -> None:
        self.host.shutdown(10000)
        super().done(result)
