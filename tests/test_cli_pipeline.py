"""`acetadesk filter` and friends, as a user calls them: outputs, formats, and plain errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

from acetadesk.cli import main
from acetadesk.imaging.volume import Volume
from acetadesk.surface.mesh import read_mesh
from tests.unprivileged import as_nobody


@pytest.fixture(scope="module")
def small_ct(tmp_path_factory) -> tuple:
    """A small CT: a bone ball with a cup and a separate bone speck, plus a label volume."""
    d = tmp_path_factory.mktemp("ct")
    n = 72
    spacing = 0.8
    idx = np.indices((n, n, n)).astype(float)
    k, j, i = idx
    origin = np.array([-20.0, 10.0, 100.0])
    x, y, z = origin[0] + i * spacing, origin[1] + j * spacing, origin[2] + k * spacing
    c = origin + spacing * (n - 1) / 2
    r = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2)
    cup = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2] - 14) ** 2)
    bone = (r < 20) & (cup > 11)
    ct = np.where(bone, 900, 40).astype(np.int16)
    ct[2:5, 2:5, 2:5] = 900  # a speck: removed as an island
    vol = Volume(ct, (spacing,) * 3, tuple(origin))
    path = d / "ct.nii.gz"
    sitk.WriteImage(vol.to_sitk(), str(path))
    labels = vol.with_array((bone * 3).astype(np.uint8))
    mask_path = d / "labels.nrrd"
    sitk.WriteImage(labels.to_sitk(), str(mask_path))
    return path, mask_path, c


def test_filter_writes_shell_segmentation_and_report(small_ct, tmp_path):
    ct, _, centre = small_ct
    out = tmp_path / "shell.ply"
    seed = centre + np.array([0.0, 0.0, -17.0])  # in the bone, below the cup
    rc = main(
        [
            "filter",
            str(ct),
            "--out",
            str(out),
            "--segmented-out",
            str(tmp_path / "seg.stl"),
            "--report",
            str(tmp_path / "r.json"),
            "--seed",
            ",".join(str(v) for v in seed),
            "--resolution",
            "0.8",
            "--thickness",
            "1.0",
            "--iterations",
            "2,4",
            "--min-opening",
            "2.5",
            "-q",
        ]
    )
    assert rc == 0
    shell = read_mesh(out)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["filter"]["parameters"]["thickness_mm"] == 1.0
    assert report["filter"]["parameters"]["iterations_after"] == 4
    assert report["filter"]["parameters"]["min_opening_mm"] == 2.5
    assert report["source"]["kind"] == ".nii.gz"  # the whole suffix, not ".gz"
    assert report["filter"]["checks"]["printable"]
    assert shell.n_points == report["filter"]["shell"]["vertices"]
    assert report["segmentation"]["edits"][0] == "Threshold"
    assert str(ct) not in json.dumps(report)  # no paths (they may hold names) in exported files
    seg = read_mesh(tmp_path / "seg.stl")
    assert seg.bounds[0] > -20 + 5 * 0.8  # the speck at the corner was dropped


def test_filter_with_a_label_volume_instead_of_a_threshold(small_ct, tmp_path):
    ct, labels, _ = small_ct
    rc = main(
        [
            "filter",
            str(ct),
            "--mask",
            str(labels),
            "--label",
            "3",
            "--out",
            str(tmp_path / "s.stl"),
            "--resolution",
            "1.0",
            "-q",
        ]
    )
    assert rc == 0 and read_mesh(tmp_path / "s.stl").n_points > 0
    rc = main(["filter", str(ct), "--mask", str(labels), "--label", "7", "--out", str(tmp_path / "x.stl")])
    assert rc == 2  # no voxel carries label 7


@pytest.mark.parametrize(
    "args, message",
    [
        (["filter", "/nonexistent/ct.nii.gz", "--out", "x.stl"], "does not exist|no such|not found"),
        (["filter", "{ct}", "--out", "x.stl", "--lower", "5000"], "nothing in the CT"),
        (["filter", "{ct}", "--out", "x.stl", "--crop", "1:2,3"], "X0:X1"),
        (["filter", "{ct}", "--out", "x.stl", "--iterations", "three"], "whole numbers"),
        (["filter", "{ct}", "--out", "x.stl", "--resolution", "2"], "resolution"),
        (["filter", "{ct}", "--out", "x.xyz"], "cannot write"),
    ],
)
def test_user_mistakes_give_one_line_and_exit_2(small_ct, tmp_path, args, message):
    ct = small_ct[0]
    args = [a.replace("{ct}", str(ct)) for a in args]
    args = [str(tmp_path / a) if a.endswith((".stl", ".xyz")) else a for a in args]
    proc = subprocess.run(
        [sys.executable, "-m", "acetadesk", *args], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("acetadesk:")]
    assert len(lines) == 1
    assert re.search(message, lines[0], re.IGNORECASE), lines[0]


@pytest.mark.parametrize(
    "extra, line",
    [
        (["--min-island", "-5"], "--min-island must not be negative (got -5)"),
        (
            ["--series", "5"],
            (
                "--series picks one series of a DICOM folder, but ct.nii.gz is a file "
                "holding one volume: leave --series out"
            ),
        ),
        (["--lower", "nan"], "--lower must be a finite number (got nan)"),
        (["--upper", "inf"], "--upper must be a finite number (got inf)"),
        (["--lower", "300", "--upper", "200"], "--upper must be above --lower (got --lower 300 --upper 200)"),
        (["--seed", "1,nan,2"], "--seed '1,nan,2': give three finite numbers in mm, e.g. -67,7,62"),
        (["--crop", "1:2,3:4,5:inf"], "--crop '1:2,3:4,5:inf': give finite numbers, X0:X1,Y0:Y1,Z0:Z1 (mm)"),
        # the filter's own checks, named by the option typed, not the parameter's field
        (["--thickness", "-1"], "--thickness must be a positive number (got -1)"),
        (["--gap", "0"], "--gap must be a positive number (got 0)"),
        (["--resolution", "-0.5"], "--resolution must be a positive number (got -0.5)"),
        (["--offset", "nan"], "--offset must be a finite number (got nan)"),
        (["--offset", "-2"], "--offset must not be negative (got -2)"),
        (["--min-opening", "-1"], "--min-opening must not be negative (got -1)"),
        (["--iterations=-1,3"], "the first number of --iterations must be a whole number >= 0 (got -1)"),
        (["--projection-max", "0"], "--projection-max must be a positive number (got 0)"),
        # positive and finite but unworkable (issue 12): the ranges of the window's Advanced panel
        (["--offset", "1e9"], "--offset must be from 0 to 50 mm (got 1e+09)"),
        (["--thickness", "1e9"], "--thickness must be from 0.2 to 5 mm (got 1e+09)"),
        (["--thickness", "100"], "--thickness must be from 0.2 to 5 mm (got 100)"),
        (
            ["--iterations", "1000000,1"],
            "the first number of --iterations must be from 0 to 20 (got 1000000)",
        ),
        (
            ["--iterations", "3,1000000"],
            "the second number of --iterations must be from 1 to 30 (got 1000000)",
        ),
        (["--gap", "1e6"], "--gap must be from 0.1 to 10 mm (got 1e+06)"),
    ],
)
def test_nonsense_values_are_refused_before_any_work(small_ct, tmp_path, capsys, monkeypatch, extra, line):
    import acetadesk.imaging.load

    def no_work(*args, **kwargs):
        raise AssertionError("the CT was read before the options were checked")

    monkeypatch.setattr(acetadesk.imaging.load, "load_ct", no_work)
    out = tmp_path / "s.stl"
    assert main(["filter", str(small_ct[0]), "--out", str(out), *extra]) == 2
    captured = capsys.readouterr()
    assert captured.err == f"acetadesk: {line}\n"
    assert "_mm" not in captured.err and not out.exists()


def test_min_opening_option_reaches_the_parameters_and_help_matches_the_checks():
    from acetadesk.cli import build_parser
    from acetadesk.commands.pipeline_cmds import parameters_from_args
    from acetadesk.surface.mesh import MESH_SUFFIXES
    from acetadesk.surface.pipeline import FilterParameters

    parser = build_parser()
    args = parser.parse_args(["filter", "ct.nii.gz", "--out", "s.stl", "--min-opening", "4.5"])
    assert parameters_from_args(args).min_opening_mm == 4.5
    args = parser.parse_args(["filter", "ct.nii.gz", "--out", "s.stl"])
    assert parameters_from_args(args) == FilterParameters()  # not given: the default
    filter_parser = parser._subparsers._group_actions[0].choices["filter"]
    helps = {a.dest: " ".join(a.help.split()) for a in filter_parser._actions if a.help}
    assert all(suffix in helps["out"] for suffix in MESH_SUFFIXES)  # the formats the check accepts
    assert "removed" in helps["gap"] and "2 G stay open" in helps["gap"]
    assert "smallest opening kept" in helps["min_opening"]


# --- issue 12: outputs written atomically, checked before the work ---------------------------------


@pytest.fixture(scope="module")
def outcome(small_ct):
    """One real pipeline outcome on the small CT, handed to the commands below instead of a rerun."""
    from acetadesk.imaging.load import load_ct
    from acetadesk.surface.pipeline import FilterParameters
    from acetadesk.tasks.headless import SegmentationOptions, run_pipeline

    params = FilterParameters(resolution_mm=1.0, gap_mm=1.0, iterations_before=2, iterations_after=3)
    return run_pipeline(load_ct(small_ct[0]), SegmentationOptions(lower_hu=250.0), params)


@pytest.fixture
def cached_pipeline(monkeypatch, outcome):
    """`filter` runs the pipeline instantly (the outcome above); records whether it ran."""
    import acetadesk.commands.pipeline_cmds as cmds

    ran = []

    def run(*args, **kwargs):
        ran.append(True)
        return outcome

    monkeypatch.setattr(cmds, "run_pipeline", run)
    return ran


def _no_temp_files(folder):
    return [p.name for p in folder.iterdir() if "tmp" in p.name.lower()]


def test_a_missing_out_folder_is_refused_before_the_work_and_not_created(
    small_ct, tmp_path, capsys, cached_pipeline
):
    out = tmp_path / "no" / "such" / "shell.stl"
    assert main(["filter", str(small_ct[0]), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err and "mkdir" in err
    assert not cached_pipeline and not (tmp_path / "no").exists()


def test_out_naming_a_folder_or_inside_a_file_is_refused_before_the_work(
    small_ct, tmp_path, capsys, cached_pipeline
):
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "folder.stl").mkdir()
    for out, words in (
        (tmp_path / "folder.stl", "is a folder"),
        (tmp_path / "file.txt" / "s.stl", "not a folder"),
    ):
        assert main(["filter", str(small_ct[0]), "--out", str(out), "-q"]) == 2
        assert words in capsys.readouterr().err
    assert not cached_pipeline


def test_an_unwritable_out_folder_is_said_before_the_filter_runs(
    small_ct, tmp_path, capsys, monkeypatch, cached_pipeline
):
    import os

    from acetadesk.base.files_atomic import current_user

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    with as_nobody(tmp_path, monkeypatch):
        user = current_user()
        status = main(["filter", str(small_ct[0]), "--out", str(locked / "shell.stl"), "-q"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1, err
    assert "Permission denied" in err and str(locked) in err and f"user {user}" in err
    assert not cached_pipeline and os.listdir(locked) == []


def test_an_interrupted_write_keeps_the_previous_file_and_leaves_no_part(
    small_ct, tmp_path, monkeypatch, cached_pipeline
):
    """kill -9 or Ctrl+C in the middle of writing the STL: the earlier good shell stays as it was."""
    import acetadesk.surface.mesh as mesh_module

    out = tmp_path / "shell.stl"
    previous = b"solid previous\nendsolid previous\n"
    out.write_bytes(previous)
    real_write = mesh_module.write_mesh

    def write_half_then_die(mesh, filename):
        real_write(mesh, filename)
        data = Path(filename).read_bytes()
        with open(filename, "wb") as fh:
            fh.write(data[: len(data) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(mesh_module, "write_mesh", write_half_then_die)
    assert main(["filter", str(small_ct[0]), "--out", str(out), "-q"]) == 130
    assert out.read_bytes() == previous
    assert _no_temp_files(tmp_path) == []


def test_a_full_disk_is_one_sentence_and_the_previous_file_survives(
    small_ct, tmp_path, capsys, cached_pipeline
):
    import os
    import subprocess as sp

    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or sp.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(disk)]).returncode:
        pytest.skip("needs root to mount a small tmpfs as a full disk")
    try:
        out = disk / "shell.stl"
        previous = b"solid previous\nendsolid previous\n"
        out.write_bytes(previous)
        status = main(["filter", str(small_ct[0]), "--out", str(out), "-q"])
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1, err
        assert "disk is full" in err and "previous file" in err
        assert out.read_bytes() == previous
        assert _no_temp_files(disk) == []
    finally:
        sp.run(["umount", str(disk)], check=False)


def test_report_and_segmented_outputs_are_replaced_whole(small_ct, tmp_path, cached_pipeline):
    out, seg, report = tmp_path / "s.stl", tmp_path / "seg.stl", tmp_path / "r.json"
    for p in (out, seg, report):
        p.write_text("old")
    assert (
        main(
            [
                "filter",
                str(small_ct[0]),
                "--out",
                str(out),
                "--segmented-out",
                str(seg),
                "--report",
                str(report),
                "-q",
            ]
        )
        == 0
    )
    assert read_mesh(out).n_points > 0 and read_mesh(seg).n_points > 0
    assert json.loads(report.read_text())["filter"]["shell"]["vertices"] > 0
    assert _no_temp_files(tmp_path) == []


def test_a_job_that_cannot_fit_in_memory_is_refused_before_the_filter(
    small_ct, tmp_path, capsys, monkeypatch
):
    import acetadesk.surface.budget as budget
    import acetadesk.surface.pipeline as pipeline

    monkeypatch.setattr(budget, "budget_bytes", lambda: 50 * 2**20)  # a machine with 50 MiB free
    # the first thing the filter's first stage does
    monkeypatch.setattr(pipeline, "ClosestPoints", lambda *a, **k: pytest.fail("the filter started"))
    assert main(["filter", str(small_ct[0]), "--out", str(tmp_path / "s.stl"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "memory" in err and "crop" in err


def _cost_of_small_ct(small_ct, **params):
    """The budget's estimate for the small CT's segmented model, with these filter parameters."""
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.surface.budget import filter_cost
    from acetadesk.surface.pipeline import FilterParameters
    from acetadesk.surface.segmented import segmented_model
    from acetadesk.surface.topology import faces_of
    from acetadesk.tasks.headless import SegmentationOptions, segment

    volume = read_volume_file(small_ct[0])
    labelmap, _ = segment(volume, SegmentationOptions(lower_hu=250.0))
    m = segmented_model(labelmap.mask, volume)
    return filter_cost(np.asarray(m.bounds), len(faces_of(m)), FilterParameters(**params), float(m.area))


@pytest.mark.slow
def test_following_a_memory_refusals_advice_makes_the_job_run(small_ct, tmp_path, capsys, monkeypatch):
    """Issue 19: the advice must work: do what it says and the filter runs."""
    import acetadesk.surface.budget as budget

    full = _cost_of_small_ct(small_ct).memory_bytes
    coarse = _cost_of_small_ct(small_ct, resolution_mm=0.6, shell_voxel_mm=0.6).memory_bytes
    assert coarse < full
    monkeypatch.setattr(budget, "budget_bytes", lambda: int((full + coarse) / 2))
    out = tmp_path / "s.stl"
    assert main(["filter", str(small_ct[0]), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    advised = re.search(r"--resolution and --shell-voxel ([\d.]+)", err)
    assert advised, err
    value = advised.group(1)
    assert (
        main(
            [
                "filter",
                str(small_ct[0]),
                "--out",
                str(out),
                "-q",
                "--resolution",
                value,
                "--shell-voxel",
                value,
            ]
        )
        == 0
    )
    assert read_mesh(out).n_points > 0


@pytest.mark.slow
def test_following_a_time_refusals_advice_makes_the_job_run(small_ct, tmp_path, capsys):
    out = tmp_path / "s.stl"
    assert main(["filter", str(small_ct[0]), "--out", str(out), "-q", "--max-minutes", "0.001"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "estimate" in err, err
    minutes = re.search(r"--max-minutes ([\d.]+)", err).group(1)
    assert main(["filter", str(small_ct[0]), "--out", str(out), "-q", "--max-minutes", minutes]) == 0
    assert read_mesh(out).n_points > 0


def test_a_label_not_in_the_mask_names_the_labels_present(small_ct, tmp_path, capsys):
    ct, labels, _ = small_ct
    assert (
        main(
            [
                "filter",
                str(ct),
                "--mask",
                str(labels),
                "--label",
                "99",
                "--out",
                str(tmp_path / "s.stl"),
                "-q",
            ]
        )
        == 2
    )
    assert capsys.readouterr().err == (
        "acetadesk: label 99 is not in the mask (labels present: 3); give one of those with --label\n"
    )


def test_the_part_left_by_a_killed_writer_is_cleared_by_the_next_write(tmp_path):
    import os
    import subprocess
    import sys
    import time

    from acetadesk.base.files_atomic import TEMP_PREFIX, atomic_write

    target = tmp_path / "shell.stl"
    dead = subprocess.Popen([sys.executable, "-c", ""])
    dead.wait()  # a process id that no longer runs
    stale = tmp_path / f"{TEMP_PREFIX}{dead.pid}-0123abcd-shell.stl"
    stale.write_bytes(b"half a file")
    alive = tmp_path / f"{TEMP_PREFIX}{os.getpid()}-89abcdef-shell.stl"  # this process: a writer
    alive.write_bytes(b"being written")
    other = tmp_path / f"{TEMP_PREFIX}{dead.pid}-0123abcd-report.json"  # another file's part
    other.write_bytes(b"{")
    atomic_write(target, b"solid 1\nendsolid 1\n")
    assert stale.exists()  # just written: perhaps a writer elsewhere on a shared folder
    long_ago = time.time() - 3600
    for part in (stale, alive, other):
        os.utime(part, (long_ago, long_ago))
    atomic_write(target, b"solid new\nendsolid new\n")
    assert target.read_bytes() == b"solid new\nendsolid new\n"
    assert not stale.exists() and alive.exists() and other.exists()
