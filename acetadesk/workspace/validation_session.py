"""The Validate step's work, without Qt: load the printed model, register and measure, record, report.

`ValidationSession` holds what one sitting of the step has beside the saved `ValidationState` (the
printed model's surface as loaded, the last result, the landmark residuals). Its `plan_*` methods
gather what a job needs on the calling thread and return an object whose `run(task)` may run on a
job thread (it starts the child process of `acetadesk.tasks.validate_tasks` and reads the meshes);
`loaded` and `finished` take the outcome back, change the state and record the step in the case.
The Validate tab only collects its widgets' values, starts the jobs and shows the outcome.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.errors import AcetaDeskError
from acetadesk.base.progress import Task
from acetadesk.workspace.validation import ValidationState


class ValidationInputError(AcetaDeskError):
    """What the Validate step needs is missing (a printed model, a shell, landmark pairs)."""


Scratch = Callable[[str, str], Path]
"""`scratch(name, suffix)`: a fresh path in the session's scratch folder."""


@dataclass
class PrintedLoad:
    """Loading the printed model (a CT thresholded and filtered, or a scan as it is)."""

    printed: str
    out: str
    filter_parameters: dict[str, Any]

    def run(self, task: Task) -> tuple[dict[str, Any], Any]:
        """In a child process; the surface is read here, off the UI thread."""
        import pyvista as pv

        from acetadesk.base.processes import run_in_process
        from acetadesk.tasks.validate_tasks import load_printed_surface

        info = run_in_process(
            load_printed_surface,
            task,
            printed=self.printed,
            filter_parameters=self.filter_parameters,
            out=self.out,
        )
        return info, pv.read(info["surface"])


@dataclass
class PlannedValidation:
    """One registration and measurement, with everything it needs gathered on the UI thread."""

    planned: Path
    write_planned: Callable[[], None]
    printed: str
    surface: dict[str, Any] | None
    pairs: tuple[np.ndarray, np.ndarray] | None
    tolerance_mm: float
    refine: bool
    filter_parameters: dict[str, Any]
    report_dir: str
    surface_out: str
    case_label: str
    landmark_revision: int
    started: float = field(default_factory=time.time)

    def run(self, task: Task) -> dict[str, Any]:
        """In a child process; the result's meshes are read here, off the UI thread."""
        import pyvista as pv

        from acetadesk.base.processes import run_in_process
        from acetadesk.tasks.validate_tasks import validate_in_tab

        self.write_planned()  # a big shell's STL takes a moment: not on the UI thread
        res = run_in_process(
            validate_in_tab,
            task,
            planned=str(self.planned),
            printed=self.printed,
            surface=self.surface,
            landmarks_planned=self.pairs[0].tolist() if self.pairs is not None else None,
            landmarks_printed=self.pairs[1].tolist() if self.pairs is not None else None,
            refine=self.refine,
            tolerance_mm=self.tolerance_mm,
            filter_parameters=self.filter_parameters,
            report_dir=self.report_dir,
            case_label=self.case_label,
            surface_out=self.surface_out,
        )
        # the distance-coloured shell (point data 'distance_mm', normals) and, when the job
        # loaded the print, its surface
        res["distance_polydata"] = pv.read(res["display_mesh"])
        if self.surface is None:
            res["printed_polydata"] = pv.read(res["surface"]["surface"])
        return res


