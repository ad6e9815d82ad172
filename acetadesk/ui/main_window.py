"""The main window: workflow steps on the left, slices and 3D in the middle, the step's panel on the right.

Steps: Load, View, Segment, Filter, Reduce, Print, Print room, Validate, with a "Next" path for
the usual case. Errors from the core arrive as readable messages (never a traceback; details go to the log
file); long work shows in the status bar with its stage and a Cancel button.

Long because: the window's layout (views, panels, status bar) and its step navigation are one
piece that every panel is wired into; the actions and menus (`window_actions`), the remembered
state (`window_settings`) and the step rules (`workspace.steps`) are already apart.
"""

from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QShortcut
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QMainWindow,
    QMenu,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QScrollArea,
    QSplitter,
    QStackedWidget,
    QVBoxLayout,
    QWidget,
)

from acetadesk import case as case_mod
from acetadesk.ui import window_settings
from acetadesk.ui.controller import Controller
from acetadesk.ui.pacs.feature import PacsFeature
from acetadesk.ui.panels.filter_panel import FilterPanel
from acetadesk.ui.panels.load_panel import LoadPanel
from acetadesk.ui.panels.print_panel import PrintPanel
from acetadesk.ui.panels.printroom_panel import PrintRoomPanel
from acetadesk.ui.panels.reduce_panel import ReducePanel
from acetadesk.ui.panels.segment_panel import SegmentPanel
from acetadesk.ui.panels.validate_panel import ValidatePanel
from acetadesk.ui.panels.view_panel import ViewPanel
from acetadesk.ui.print_controller import PrintController
from acetadesk.ui.settings import Settings
from acetadesk.ui.views.slice_view import SliceView
from acetadesk.ui.views.view3d import View3D
from acetadesk.ui.window_actions import make_actions, make_menus
from acetadesk.ui.window_parts import Panels
from acetadesk.workspace.steps import STEPS, action_gates, next_step, step_gate

log = logging.getLogger(__name__)

STEP_LABELS = {key: f"{i + 1}  {title}" for i, (key, title) in enumerate(STEPS)}
"""The step list's rows: "1  Load" ... (the steps and their gates are the workspace's)."""
VOLUME_FILTER = "CT volumes (*.nii *.nii.gz *.nrrd *.nhdr *.mha *.mhd *.dcm);;All files (*)"


VIEW3D_WIDTH_SHARE = 0.6
"""The 3D view's share of the top row of views (the axial slice has the rest)."""
TOP_ROW_HEIGHT_SHARE = 0.58
"""The top row's (axial and 3D) share of the views' height."""


