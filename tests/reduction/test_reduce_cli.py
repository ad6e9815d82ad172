"""`acetadesk reduce`: bad input is one sentence and exit 2; the real pelvis gives its report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from acetadesk.cli import main
from acetadesk.imaging.files import write_volume_file
from acetadesk.imaging.volume import Volume
from tests.reduction.shapes import toy_bone


@pytest.fixture(scope="module")
def toy_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    mask, vol = toy_bone()
    folder = tmp_path_factory.mktemp("reduce_cli")
    ct = Volume(np.where(mask, 1200, -1000).astype(np.int16), vol.spacing, vol.origin)
    files = {"ct": write_volume_file(ct, folder / "ct.nii.gz")}
    files["empty"] = write_volume_file(ct.with_array(np.zeros(mask.shape, np.uint8)), folder / "empty.nii.gz")
    other = Volume(np.ones((10, 10, 10), np.uint8), vol.spacing, vol.origin)
    files["other_grid"] = write_volume_file(other, folder / "other_grid.nii.gz")
    files["folder"] = folder
    return files


def _run(capsys, *args: str) -> tuple[int, str]:
    code = main(["reduce", *args])
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize(
    ("fragments", "extra", "words"),
    [
        ("other_grid", [], "is not the CT's"),
        ("empty", [], "holds no fragment"),
        ("missing", [], "no such file"),
        ("empty", ["--clearance", "0"], "--clearance must be above 0"),
        ("empty", ["--out", "/nonexistent/folder/r.stl"], "does not exist"),
        ("empty", ["--out", "{folder}/r.gcode"], "use one of"),
    ],
)
def test_bad_input_is_one_sentence_and_exit_2(capsys, toy_files, fragments, extra, words):
    frag = toy_files.get(fragments, toy_files["folder"] / "missing.nii.gz")
    out = str(toy_files["folder"] / "reduced.stl")
    extra = [e.format(folder=toy_files["folder"]) for e in extra]
    if "--out" in extra:
        out = extra[extra.index("--out") + 1]
        extra = extra[: extra.index("--out")] + extra[extra.index("--out") + 2 :]
    args = [str(toy_files["ct"]), "--side", "left", "--fragments", str(frag), "--out", out, *extra]
    code, err = _run(capsys, *args)
    assert code == 2
    assert err.startswith("acetadesk: ") and words in err, err
    assert len(err.splitlines()) == 1
    assert not (toy_files["folder"] / "reduced.stl").exists()


@pytest.mark.slow
@pytest.mark.shared_data
def test_one_side_in_view_is_refused(capsys, shared_data: Path, tmp_path: Path):
    folder = shared_data / "pelvic-fracture-001"
    code, err = _run(
        capsys,
        str(folder / "001_RI.nii.gz"),
        "--side",
        "right",
        "--fragments",
        str(folder / "001_RI_mask.nii.gz"),
        "--out",
        str(tmp_path / "r.stl"),
        "-q",
    )
    assert code == 2
    assert "no other hemipelvis in view" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r.stl").exists()


@pytest.mark.slow
@pytest.mark.shared_data
def test_real_pelvis_reduces_its_broken_left_side(capsys, shared_data: Path, tmp_path: Path):
    folder = shared_data / "pelvic-fracture-001"
    out, template, report = tmp_path / "reduced.stl", tmp_path / "mirror.stl", tmp_path / "r.json"
    code = main(
        [
            "reduce",
            str(folder / "001_pelvis_bone_only.nii.gz"),
            "--side",
            "left",
            "--fragments",
            str(folder / "001_LI_mask.nii.gz"),
            "--out",
            str(out),
            "--template-out",
            str(template),
            "--report",
            str(report),
            "--resolution",
            "1.0",
        ]
    )
    assert code == 0, capsys.readouterr().err
    r = json.loads(report.read_text())
    rows = {f["label"]: f for f in r["fragments"]}
    assert sorted(rows) == [1, 3]
    assert np.asarray(rows[1]["transform"]) == pytest.approx(np.eye(4))
    moved = np.asarray(rows[3]["transform"])
    assert moved.shape == (4, 4) and np.linalg.det(moved[:3, :3]) == pytest.approx(1.0, abs=1e-6)
    assert rows[3]["translation_mm"] > 2.0 and rows[3]["rotation_deg"] > 2.0  # it was displaced
    assert rows[3]["residual_mm"] < 0.7 * rows[3]["residual_before_mm"]
    assert rows[1]["residual_mm"] < 1.0  # the mirrored side fits the main fragment
    assert r["template"]["mirrored"] and r["template"]["symmetry_plane"]["tilt_deg"] < 15
    assert r["reduced_model"]["printable"] and r["mirror_template"]["printable"]
    assert out.stat().st_size > 10_000 and template.stat().st_size > 10_000
    text = report.read_text()
    assert str(folder) not in text  # no input paths (they may name the patient)