class ValidationSession:
    """One sitting of the Validate step (`state` is what the case saves of it)."""

    def __init__(self, state: ValidationState) -> None:
        self.state = state
        self.printed_surface: dict[str, Any] | None = None  # what load_printed_surface returned
        self.printed_path: str | None = state.printed_path  # the path that surface came from
        self.result: dict[str, Any] | None = None
        self.residuals: list | None = None
        self.residual_revision: int | None = None
        self._planned_file: tuple[int, Path] | None = None  # (id of the shell, its STL)

    # --- the printed model -------------------------------------------------------------------------
    @staticmethod
    def printed_choice(text: str) -> str:
        """The printed model the user named, checked to exist."""
        printed = text.strip()
        if not printed or not Path(printed).exists():
            raise ValidationInputError("Choose the printed model's CT or surface scan first.")
        return printed

    def plan_load(self, text: str, scratch: Scratch, filter_parameters: dict[str, Any]) -> PrintedLoad:
        """Loading the model named by `text` (raises with the sentence when there is none)."""
        printed = self.printed_choice(text)
        return PrintedLoad(printed, str(scratch("printed", ".vtp")), dict(filter_parameters))

    def loaded(self, printed: str, info: dict[str, Any]) -> str | None:
        """The printed model is loaded; a message when its landmarks had to go (another model)."""
        new = self.printed_path is not None and printed != self.printed_path
        self.printed_surface, self.printed_path = info, printed
        if new and self.state.landmarks.counts()["printed"]:
            self.state.landmarks.clear("printed")
            return "Another printed model: its landmarks were cleared"
        return None

    # --- registration and measurement ----------------------------------------------------------------
    def landmark_pairs(self, text: str) -> tuple[np.ndarray, np.ndarray]:
        """The complete landmark pairs, checked against the model named now."""
        pairs = self.state.landmarks.check()
        if self.printed_path is not None and text.strip() != self.printed_path:
            raise ValidationInputError(
                f"The landmarks were placed on {Path(self.printed_path).name}, not on the model "
                "named now; press Load to show that one (its landmarks start afresh)."
            )
        return pairs

    def _planned_stl(self, shell: Any, scratch: Scratch) -> tuple[Path, Callable[[], None]]:
        cached = self._planned_file
        if cached is not None and cached[0] == id(shell) and cached[1].is_file():
            return cached[1], lambda: None
        path = scratch("planned_shell", ".stl")
        self._planned_file = (id(shell), path)

        def write() -> None:
            from acetadesk.surface.mesh import write_mesh

            if not path.is_file():
                write_mesh(shell, path)

        return path, write

    def plan_validation(
        self,
        ws: Any,
        text: str,
        scratch: Scratch,
        pairs: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> PlannedValidation:
        """Register (landmark pairs, or automatically when None) and measure: what the job needs."""
        if "shell" not in ws.models or ws.case is None:
            raise ValidationInputError("There is no planned shell: make the shell first.")
        printed = text.strip()
        surface = self.printed_surface if printed == self.printed_path else None
        if surface is None:
            printed = self.printed_choice(text)
        planned, write = self._planned_stl(ws.models["shell"], scratch)
        return PlannedValidation(
            planned=planned,
            write_planned=write,
            printed=printed,
            surface=surface,
            pairs=pairs,
            tolerance_mm=float(self.state.tolerance_mm),
            refine=bool(self.state.refine),
            filter_parameters=ws.filter_parameters.as_dict(),
            report_dir=str(scratch("validation", "")),
            surface_out=str(scratch("printed", ".vtp")),
            case_label=ws.case.label,
            landmark_revision=self.state.landmarks.revision,
        )

    def finished(self, ws: Any, planned: PlannedValidation, res: dict[str, Any]) -> None:
        """Take a validation's result: the state, the case's record, the landmark residuals."""
        self.result = res
        s = res["summary"]
        self.state.last_result = s
        if ws.case is not None:
            ws.case.record_step(
                "validate",
                planned.started,
                {
                    "tolerance_mm": planned.tolerance_mm,
                    "printed": Path(planned.printed).name,
                    "method": s.get("method"),
                    "landmark_pairs": 0 if planned.pairs is None else len(planned.pairs[0]),
                    "refine": planned.refine,
                },
                {k: s.get(k) for k in ("mad_mm", "max_mm", "registration_rms_mm", "passed")},
            )
        matrix = np.asarray(res["matrix"], dtype=float)
        if planned.pairs is not None and planned.landmark_revision == self.state.landmarks.revision:
            self.residuals = self.state.landmarks.residuals(matrix)
            self.residual_revision = planned.landmark_revision
        else:
            self.residuals, self.residual_revision = None, None

    def current_residuals(self) -> list | None:
        """The residual of each pair, while the pairs are those registered."""
        return self.residuals if self.residual_revision == self.state.landmarks.revision else None

    def colour_range(self) -> tuple[float, float]:
        """The distance colours' range: the colour runs out where the tolerance does."""
        lim = float(self.state.tolerance_mm)
        signed = bool((self.result or {}).get("summary", {}).get("signed"))
        return (-lim, lim) if signed else (0.0, lim)

    def save_report(self, folder: str | Path, label: str) -> Path | None:
        """Copy the last validation's report folder into `folder`; the copy (None: no result)."""
        if not self.result:
            return None
        src = Path(self.result.get("report_dir") or Path(self.result["report"]).parent)
        dest = Path(folder) / f"validation-{label}-{time.strftime('%Y%m%d-%H%M%S')}"
        try:
            shutil.copytree(src, dest)
        except OSError as exc:
            raise ValidationInputError(f"Could not copy the report to {folder}: {exc}.") from exc
        return dest


SUMMARY = (
    ("registration_rms_mm", "Registration RMS", "mm"),
    ("n", "Vertices N", ""),
    ("mad_mm", "MAD", "mm"),
    ("std_mm", "STD", "mm"),
    ("max_mm", "MAX", "mm"),
    ("p95_mm", "95th percentile", "mm"),
    ("within_tolerance", "Within tolerance", "%"),
)
"""The result's numbers in the order the tab lists them: key, title, unit."""


def summary_lines(res: dict[str, Any]) -> list[str]:
    """The result as the lines the Validate tab shows (the paper's Table 2 numbers, the method)."""
    s = res["summary"]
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
    reg = res.get("registration") or {}
    if reg.get("n_landmarks"):
        text = f"Landmarks: {reg['n_landmarks']} pairs, RMS {float(reg['landmark_rms_mm']):.2f} mm"
        if reg.get("landmark_rms_final_mm") is not None:
            text += f" ({float(reg['landmark_rms_final_mm']):.2f} mm after ICP)"
        lines.append(text)
    if "rotation_deg" in res:
        t = np.asarray(res["matrix"], dtype=float)[:3, 3]
        lines.append(
            f"Print moved onto the plan: {float(res['rotation_deg']):.1f}° and "
            f"({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm"
        )
    return lines
