"""One model reader for every command (issue 12): degenerate and damaged models are refused the same
way by `validate` as by the reader `slice` and `estimate` are to call; wrong pairings fail."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import pyvista as pv

from acetadesk.base.errors import MeshError
from acetadesk.cli import main


def _cube(size_mm: float, centre=(0.0, 0.0, 0.0)) -> pv.PolyData:
    return pv.Cube(center=centre, x_length=size_mm, y_length=size_mm, z_length=size_mm).triangulate().clean()


def _binary_stl(path, triangles: np.ndarray, count: int | None = None) -> None:
    """A binary STL of (F, 3, 3) triangles whose header counts `count` (default: the truth)."""
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", len(triangles) if count is None else count))
        fh.writelines(
            struct.pack("<12fH", 0, 0, 0, *np.asarray(tri, np.float32).ravel(), 0) for tri in triangles
        )


def _degenerate(tmp_path, kind: str):
    path = tmp_path / f"{kind}.stl"
    if kind == "one-triangle":  # tilted: its bounding box has depth on every axis
        _binary_stl(path, np.array([[[0, 0, 0], [10, 0, 3], [0, 10, 7]]], float))
    elif kind == "tilted-sheet":  # an open flat sheet of many triangles, at an angle to the axes
        sheet = pv.Plane(i_size=30, j_size=20, i_resolution=10, j_resolution=10, direction=(1, 2, 3))
        sheet = sheet.triangulate()
        _binary_stl(path, np.asarray(sheet.points)[sheet.faces.reshape(-1, 4)[:, 1:]])
    elif kind == "count-below-file":
        m = _cube(10.0)
        _binary_stl(path, np.asarray(m.points)[m.faces.reshape(-1, 4)[:, 1:]], count=1)
    elif kind == "flat":  # a closed but flat model (a box of zero height): no volume
        m = _cube(10.0)
        pts = np.asarray(m.points).copy()
        pts[:, 2] = 0.0
        m.points = pts
        _binary_stl(path, np.asarray(m.points)[m.faces.reshape(-1, 4)[:, 1:]])
    elif kind == "micrometre":
        _cube(0.001).save(str(path))
    elif kind == "nan-vertex":
        m = _cube(10.0)
        tris = np.asarray(m.points)[m.faces.reshape(-1, 4)[:, 1:]].copy()
        tris[3, 1, 0] = np.nan
        _binary_stl(path, tris)
    elif kind == "count-exceeds-file":
        m = _cube(10.0)
        _binary_stl(path, np.asarray(m.points)[m.faces.reshape(-1, 4)[:, 1:]], count=5000)
    elif kind == "tiny-volume":  # a closed 0.5 mm cube: 0.125 mm3
        _cube(0.5).save(str(path))
    return path


KINDS = {
    "one-triangle": r"no printable volume",
    "tilted-sheet": r"no printable volume: it is .* micrometres thin",
    "count-below-file": r"damaged: its header counts 1 triangles but the file holds 12",
    "flat": r"no printable volume",
    "micrometre": r"no printable volume",
    "nan-vertex": r"not numbers \(NaN or infinite\)",
    "count-exceeds-file": r"cut short: its header counts 5,000 triangles but the file holds 12",
    "tiny-volume": r"no printable volume \(0\.125 mm3",
}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_reader_refuses_models_without_printable_volume_or_damaged(tmp_path, kind):
    from acetadesk.surface.mesh_files import read_model, read_model_trimesh

    path = _degenerate(tmp_path, kind)
    for reader in (read_model, read_model_trimesh):
        with pytest.raises(MeshError, match=KINDS[kind]):
            reader(path)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_validate_refuses_them_in_one_sentence_with_exit_2(tmp_path, capsys, kind):
    path = _degenerate(tmp_path, kind)
    good = tmp_path / "good.stl"
    pv.Sphere(radius=20.0).save(str(good))
    for planned, printed in ((path, good), (good, path)):
        assert main(["validate", "--planned", str(planned), "--printed", str(printed)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and path.name in err
        assert "Passed" not in err


def test_a_good_model_reads_the_same_through_both_readers(tmp_path):
    from acetadesk.surface.mesh_files import read_model, read_model_trimesh

    path = tmp_path / "ball.stl"
    pv.Sphere(radius=20.0, theta_resolution=24, phi_resolution=24).save(str(path))
    a, b = read_model(path), read_model_trimesh(path)
    assert a.n_points == len(b.vertices) and a.n_cells == len(b.faces)
    assert abs(b.volume - 4 / 3 * np.pi * 20**3) / (4 / 3 * np.pi * 20**3) < 0.03


# --- wrong pairings -------------------------------------------------------------------------------


def test_a_1_mm_cube_planned_against_a_40_mm_sphere_fails_with_the_sizes(tmp_path, capsys):
    planned, printed = tmp_path / "cube.stl", tmp_path / "ball.stl"
    _cube(1.2).save(str(planned))
    pv.Sphere(radius=20.0).save(str(printed))
    assert main(["validate", "--planned", str(planned), "--printed", str(printed)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "differ in size" in err and "not a print and its plan" in err


def test_a_plan_in_inches_is_named_as_a_unit_mix_up(tmp_path, capsys):
    planned, printed = tmp_path / "plan.stl", tmp_path / "ball.stl"
    pv.Sphere(radius=20.0 / 25.4).save(str(planned))
    pv.Sphere(radius=20.0).save(str(printed))
    assert main(["validate", "--planned", str(planned), "--printed", str(printed)]) == 2
    assert "inches" in capsys.readouterr().err


def test_a_print_holding_much_more_than_the_plan_fails(tmp_path, capsys):
    """The plan is a 20 mm ball; the 'print' is that ball inside a 24 mm one (size within 1.5x):
    every planned vertex lies on the print, but most of the print lies far from the plan."""
    planned, printed = tmp_path / "plan.stl", tmp_path / "print.stl"
    inner = pv.Sphere(radius=20.0, theta_resolution=40, phi_resolution=40)
    inner.save(str(planned))
    outer = pv.Sphere(radius=26.0, theta_resolution=40, phi_resolution=40)
    (inner + outer).save(str(printed))
    assert main(["validate", "--planned", str(planned), "--printed", str(printed)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "of the printed surface lies within" in err


def test_a_true_pair_still_passes(tmp_path, capsys):
    planned, printed = tmp_path / "plan.stl", tmp_path / "print.stl"
    pv.Sphere(radius=20.0, theta_resolution=40, phi_resolution=40).save(str(planned))
    pv.Sphere(radius=20.2, theta_resolution=36, phi_resolution=36, center=(5, -3, 2)).save(str(printed))
    assert main(["validate", "--planned", str(planned), "--printed", str(printed)]) == 0
    assert "pass" in capsys.readouterr().out.lower()


def test_a_report_folder_that_cannot_be_made_is_said_before_the_work(tmp_path, capsys, monkeypatch):
    import acetadesk.validation.pipeline as pipeline

    monkeypatch.setattr(pipeline, "load_printed", lambda *a, **k: pytest.fail("the print was read first"))
    ball = tmp_path / "ball.stl"
    pv.Sphere(radius=20.0).save(str(ball))
    report = tmp_path / "no" / "such" / "report"
    argv = ["validate", "--planned", str(ball), "--printed", str(ball), "--report", str(report)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err and not (tmp_path / "no").exists()


def test_a_report_is_written_whole_with_no_temporary_files_left(tmp_path, capsys):
    planned, printed = tmp_path / "plan.stl", tmp_path / "print.stl"
    pv.Sphere(radius=20.0, theta_resolution=40, phi_resolution=40).save(str(planned))
    pv.Sphere(radius=20.2, theta_resolution=36, phi_resolution=36).save(str(printed))
    report = tmp_path / "report"
    assert (
        main(["validate", "--planned", str(planned), "--printed", str(printed), "--report", str(report)]) == 0
    )
    names = sorted(p.name for p in report.iterdir())
    assert "report.html" in names and "validation.json" in names
    assert not [n for n in names if "tmp" in n]
