"""The Validate tab's long tasks, run in a child process (`acetadesk.base.processes`); no Qt here.

`load_printed_surface`: the printed model as the validation sees it (a CT thresholded with the PLA
band and filtered with the case's parameters, or a surface scan as it is), written to a VTP with
normals for the views. `validate_in_tab`: the registration (landmark pairs, optionally refined by
ICP, or automatic) and the distances through `acetadesk.validation.validate`, the report, and what
the tab shows. Both return small picklable dicts (paths, numbers, lists).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from acetadesk.base.progress import Task


def _with_normals(pd):
    """Point normals for smooth shading, computed here so that the window need not."""
    return pd.compute_normals(
        cell_normals=False,
        point_normals=True,
        split_vertices=False,
        consistent_normals=False,
        auto_orient_normals=False,
    )


def load_printed_surface(
    task: Task, printed: str, filter_parameters: dict | None, out: str
) -> dict[str, Any]:
    """Load the printed model, make its surface (CT: PLA band and the case's filter), write `out` (VTP)."""
    from acetadesk.imaging.volume import Volume
    from acetadesk.validation import load_printed
    from acetadesk.validation.pipeline import PLA_PRINT_BAND, printed_surface_from_ct

    task.report("Loading the printed model", 0.0)
    model = load_printed(printed, task)
    used = None
    if isinstance(model, Volume):
        mesh, used = printed_surface_from_ct(model, PLA_PRINT_BAND, filter_parameters, True, task)
        source = "ct"
    else:
        mesh, source = model.oriented_outward(), "mesh"
    task.report("Writing the printed surface", 0.5)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    _with_normals(mesh.to_polydata()).save(out)
    task.report("Writing the printed surface", 1.0)
    return {
        "surface": str(out),
        "source": source,
        "filter_parameters": used,
        "vertices": int(mesh.n_vertices),
        "faces": len(mesh.faces),
        "name": Path(printed).name,
    }


def validate_in_tab(
    task: Task,
    planned: str,
    printed: str,
    surface: dict | None,
    landmarks_planned: list | None,
    landmarks_printed: list | None,
    refine: bool,
    tolerance_mm: float,
    filter_parameters: dict | None,
    report_dir: str,
    case_label: str,
    surface_out: str,
) -> dict[str, Any]:
    """Register the print to the plan (landmark pairs, or automatically), measure, write the report.

    `surface` is what `load_printed_surface` returned (None: load `printed` first, into
    `surface_out`). Returns the summary, the registration (matrix printed -> planned), the
    histogram, the report's and the distance-coloured shell's files, and the printed surface.
    """
    from acetadesk.surface.mesh import read_mesh
    from acetadesk.validation import ValidationSettings, load_mesh, validate
    from acetadesk.validation.report import MESH_NAME, write_report

    if surface is None:
        surface = load_printed_surface(task, printed, filter_parameters, surface_out)
    plan = read_mesh(planned)
    print_mesh = load_mesh(surface["surface"])
    pairs = None
    if landmarks_planned is not None and landmarks_printed is not None:
        pairs = (
            np.asarray(landmarks_planned, float).reshape(-1, 3),
            np.asarray(landmarks_printed, float).reshape(-1, 3),
        )
    settings = ValidationSettings(tolerance_mm=tolerance_mm, refine=refine or pairs is None)
    result = validate(plan, print_mesh, landmarks=pairs, settings=settings, task=task)
    result.printed_source = surface["source"]  # the surface came from a CT when it did
    result.filter_parameters = surface.get("filter_parameters")
    inputs: dict[str, Any] = {"printed": surface.get("name", Path(printed).name)}
    if pairs is not None:
        inputs["landmarks_planned_mm"] = pairs[0].tolist()
        inputs["landmarks_printed_mm"] = pairs[1].tolist()
    task.report("Writing the report", 0.0)
    html = write_report(result, report_dir, case=case_label, inputs=inputs)
    display = str(Path(report_dir).with_suffix(".display.vtp"))  # beside the report, not in it
    _with_normals(result.planned_polydata()).save(display)
    d = np.asarray(result.distances_mm, dtype=float)
    counts, edges = np.histogram(d, bins=40)
    reg = result.registration
    return {
        "summary": result.summary(),
        "registration": reg.to_dict(),
        "matrix": reg.matrix.tolist(),
        "rotation_deg": reg.rotation_deg,
        "report": str(html),
        "report_dir": str(report_dir),
        "mesh": str(Path(report_dir) / MESH_NAME),
        "display_mesh": display,  # the same with normals, for the views
        "histogram": {"counts": counts.tolist(), "edges": edges.tolist()},
        "surface": surface,
        "timings_s": result.timings_s,
    }
