"""`acetadesk validate` / `validate-cohort` end to end on files, the report, and no Qt, no display."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from acetadesk.base.errors import MeshError
from acetadesk.cli import main
from acetadesk.validation.geometry import apply_matrix
from acetadesk.validation.landmarks import Landmarks, write_landmarks_json

from .conftest import motion


@pytest.fixture(scope="module")
def case_files(tmp_path_factory, truth):
    d = tmp_path_factory.mktemp("case")
    pose = motion((0.2, 1.0, -0.3), 60.0, (-20.0, 15.0, 7.0))
    truth.planned.to_polydata().save(str(d / "planned.stl"))
    truth.scanned(pose).to_polydata().save(str(d / "printed.stl"))
    rng = np.random.default_rng(2)
    lm = truth.planned.vertices[rng.choice(truth.planned.n_vertices, 10, replace=False)]
    # planned landmarks as a legacy Slicer fcsv in RAS, printed ones as a plain LPS JSON list
    lines = [
        "# Markups fiducial file version = 4.4",
        "# CoordinateSystem = 0",
        "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID",
    ]
    lines += [f"n{i},{-x},{-y},{z},0,0,0,1,1,1,0,F-{i},," for i, (x, y, z) in enumerate(lm)]
    (d / "planned.fcsv").write_text("\n".join(lines) + "\n")
    write_landmarks_json(d / "printed.json", Landmarks(apply_matrix(pose, lm)))
    return d


def _run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_validate_json_and_report(case_files, capsys, artifacts_dir):
    report = case_files / "report_case1"
    code, out, _ = _run(
        capsys,
        [
            "validate",
            "--planned",
            str(case_files / "planned.stl"),
            "--printed",
            str(case_files / "printed.stl"),
            "--landmarks-planned",
            str(case_files / "planned.fcsv"),
            "--landmarks-printed",
            str(case_files / "printed.json"),
            "--report",
            str(report),
            "--json",
        ],
    )
    assert code == 0
    doc = json.loads(out)
    for key in (
        "registration_rms_mm",
        "method",
        "n",
        "mad_mm",
        "std_mm",
        "max_mm",
        "p95_mm",
        "p99_mm",
        "within_tolerance",
        "passed",
    ):
        assert key in doc
    assert doc["method"] == "landmarks+icp" and doc["passed"] is True
    assert doc["n"] == 12802 and doc["mad_mm"] < 0.1 and doc["max_mm"] > 1.0
    assert doc["registration_rms_mm"] < 0.1  # the exact landmarks fit, then ICP on the surfaces
    page = (report / "report.html").read_text()
    assert f"{doc['mad_mm']:.2f}" in page and "RMS error registration" in page
    assert "data:image/png;base64," in page
    # printed rounded (mm to 4 decimals, shares to 6: no 0.9999999999999999), stored in full
    for key, value in doc.items():
        if isinstance(value, float):
            assert value == round(value, 4 if key.endswith("_mm") else 6), (key, value)
    stored = json.loads((report / "validation.json").read_text())
    assert stored["summary"]["mad_mm"] == pytest.approx(doc["mad_mm"], abs=5e-5)
    with (report / "validation.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and float(rows[0]["max_mm"]) == pytest.approx(doc["max_mm"], abs=5e-5)
    img = imread(report / "distance_views.png")
    assert img.shape[1] > 1000 and img[..., :3].std() > 0.05  # a picture, not a blank canvas
    assert (report / "planned_distance.vtp").stat().st_size > 10_000
    for name in ("distance_views.png", "distance_histogram.png", "report.html"):
        (artifacts_dir / f"validation_{name}").write_bytes((report / name).read_bytes())


def test_tight_tolerance_fails_with_exit_status_1(case_files, capsys):
    code, out, _ = _run(
        capsys,
        [
            "validate",
            "--planned",
            str(case_files / "planned.stl"),
            "--printed",
            str(case_files / "printed.stl"),
            "--landmarks-planned",
            str(case_files / "planned.fcsv"),
            "--landmarks-printed",
            str(case_files / "printed.json"),
            "--tolerance",
            "0.05",
            "--report",
            str(case_files / "report_case2"),
        ],
    )
    assert code == 1
    assert "Failed:" in out and "mm LPS" in out and "MAD" in out


def test_cohort_table(case_files, capsys, tmp_path):
    for name in ("report_case1", "report_case2"):
        if not (case_files / name / "validation.json").exists():
            pytest.skip("needs the two reports of the tests above")
    code, out, _ = _run(
        capsys,
        [
            "validate-cohort",
            str(case_files / "report_case1"),
            str(case_files / "report_case2"),
            "--out",
            str(tmp_path),
        ],
    )
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0].split()[0] == "Model" and len(lines) == 3
    assert "report_case1" in lines[1] and "NO" in lines[2]
    doc = json.loads((tmp_path / "cohort.json").read_text())
    assert doc["summary"]["cases"] == 2 and doc["summary"]["passed"] == 1
    assert "<table>" in (tmp_path / "cohort.html").read_text()


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--landmarks-planned", "X"], "both --landmarks-planned"),
        (["--landmarks-planned", "{d}/two.json", "--landmarks-printed", "{d}/two.json"], "at least 3"),
        (["--landmarks-planned", "{d}/line.json", "--landmarks-printed", "{d}/line.json"], "one line"),
        (["--no-refine"], "give landmark files"),
        (["--tolerance", "-1"], "--tolerance must be a positive number (got -1)"),
        (["--tolerance", "nan"], "--tolerance must be a finite number (got nan)"),
        (["--min-within", "1.5"], "--min-within is a share of the surface"),
        (["--min-within", "nan"], "--min-within must be a finite number (got nan)"),
        (["--pla-lower-hu=-inf"], "--pla-lower-hu must be a finite number (got -inf)"),
        (["--pla-lower-hu", "-200", "--pla-upper-hu", "-900"], "--pla-upper-hu must be above --pla-lower-hu"),
    ],
)
def test_user_mistakes_are_one_line_errors(case_files, capsys, extra, match):
    (case_files / "two.json").write_text(json.dumps([[0, 0, 0], [10, 0, 0]]))
    (case_files / "line.json").write_text(json.dumps([[i, 2 * i, 0] for i in range(5)]))
    argv = [
        "validate",
        "--planned",
        str(case_files / "planned.stl"),
        "--printed",
        str(case_files / "printed.stl"),
    ]
    code, _, err = _run(capsys, argv + [a.format(d=case_files) for a in extra])
    assert code == 2
    assert match in err and len(err.strip().splitlines()) == 1


def test_a_text_file_named_stl_is_one_line_without_vtk_noise(case_files, tmp_path):
    fake = tmp_path / "fake.stl"
    fake.write_text("this is not a mesh\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acetadesk",
            "validate",
            "--planned",
            str(fake),
            "--printed",
            str(case_files / "printed.stl"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert proc.returncode == 2
    assert proc.stderr == (
        "acetadesk: fake.stl is not an STL model (19 bytes, shorter than an STL header); "
        "export the model again.\n"
    )  # no vtkSTLReader lines, no UserWarning (the one model reader's words since issue 12)
    assert proc.stdout == ""


def test_quiet_vtk_restores_vtk_output(tmp_path):
    from vtkmodules.vtkCommonCore import vtkObject, vtkOutputWindow

    from acetadesk.validation.geometry import load_mesh

    window, display = vtkOutputWindow.GetInstance(), vtkObject.GetGlobalWarningDisplay()
    (tmp_path / "empty.ply").write_bytes(b"ply\nformat nonsense\nend_header\n")  # VTK gets to read it
    with pytest.raises(MeshError, match=r"empty\.ply (holds no (faces|triangles)|could not be read)"):
        load_mesh(tmp_path / "empty.ply")
    assert vtkOutputWindow.GetInstance() is window and vtkObject.GetGlobalWarningDisplay() == display


def test_missing_printed_file(case_files, capsys):
    code, _, err = _run(
        capsys,
        [
            "validate",
            "--planned",
            str(case_files / "planned.stl"),
            "--printed",
            str(case_files / "nothing.stl"),
        ],
    )
    assert code == 2 and "Nothing at" in err


def test_report_headless_and_without_qt(case_files, tmp_path):
    """The core and the report run with no display and never import Qt."""
    script = f"""
