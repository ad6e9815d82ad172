"""Models with no printable volume or a damaged file are refused by `slice` and `estimate` alike.

Every command reads a model through `surface.mesh_files` (issue 12, part 2, item 9): exit status 2,
one sentence, and no job in the record.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from acetadesk.base.errors import MeshError
from acetadesk.cli import main
from acetadesk.printing.slicing.slicer import load_mesh
from acetadesk.surface.mesh_files import STL_RECORD

from .conftest import box
from .test_jobs_cli import _job_ids


def write_binary_stl(path: Path, triangles: np.ndarray, count: int | None = None) -> Path:
    """A binary STL of (F, 3, 3) corners, written as stored (NaN kept); `count` overrides the header."""
    records = np.zeros(len(triangles), dtype=STL_RECORD)
    records["vertices"] = triangles
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", len(triangles) if count is None else count))
        records.tofile(fh)
    return path


def box_triangles(x: float, y: float, z: float) -> np.ndarray:
    mesh = box(x, y, z)
    return np.asarray(mesh.vertices)[np.asarray(mesh.faces)]


def single_triangle(path: Path) -> Path:
    return write_binary_stl(path, np.array([[[0, 0, 0], [20, 0, 0], [0, 20, 0]]], dtype=float))


def zero_volume(path: Path) -> Path:
    return write_binary_stl(path, box_triangles(20, 20, 0))  # closed, but flat


def micrometre(path: Path) -> Path:
    return write_binary_stl(path, box_triangles(0.001, 0.001, 0.001))


def nan_vertex(path: Path) -> Path:
    corners = box_triangles(20, 20, 6)
    corners[3, 1, 2] = np.nan
    return write_binary_stl(path, corners)


def count_beyond_file(path: Path) -> Path:
    corners = box_triangles(20, 20, 6)
    return write_binary_stl(path, corners, count=len(corners) + 100)


MODELS = [
    (single_triangle, "no printable volume"),
    (zero_volume, "no printable volume"),
    (micrometre, "no printable volume"),
    (nan_vertex, "not numbers (NaN or infinite)"),
    (count_beyond_file, "is cut short: its header counts 112 triangles but the file holds 12"),
]


@pytest.mark.parametrize("command", ["slice", "estimate"])
@pytest.mark.parametrize(("make", "message"), MODELS, ids=[m.__name__ for m, _ in MODELS])
def test_a_model_without_printable_volume_or_damaged_is_refused(
    cura_resources, tmp_path, capsys, command, make, message
):
    model = make(tmp_path / f"{make.__name__}.stl")
    out = tmp_path / "out.gcode"
    argv = [command, str(model), "--orient", "asis"] + (["--out", str(out)] if command == "slice" else [])
    before = _job_ids(capsys)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"acetadesk: {model.name} ") and err.count("\n") == 1, err
    assert message in err, err
    assert "Traceback" not in err
    assert not out.exists()
    assert _job_ids(capsys) == before


def test_a_good_model_file_still_loads_as_the_same_solid(tmp_path):
    model = write_binary_stl(tmp_path / "box.stl", box_triangles(20, 20, 6))
    mesh = load_mesh(model)
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12  # the STL's repeated corners merged
    assert mesh.is_watertight and mesh.volume == pytest.approx(20 * 20 * 6)


def test_a_surface_from_the_window_meets_the_same_rules():
    cube = pv.Cube(x_length=20, y_length=20, z_length=6).triangulate()
    assert len(load_mesh(cube).faces) == 12
    with pytest.raises(MeshError, match="the model has no printable volume"):
        load_mesh(pv.Plane(i_size=20, j_size=20).triangulate())
    points = np.array(cube.points)
    points[0] = np.nan
    broken = pv.PolyData(points, cube.faces)
    with pytest.raises(MeshError, match="the model has 1 vertices that are not numbers"):
        load_mesh(broken)
