"""Step 7, Validate: compare the CT (or a surface scan) of the printed model with the planned shell.

First version on `acetadesk.validation.validate`: automatic alignment (principal axes, then ICP),
the numbers of the paper's Table 2, pass/fail against a tolerance, the histogram, the planned
shell coloured by distance in the 3D view, and the HTML report. Picking landmark pairs by clicking
is not here yet (the core accepts landmark files; `acetadesk validate --landmarks-...`).
"""

from __future__ import annotations

import time
from pathlib import Path

import pyqtgraph as pg
from PySide6.QtCore import QUrl
from PySide6.QtGui import QDesktopServices
from PySide6.QtWidgets import QDoubleSpinBox, QFileDialog, QLabel, QLineEdit, QVBoxLayout, QWidget

from acetadesk.ui.widgets import button, group, note, row

SUMMARY = (
    ("registration_rms_mm", "Registration RMS", "mm"),
    ("n", "Vertices N", ""),
    ("mad_mm", "MAD", "mm"),
    ("std_mm", "STD", "mm"),
    ("max_mm", "MAX", "mm"),
    ("p95_mm", "95th percentile", "mm"),
    ("within_tolerance", "Within tolerance", "%"),
)


def validation_available() -> bool:
    """True when the core offers `validate(...)` (the validation package is installed)."""
    try:
        from acetadesk.validation import validate  # noqa: F401
    except ImportError:
        return False
    return True


class ValidatePanel(QWidget):
    """Measure how far the print is from the plan."""

    def __init__(self, controller, show_validation, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.c = controller
        self.show_validation = show_validation
        self.setObjectName("panel_validate")
        self.result: dict | None = None
        lay = QVBoxLayout(self)
        box, bl = group(
            "Printed model",
            "Its CT (DICOM folder or volume file: PLA -900..-200 HU, re-filtered "
            "with this case's parameters) or a surface scan (STL, PLY, OBJ)",
        )
        self.path = QLineEdit()
        self.path.setObjectName("validate_path")
        self.path.setPlaceholderText("CT folder, volume file or surface scan of the print")
        pick_file = button("File...", "Choose a volume file or a surface scan")
        pick_dir = button("Folder...", "Choose a DICOM folder")
        pick_file.clicked.connect(self._pick_file)
        pick_dir.clicked.connect(self._pick_dir)
        bl.addWidget(self.path)
        bl.addWidget(row(pick_file, pick_dir, stretch=True))
        self.tolerance = QDoubleSpinBox(decimals=2, minimum=0.05, maximum=10, value=1.0, suffix=" mm")
        self.tolerance.setToolTip("The print passes when enough of the surface lies within this distance")
        bl.addWidget(row(QLabel("Tolerance"), self.tolerance, stretch=True))
        self.run = button(
            "Align automatically and measure",
            "Principal axes and ICP, then the distance of every planned vertex to the print",
            name="button_validate",
        )
        self.run.clicked.connect(self._run)
        bl.addWidget(self.run)
        bl.addWidget(
            note(
                "Landmark picking on the two models is not in this version; use landmark files "
                "with `acetadesk validate` for a landmark registration."
            )
        )
        lay.addWidget(box)

        box, bl = group("Result")
        self.verdict = QLabel("Not validated yet.")
        self.verdict.setObjectName("validate_verdict")
        self.verdict.setWordWrap(True)
        bl.addWidget(self.verdict)
        self.numbers = QLabel("")
        self.numbers.setObjectName("validate_numbers")
        bl.addWidget(self.numbers)
        self.hist = pg.PlotWidget(background="w")
        self.hist.setMinimumHeight(130)
        self.hist.setMaximumHeight(170)
        self.hist.getAxis("bottom").setLabel("distance (mm)")
        for axis in ("left", "bottom"):
            self.hist.getAxis(axis).enableAutoSIPrefix(False)
        self.hist.setMouseEnabled(False, False)
        bl.addWidget(self.hist)
        self.open_report = button("Open the report", "The HTML report with the Table 2 row and pictures")
        self.open_report.setEnabled(False)
        self.open_report.clicked.connect(self._open_report)
        bl.addWidget(self.open_report)
        lay.addWidget(box)
        lay.addStretch(1)

    def _pick_file(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self,
            "Printed model",
            "",
            "Scans and CTs (*.stl *.ply *.obj *.vtp *.nii *.nii.gz *.nrrd *.mha);;All files (*)",
        )
        if path:
            self.path.setText(path)

    def _pick_dir(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "DICOM folder of the printed model's CT")
        if path:
            self.path.setText(path)

    def _run(self) -> None:
        from acetadesk.processes import run_in_process
        from acetadesk.surface.mesh import write_mesh

        c = self.c
        printed = self.path.text().strip()
        if "shell" not in c.models or c.case is None:
            c.failed.emit("Validate", "There is no planned shell: make the shell first.", "")
            return
        if not printed or not Path(printed).exists():
            c.failed.emit("Validate", "Choose the printed model's CT or surface scan first.", "")
            return
        planned = c._work / "planned_shell.stl"
        write_mesh(c.models["shell"], planned)
        report_dir = str(c._work / f"validation-{int(time.time())}")
        tol = float(self.tolerance.value())
        params = c.filter_parameters.as_dict()
        label = c.case.label
        started = time.time()

        def job(task):
            return run_in_process(
                "acetadesk.app_tasks:validate_print",
                task,
                planned=str(planned),
                printed=printed,
                tolerance_mm=tol,
                filter_parameters=params,
                report_dir=report_dir,
                case_label=label,
            )

        def done(res: dict) -> None:
            import pyvista as pv

            self.result = res
            s = res["summary"]
            c.case.record_step(
                "validate",
                started,
                {"tolerance_mm": tol, "printed": Path(printed).name},
                {k: s.get(k) for k in ("mad_mm", "max_mm", "registration_rms_mm", "passed")},
            )
            c.schedule_autosave()
            self.show_result(res)
            mesh = pv.read(res["mesh"])  # keeps its point data 'distance_mm'
            lim = tol  # the colour runs out where the tolerance does
            self.show_validation(mesh, (-lim, lim) if s.get("signed") else (0.0, lim))

        c.run_job("Validation", job, done)

    def show_result(self, res: dict) -> None:
        """Show the numbers, the verdict and the histogram."""
        s = res["summary"]
        ok = bool(s.get("passed"))
        self.verdict.setText(("PASS: " if ok else "FAIL: ") + str(s.get("verdict", "")))
        self.verdict.setStyleSheet(f"font-weight: bold; color: {'#1a7f37' if ok else '#c00'};")
        lines = []
        for key, title, unit in SUMMARY:
            v = s.get(key)
            if v is None:
                continue
            if unit == "%":
                lines.append(f"{title}: {100 * float(v):.1f} %")
            elif key == "n":
                lines.append(f"{title}: {int(v):,}")
            else:
                lines.append(f"{title}: {float(v):.2f} {unit}")
        lines.append(f"Method: {s.get('method', '')}")
        self.numbers.setText("\n".join(lines))
        h = res["histogram"]
        self.hist.clear()
        edges = h["edges"]
        self.hist.addItem(
            pg.BarGraphItem(x0=edges[:-1], x1=edges[1:], height=h["counts"], brush=pg.mkBrush("#5b8bd6"))
        )
        self.open_report.setEnabled(True)

    def _open_report(self) -> None:
        if self.result:
            QDesktopServices.openUrl(QUrl.fromLocalFile(self.result["report"]))