import sys
from acetadesk.validation.geometry import load_mesh
from acetadesk.validation.pipeline import validate
from acetadesk.validation.report import write_report
import acetadesk.commands.validation_cmds
plan = load_mesh(r"{case_files / "planned.stl"}")
res = validate(plan, plan)
write_report(res, r"{tmp_path / "r"}")
qt = sorted(m for m in sys.modules if m.split('.')[0] in ('PySide6', 'PyQt5', 'PyQt6', 'pyvistaqt'))
print("QT", qt)
"""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    out = subprocess.run(
        [sys.executable, "-c", script],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert out.returncode == 0, out.stderr
    assert "QT []" in out.stdout
    assert (tmp_path / "r" / "distance_views.png").stat().st_size > 20_000


def test_validate_a_printed_ct_file(truth, tmp_path, capsys):
    import SimpleITK as sitk

    from acetadesk.validation.synthetic import printed_ct

    pose = motion((0.0, 1.0, 0.2), 25.0, (3.0, -4.0, 9.0))
    sitk.WriteImage(printed_ct(truth.scanned(pose), 0.4, seed=1).to_sitk(), str(tmp_path / "print_ct.nii.gz"))
    truth.planned.to_polydata().save(str(tmp_path / "planned.stl"))
    code, out, _ = _run(
        capsys,
        [
            "validate",
            "--planned",
            str(tmp_path / "planned.stl"),
            "--printed",
            str(tmp_path / "print_ct.nii.gz"),
            "--no-refilter",
            "--json",
        ],
    )
    doc = json.loads(out)
    assert code == 0 and doc["printed_source"] == "ct" and doc["method"] == "principal-axes+icp"
    assert abs(doc["mad_mm"] - float(np.abs(truth.distances).mean())) < 0.2
