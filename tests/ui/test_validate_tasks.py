"""The Validate tab's child-process tasks, called directly (no Qt, no child): a CT of the print, a scan."""

from __future__ import annotations

import numpy as np
import pyvista as pv

from acetadesk.base.progress import Task
from acetadesk.validation.geometry import apply_matrix
from acetadesk.validation.synthetic import cup_shell, printed_ct
from tests.validation.conftest import motion, motion_error

from .conftest import fast_filter_parameters

MOTION = motion((0.2, 0.9, -0.3), 20.0, (-4.0, 6.0, 2.5))


def test_a_ct_of_the_print_is_segmented_filtered_and_written_for_the_views(tmp_path):
    from acetadesk.imaging.files import write_volume_file
    from acetadesk.tasks.validate_tasks import load_printed_surface

    # a thick-walled cup, so that the coarse test parameters of the filter keep it
    ct = printed_ct(cup_shell(thickness_mm=3.0), spacing_mm=0.6, seed=1)
    path = write_volume_file(ct, tmp_path / "print_ct.nrrd")
    stages: list[str] = []
    params = fast_filter_parameters().as_dict()
    info = load_printed_surface(
        Task(lambda s, f: stages.append(s)), str(path), params, str(tmp_path / "surface.vtp")
    )
    assert info["source"] == "ct" and info["filter_parameters"]["resolution_mm"] == 1.5
    assert info["vertices"] > 1000 and info["name"] == "print_ct.nrrd"
    assert {"Segmenting the print", "Extracting the printed surface", "shrinkwrap"} <= set(stages)
    surface = pv.read(info["surface"])
    assert surface.n_points == info["vertices"] and "Normals" in surface.point_data


def test_validate_in_tab_with_landmarks_loads_the_scan_and_writes_the_report(tmp_path):
    from acetadesk.tasks.validate_tasks import validate_in_tab

    plan = cup_shell()
    planned = tmp_path / "planned.stl"
    plan.to_polydata().save(planned)
    scan = plan.transformed(MOTION).to_polydata()
    scan_path = tmp_path / "scan.ply"
    scan.save(scan_path)
    idx = [0, 1500, 3000, 4500, 6000]
    lm_a = plan.vertices[idx]
    lm_b = apply_matrix(MOTION, lm_a)
    res = validate_in_tab(
        Task(),
        planned=str(planned),
        printed=str(scan_path),
        surface=None,
        landmarks_planned=lm_a.tolist(),
        landmarks_printed=lm_b.tolist(),
        refine=False,
        tolerance_mm=1.0,
        filter_parameters=None,
        report_dir=str(tmp_path / "report"),
        case_label="Case_tasks",
        surface_out=str(tmp_path / "printed.vtp"),
    )
    s = res["summary"]
    assert s["method"] == "landmarks" and s["passed"] and s["printed_source"] == "mesh"
    assert res["surface"]["source"] == "mesh" and (tmp_path / "printed.vtp").is_file()
    rot, shift = motion_error(np.asarray(res["matrix"]), MOTION, plan.vertices.mean(axis=0))
    assert rot < 1e-3 and shift < 1e-3  # exact pairs (the PLY keeps float32)
    assert abs(res["rotation_deg"] - 20.0) < 1e-3
    assert res["registration"]["n_landmarks"] == 5
    assert sum(res["histogram"]["counts"]) == plan.n_vertices
    assert (tmp_path / "report" / "report.html").is_file() and pv.read(res["mesh"]).n_points