class MainWindow(QMainWindow):
    """AcetaDesk's window."""

    def __init__(self, settings: Settings | None = None) -> None:
        super().__init__()
        self.setObjectName("main_window")
        self.settings = settings or Settings()
        self.c = Controller(self)
        self.printing = PrintController(self.c, self)
        self.c.ui_state_provider = self.ui_state
        self.last_message: QMessageBox | None = None
        self.messages: list[tuple[str, str]] = []  # (title, text) of every message shown
        self._closing_ok = False
        # set by window_actions.make_actions and make_menus (the `WindowParts` they use)
        self.actions_: dict[str, QAction] = {}
        self.tool_shortcuts: list[QShortcut] = []
        self.recent_menu: QMenu
        self.setAcceptDrops(True)
        self.resize(1500, 940)

        make_actions(self)
        make_menus(self)
        self._make_views()
        self._make_panels()
        self._make_status_bar()
        self._connect()
        self._enable_steps()  # greyed until what they need exists, from the first paint on
        window_settings.restore_settings(self)
        self.pacs = PacsFeature(self)
        self.pacs.start_listener_if_asked()
        self.go_to("load")
        self.update_title()

    # --- construction ------------------------------------------------------------------------------
    def _make_views(self) -> None:
        self.slices = {v: SliceView(self.c, v) for v in ("axial", "coronal", "sagittal")}
        self.view3d = View3D(self.c)
        top = QSplitter(Qt.Orientation.Horizontal)
        top.addWidget(self.slices["axial"])
        top.addWidget(self.view3d)
        bottom = QSplitter(Qt.Orientation.Horizontal)
        bottom.addWidget(self.slices["coronal"])
        bottom.addWidget(self.slices["sagittal"])
        self.grid = QSplitter(Qt.Orientation.Vertical)
        self.grid.setObjectName("view_grid")
        self.grid.addWidget(top)
        self.grid.addWidget(bottom)
        self.view_rows = (top, bottom)
        for s in (top, bottom, self.grid):
            s.setChildrenCollapsible(False)
        # axial | 3D over coronal | sagittal, as in Slicer's four-up layout, but with the 3D view
        # (where the bone, the shell and the bed are judged) wider and the top row taller; the
        # splitters keep these proportions as the window grows, and a layout the user dragged is
        # restored from the settings later
        top.setSizes([round(1000 * (1 - VIEW3D_WIDTH_SHARE)), round(1000 * VIEW3D_WIDTH_SHARE)])
        bottom.setSizes([1000, 1000])
        self.grid.setSizes([round(1000 * TOP_ROW_HEIGHT_SHARE), round(1000 * (1 - TOP_ROW_HEIGHT_SHARE))])
        self.center = QStackedWidget()
        self.center.addWidget(self.grid)
        self.room = PrintRoomPanel(self.printing)
        self.center.addWidget(self.room)

    def _make_panels(self) -> None:
        self.steps = QListWidget()
        self.steps.setObjectName("step_list")
        self.steps.setMaximumWidth(150)
        self.steps.setStyleSheet("QListWidget { font-size: 13px; } QListWidget::item { padding: 8px; }")
        for key, _title in STEPS:
            it = QListWidgetItem(STEP_LABELS[key])
            it.setData(Qt.ItemDataRole.UserRole, key)
            self.steps.addItem(it)
        self.steps.currentRowChanged.connect(lambda r: self.go_to(STEPS[r][0]) if r >= 0 else None)
        room_info = QWidget()
        rl = QVBoxLayout(room_info)
        note = QLabel(
            "The print room lists every job of the job record, with the running job live.\n\n"
            "On the print-room computer, `acetadesk monitor` opens this view as a window of "
            "its own."
        )
        note.setWordWrap(True)
        rl.addWidget(note)
        open_mon = QPushButton("Open the monitor window")
        open_mon.clicked.connect(self.open_monitor)
        rl.addWidget(open_mon)
        rl.addStretch(1)
        self.panels: Panels = {
            "load": LoadPanel(self.c, self.actions_),
            "view": ViewPanel(self.c, self.slices),
            "segment": SegmentPanel(self.c, self.start_3d_scissors),
            "filter": FilterPanel(self.c, self.actions_),
            "reduce": ReducePanel(self.c, self.view3d, self.actions_),
            "print": PrintPanel(self.printing, self.view3d.show_bed),
            "room": room_info,
            "validate": ValidatePanel(self.c, self.view3d.show_validation),
        }
        # the Validate step's two 3D views replace the slices and the 3D view during the step
        self.center.addWidget(self.panels["validate"].views)
        self.panel_stack = QStackedWidget()
        ps = self.panels  # a TypedDict: by literal keys only
        by_step: dict[str, QWidget] = {
            "load": ps["load"],
            "view": ps["view"],
            "segment": ps["segment"],
            "filter": ps["filter"],
            "reduce": ps["reduce"],
            "print": ps["print"],
            "room": ps["room"],
            "validate": ps["validate"],
        }
        for key, _ in STEPS:
            scroll = QScrollArea()
            scroll.setWidgetResizable(True)
            scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
            scroll.setWidget(by_step[key])
            self.panel_stack.addWidget(scroll)
        self.back = QPushButton("‹ Back")
        self.back.setObjectName("button_back")
        self.next = QPushButton("Next ›")
        self.next.setObjectName("button_next")
        self.next.setDefault(True)
        self.back.clicked.connect(self.previous_step)
        self.next.clicked.connect(self.next_step)
        right = QWidget()
        right.setMinimumWidth(430)
        right.setMaximumWidth(520)
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        self.step_title = QLabel("")
        self.step_title.setStyleSheet("font-size: 16px; font-weight: bold; padding: 4px;")
        rl.addWidget(self.step_title)
        rl.addWidget(self.panel_stack, 1)
        nav = QHBoxLayout()
        nav.addWidget(self.back)
        nav.addStretch(1)
        nav.addWidget(self.next)
        rl.addLayout(nav)
        self.main_split = QSplitter(Qt.Orientation.Horizontal)
        self.main_split.setObjectName("main_split")
        self.main_split.addWidget(self.steps)
        self.main_split.addWidget(self.center)
        self.main_split.addWidget(right)
        self.main_split.setStretchFactor(1, 1)
        self.main_split.setSizes([140, 930, 440])
        self.setCentralWidget(self.main_split)

    def _make_status_bar(self) -> None:
        sb = self.statusBar()
        self.hover = QLabel("")
        self.hover.setObjectName("hover_label")
        # HU and position under the mouse, at the right; the left part of the bar is for messages
        self.hover.setMinimumWidth(self.fontMetrics().horizontalAdvance("0" * 62))
        self.hover.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        self.job_label = QLabel("")
        self.job_bar = QProgressBar()
        self.job_bar.setObjectName("status_progress")
        self.job_bar.setRange(0, 1000)
        self.job_bar.setMaximumWidth(220)
        self.job_cancel = QPushButton("Cancel")
        self.job_cancel.setObjectName("status_cancel")
        self.job_cancel.setToolTip("Stop the running task; nothing is changed (Esc)")
        self.job_cancel.clicked.connect(self.escape)
        for w in (self.job_label, self.job_bar, self.job_cancel):
            w.setVisible(False)
        sb.addPermanentWidget(self.hover)
        sb.addPermanentWidget(self.job_label)
        sb.addPermanentWidget(self.job_bar)
        sb.addPermanentWidget(self.job_cancel)

    def _connect(self) -> None:
        c, p = self.c, self.printing
        for v in self.slices.values():
            v.hovered.connect(self.hover.setText)
        self.view3d.scissorsDrawn.connect(self._scissors_3d)
        self.view3d.piecePicked.connect(c.pick_piece_3d)
        for src in (c, p):
            src.progress.connect(self._progress)
            src.busyChanged.connect(self._busy)
        reporters: tuple[Controller | PrintController | ValidatePanel, ...] = (c, p, self.panels["validate"])
        for reporter in reporters:
            reporter.failed.connect(self.show_error)
            reporter.status.connect(self._show_status)
        c.info.connect(self.show_info)
        c.volumeChanged.connect(self._enable_steps)
        c.maskChanged.connect(self._enable_steps)
        c.modelsChanged.connect(self._enable_steps)
        c.fragmentsChanged.connect(self._enable_steps)
        c.reductionChanged.connect(self._enable_steps)
        c.caseChanged.connect(self._enable_steps)
        c.caseChanged.connect(self.update_title)
        c.saved.connect(self._saved)
        c.stepDone.connect(self._step_done)
        self.panels["load"].recentChosen.connect(c.open_path)
        p.jobEnded.connect(
            lambda outcome, msg: self.statusBar().showMessage(f"Print {outcome}: {msg}", 15000)
        )

    # --- settings --------------------------------------------------------------------------------
    def save_settings(self) -> None:
        """Window layout, display, thresholds, printer choices."""
        window_settings.save_settings(self)

    def _add_recent(self, path: str) -> None:
        window_settings.add_recent(self, path)

    # --- steps -----------------------------------------------------------------------------------
    @property
    def step(self) -> str:
        """The step shown."""
        return STEPS[self.panel_stack.currentIndex()][0]

    def step_enabled(self, key: str) -> bool:
        """Whether a step can be entered now (the workspace's rule)."""
        return step_gate(self.c.ws, key).open

    def _enable_steps(self) -> None:
        for row, (key, _t) in enumerate(STEPS):
            it = self.steps.item(row)
            gate = step_gate(self.c.ws, key)
            flags = it.flags()
            it.setFlags(
                flags | Qt.ItemFlag.ItemIsEnabled if gate.open else flags & ~Qt.ItemFlag.ItemIsEnabled
            )
            it.setToolTip(gate.why)
        self._update_nav()
        self._enable_actions()

    def _enable_actions(self) -> None:
        """The actions that need something the case may not have yet: enabled, or why not."""
        for key, gate in action_gates(self.c.ws, self.c.working or self.printing.busy).items():
            act = self.actions_[key]
            act.setEnabled(gate.open)
            act.setStatusTip(gate.why)
            act.setToolTip(gate.why or act.text())

    def go_to(self, key: str) -> None:
        """Show a step (if it can be entered now; otherwise say what to do first)."""
        index = [k for k, _ in STEPS].index(key)
        gate = step_gate(self.c.ws, key)
        if not gate.open:
            self.steps.blockSignals(True)
            self.steps.setCurrentRow(self.panel_stack.currentIndex())
            self.steps.blockSignals(False)
            self.statusBar().showMessage(f"{dict(STEPS)[key]}: {gate.why}", 10000)
            return
        previous = self.step
        self.panel_stack.setCurrentIndex(index)
        self.steps.blockSignals(True)
        self.steps.setCurrentRow(index)
        self.steps.blockSignals(False)
        self.step_title.setText(STEPS[index][1])
        has_views = self.center.count() > 2  # the Validate step's own 3D views
        self.center.setCurrentIndex(1 if key == "room" else 2 if key == "validate" and has_views else 0)
        if key != "segment" and self.c.display.preview:
            self.c.set_display(preview=False)
        if key not in ("segment", "view") and self.c.tool != "navigate":
            self.c.set_tool("navigate")
        own_scene = ("print", "validate", "reduce")
        back = previous in own_scene and key not in own_scene
        if key == "print" and self.printing.placed_mesh is not None:
            self.panels["print"].refresh_bed()
        elif back or (previous, key) == ("reduce", "print"):  # the reduction's scene is not the print's
            self.view3d.show_case()
        if key == "room":
            self.room.refresh_jobs()
        self._update_nav()

    def _update_nav(self) -> None:
        key = self.step
        nxt = next_step(self.c.ws, key)
        titles = dict(STEPS)
        self.next.setVisible(nxt is not None)
        if nxt:
            gate = step_gate(self.c.ws, nxt)
            self.next.setText(f"Next: {titles[nxt]} ›")
            self.next.setEnabled(gate.open)
            self.next.setToolTip(gate.why)
        self.back.setEnabled(self.panel_stack.currentIndex() > 0)

    def next_step(self) -> None:
        """Follow the usual path."""
        nxt = next_step(self.c.ws, self.step)
        if nxt:
            self.go_to(nxt)

    def previous_step(self) -> None:
        """One step back."""
        i = self.panel_stack.currentIndex()
        if i > 0:
            self.go_to(STEPS[i - 1][0])

    def _step_done(self, step: str) -> None:
        self._enable_steps()
        if step == "load" and self.step == "load":
            self.go_to("view")
        if step in ("load", "open") and self.c.ct_path is not None:
            self.update_title()
        if step == "open":
            state = (self.c.case.ui_state if self.c.case else {}) or {}
            self.go_to(state.get("step", "view") if self.step_enabled(state.get("step", "view")) else "view")

    def ui_state(self) -> dict:
        """What the case remembers of the window (step, zoom is not kept)."""
        return {"step": self.step}

    # --- intents from menus ------------------------------------------------------------------------
    def _dir(self) -> str:
        return self.settings.get("paths/last_dir", str(Path.home()))

    def _remember_dir(self, path: str) -> None:
        self.settings.set("paths/last_dir", str(Path(path).parent if Path(path).is_file() else path))

    def open_folder_dialog(self) -> None:
        """Choose a DICOM folder."""
        folder = QFileDialog.getExistingDirectory(self, "Open the CT's DICOM folder", self._dir())
        if folder:
            self._remember_dir(folder)
            self.c.open_path(folder)

    def open_file_dialog(self) -> None:
        """Choose a volume file."""
        path, _ = QFileDialog.getOpenFileName(self, "Open a CT file", self._dir(), VOLUME_FILTER)
        if path:
            self._remember_dir(path)
            self.c.open_path(path)

    def open_case_dialog(self) -> None:
        """Choose a case folder."""
        folder = QFileDialog.getExistingDirectory(self, "Open a case (.acetacase folder)", self._dir())
        if folder:
            self._remember_dir(folder)
            self.c.open_case(folder)

    def save(self) -> None:
        """Save into the case's folder; ask for one the first time."""
        if self.c.case_folder is None:
            self.save_as_dialog()
        else:
            self.c.save_case()

    def save_as_dialog(self) -> None:
        """Save the case in a new folder."""
        if self.c.case is None:
            return
        start = str(Path(self._dir()) / case_mod.case_folder_name(self.c.case.label))
        path, _ = QFileDialog.getSaveFileName(self, "Save the case as", start, "AcetaDesk case (*.acetacase)")
        if path:
            self.c.save_case(path)

    def export_shell_dialog(self) -> None:
        """Write the shell to an STL file."""
        if "shell" not in self.c.models:
            self.show_error("Export", "There is no shell yet: run the filter first.", "")
            return
        label = case_mod.case_folder_name(self.c.case.label if self.c.case else "shell")[: -len(".acetacase")]
        path, _ = QFileDialog.getSaveFileName(
            self,
            "Export the shell",
            str(Path(self._dir()) / f"{label}_shell.stl"),
            "STL (*.stl);;3MF (*.3mf);;OBJ (*.obj);;PLY (*.ply)",
        )
        if path:
            self.c.export_model("shell", path)

    def export_fragments_dialog(self) -> None:
        """Write the fragment bodies: one STL of all (and one per fragment beside it), a folder of
        one STL per fragment, or a 3MF of named, coloured objects; named after the (de-identified)
        case label."""
        from PySide6.QtWidgets import QInputDialog

        label = case_mod.case_folder_name(self.c.case.label if self.c.case else "shell")[: -len(".acetacase")]
        kinds = [
            "One STL holding every body (and one STL per fragment beside it)",
            "A folder with one STL per fragment",
            "3MF: each fragment its own named, coloured object",
        ]
        kind, ok = QInputDialog.getItem(self, "Export fragments", "Write:", kinds, 0, False)
        if not ok:
            return
        start = Path(self._dir())
        if kind == kinds[1]:
            folder = QFileDialog.getExistingDirectory(self, "Folder for the fragments", str(start))
            if folder:
                self.c.export_fragments(Path(folder) / f"{label}_fragments")
            return
        suffix = ".3mf" if kind == kinds[2] else ".stl"
        path, _ = QFileDialog.getSaveFileName(
            self,
            "Export the fragments",
            str(start / f"{label}_fragments{suffix}"),
            "3MF (*.3mf)" if suffix == ".3mf" else "STL (*.stl)",
        )
        if path:
            self.c.export_fragments(path)

    def _show_status(self, text: str) -> None:
        self.statusBar().showMessage(text, 8000)

    def _scissors_3d(self, polygon_mm, view_direction, eye_mm) -> None:
        self.c.edit("scissors", polygon_mm=polygon_mm, view_direction=view_direction, eye_mm=eye_mm)

    def start_3d_scissors(self) -> None:
        """Draw a scissors outline in the 3D view."""
        if self.c.labelmap is None or self.c.labelmap.voxel_count == 0:
            self.show_error("Scissors", "The segmentation is empty: threshold the CT first.", "")
            return
        if self.view3d.scene != "case":
            self.view3d.show_case()
        self.view3d.start_scissors()
        self.statusBar().showMessage("Draw a closed outline in the 3D view; Esc stops.", 10000)

    def escape(self) -> None:
        """Esc: stop drawing, cancel the running task, or go back to the crosshair tool."""
        if self.view3d.drawing:
            self.view3d.stop_scissors()
        elif self.c.busy:
            self.c.cancel()
        elif self.printing.busy:
            self.printing.cancel()
        elif self.c.tool != "navigate":
            self.c.set_tool("navigate")

    def open_monitor(self) -> None:
        """The print-room monitor as a separate window (sharing this window's printer)."""
        from acetadesk.ui.monitor import MonitorWindow

        self._monitor = MonitorWindow(self.printing)
        self._monitor.show()

    def about(self) -> None:
        """Versions of the program and its libraries."""
        from acetadesk.tasks.about import version_report

        self.show_info(
            "About AcetaDesk",
            "CT of an acetabular fracture to a hollow, fracture-preserving "
            "3D-printable shell, the same day (method of Weidert, Andress et al., IJCARS 2020).\n\n"
            + version_report(),
        )

    # --- feedback --------------------------------------------------------------------------------
    def _progress(self, job: str, stage: str, fraction: float) -> None:
        self.job_label.setText(f"{job}: {stage}")
        self.job_bar.setValue(int(1000 * fraction))

    def _busy(self, _busy: bool) -> None:
        working = self.c.working or self.printing.busy
        for w in (self.job_label, self.job_bar, self.job_cancel):
            w.setVisible(working)
        if not working:
            self.job_bar.setValue(0)
            self.job_label.setText("")
        self._enable_actions()

    def show_error(self, title: str, message: str, details: str = "") -> None:
        """A readable message in the window; a bug's traceback goes to the log file, not the dialog."""
        text = message
        if details:
            from acetadesk.base.logs import log_file

            text += f"\n\nDetails for the developers are in {log_file()}."
        self._message(QMessageBox.Icon.Warning, title, text)

    def show_info(self, title: str, message: str) -> None:
        """An information message that does not block the window."""
        self._message(QMessageBox.Icon.Information, title, message)

    def _message(self, icon, title: str, text: str) -> None:
        self.messages.append((title, text))
        box = QMessageBox(icon, title, text, QMessageBox.StandardButton.Ok, self)
        box.setObjectName("message_box")
        box.setWindowModality(Qt.WindowModality.WindowModal)
        box.open()  # never blocks the event loop
        self.last_message = box
        self.statusBar().showMessage(f"{title}: {text.splitlines()[0]}", 10000)

    def confirm(self, title: str, question: str) -> bool:
        """Ask a yes/no question (tests replace this)."""
        return QMessageBox.question(self, title, question) == QMessageBox.StandardButton.Yes

    def update_title(self) -> None:
        """Window title with the case label."""
        case = self.c.case
        self.setWindowTitle("AcetaDesk" + (f" — {case.label}" if case else ""))

    def _saved(self, path: str) -> None:
        self._add_recent(path)
        self.update_title()

    # --- recovery, drops, closing -------------------------------------------------------------------
    def offer_recovery(self) -> bool:
        """After a crash: offer to reopen the case the last session was working on."""
        found = case_mod.recoverable_sessions()
        reopened = False
        for rec in found:
            when = rec.modified.replace("T", " ")[:16]
            where = "autosaved, never saved by you" if rec.autosaved else f"in {rec.folder}"
            if not reopened and self.confirm(
                "Recover the last case?",
                f"AcetaDesk did not close properly last time.\n\nReopen "
                f"'{rec.label}' (last saved {when}, {where})?",
            ):
                self.c.open_case(rec.folder)
                reopened = True
                case_mod.dismiss_recovery(rec)
            else:
                case_mod.dismiss_recovery(rec)
        return reopened

    def dragEnterEvent(self, e) -> None:
        if e.mimeData().hasUrls():
            e.acceptProposedAction()

    def dropEvent(self, e) -> None:
        urls = [u.toLocalFile() for u in e.mimeData().urls() if u.isLocalFile()]
        if urls:
            self.c.open_path(urls[0])
            e.acceptProposedAction()

    def _may_close(self) -> bool:
        """Ask before Quit ends a print or a running task (the filter, an estimate, a slice)."""
        if self.printing.printing:
            if not self.confirm(
                "A print is running",
                "A print is running over USB from this computer. Closing stops sending: the "
                "job is cancelled (heaters off, head parked).\n\nClose and cancel the print?",
            ):
                return False
            self.printing.cancel_and_wait()
            return True
        for host in (self.c.host, self.printing.host):
            job = host.current
            if host.working and job is not None and job.running:
                return self.confirm(
                    f"{job.name} is running",
                    f"'{job.name}' has not finished. Quitting stops it; the case keeps what its "
                    "last finished step made.\n\nQuit anyway?",
                )
        return True

    def closeEvent(self, e) -> None:
        if not self._closing_ok and not self._may_close():
            e.ignore()
            return
        self._closing_ok = True
        self.save_settings()
        try:
            self.c.save_now()
        except Exception as exc:  # closing must not fail; the autosave of the last step remains
            log.warning("final save failed: %s", exc)
        self.printing.shutdown()
        self.pacs.shutdown()
        self.c.shutdown()
        if getattr(self, "_monitor", None) is not None:
            self._monitor.close()
        self.panels["validate"].close_plotter()
        self.view3d.close_plotter()
        super().closeEvent(e)
