"""The job record, the CLI commands, the SD card, G-code helpers, and Qt staying out of printing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from acetadesk.cli import main
from acetadesk.printing.gcode import dos_name, iter_job_lines, sanitize_command, summarize
from acetadesk.printing.jobs import JobRecord, JobRecordError
from acetadesk.printing.sdcard import SDCardError, write_to_card
from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig
from acetadesk.printing.usb.connection import SAFE_STOP_COMMANDS

from .conftest import box, open_shell_box
from .test_connection import write_job
from .test_job_safety import serve

REPO = Path(__file__).resolve().parents[2]


def test_crashed_job_shows_as_interrupted(tmp_path):
    db = tmp_path / "jobs.sqlite"
    code = (
        "import sys; from pathlib import Path; from acetadesk.printing.jobs import JobRecord; "
        f"r = JobRecord(Path({str(db)!r})); print(r.start('print', '2024-099', printer='UM2+')); "
        "sys.stdout.flush(); import os; os._exit(1)"
    )  # dies without finishing the job
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ},
        cwd=REPO,
    )
    job = int(out.stdout.strip())
    with JobRecord(db) as record:
        row = record.get(job)
    assert row["outcome"] == "interrupted"
    assert "not resumed" in row["message"]
    with JobRecord(db) as record:  # a running job of a live process stays running
        mine = record.start("print", "2024-100")
    with JobRecord(db) as record:
        assert record.get(mine)["outcome"] == "running"
        record.finish(mine, "finished", "done", lines_acked=10, resends=1)
        record.add_note(mine, "support removed, model fine")
        row = record.get(mine)
    assert row["outcome"] == "finished" and row["resends"] == 1 and "support removed" in row["notes"]


@pytest.mark.parametrize("label", ["Müller, Hans", "", "a" * 41, "x/../y", "name with spaces"])
def test_case_labels_must_be_codes(tmp_path, label):
    with JobRecord(tmp_path / "j.sqlite") as record, pytest.raises(JobRecordError, match="never the patient"):
        record.start("slice", label)


def test_record_keeps_file_names_and_hashes_not_paths(tmp_path):
    folder = tmp_path / "Mustermann_Erika"
    folder.mkdir()
    model = folder / "shell.stl"
    model.write_bytes(b"solid x\nendsolid x\n")
    with JobRecord(tmp_path / "j.sqlite") as record:
        job = record.start("slice", "2024-017", model=model)
        row = record.get(job)
    assert row["model_file"] == "shell.stl"
    assert "Mustermann" not in json.dumps(row)
    assert len(row["model_sha256"]) == 64


def test_cli_estimate_json_two_models_and_reduction(engine, tmp_path, capsys):
    solid, shell = tmp_path / "solid.stl", tmp_path / "shell.stl"
    box(30, 30, 20).export(solid)
    open_shell_box(30, 30, 20).export(shell)
    assert (
        main(
            [
                "estimate",
                str(solid),
                str(shell),
                "--json",
                "--orient",
                "asis",
                "--price-per-kg",
                "40",
                "--case",
                "T-1",
            ]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert [d["model"] for d in data] == ["solid.stl", "shell.stl"]
    for d in data:
        assert {"model", "print_time_s", "filament_mm", "filament_g", "cost"} <= set(d)
        assert d["cost"] == pytest.approx(d["filament_g"] / 1000 * 40, abs=0.01)
    assert data[1]["reduction_vs_first_percent"] == pytest.approx(
        (1 - data[1]["print_time_s"] / data[0]["print_time_s"]) * 100, abs=0.2
    )
    assert main(["estimate", str(solid), str(shell), "--orient", "asis"]) == 0
    text = capsys.readouterr().out
    assert "% less time than solid.stl" in text
    assert main(["jobs", "--json"]) == 0
    jobs = json.loads(capsys.readouterr().out)
    assert any(
        j["kind"] == "estimate" and j["case_label"] == "T-1" and j["outcome"] == "finished" for j in jobs
    )


def test_cli_slice_with_settings_and_flavor(engine, tmp_path, capsys):
    model = tmp_path / "m.stl"
    box(20, 20, 6).export(model)
    out = tmp_path / "m.gcode"
    assert (
        main(
            [
                "slice",
                str(model),
                "--out",
                str(out),
                "--flavor",
                "ultigcode",
                "--orient",
                "asis",
                "--set",
                "layer_height=0.1",
                "--set",
                "infill_sparse_density=20",
            ]
        )
        == 0
    )
    summary = summarize(out)
    assert summary.flavor == "UltiGCode"
    assert summary.layer_count == 58
    assert summary.total_time_s and summary.total_time_s != 6666
    assert main(["slice", str(model), "--out", str(out), "--set", "infil=20"]) == 2
    assert "not a Cura setting" in capsys.readouterr().err
    assert main(["slice", str(tmp_path / "missing.stl"), "--out", str(out)]) == 2


def test_cli_print_exits_zero_when_every_line_is_acknowledged(tmp_path, capsys):
    sim = SimulatedUM2(SimulatorConfig(time_scale=0.001, reset_time_s=0.05), name="cli-ok")
    job = write_job(tmp_path / "j.gcode", moves=200, heat=True)
    assert main(["print", str(job), "--port", sim.url, "--case", "2024-020"]) == 0
    executed = [c for c in sim.job_commands() if c not in ("M105", "M110 N0", "M115")]
    # the whole file, then the safe stop that ends every job (heaters, fan, motors off)
    assert executed == [line.command for line in iter_job_lines(job)] + list(SAFE_STOP_COMMANDS)
    failing = SimulatedUM2(
        SimulatorConfig(time_scale=0.001, reset_time_s=0.05, firmware_error_at=50), name="cli-fail"
    )
    assert main(["print", str(job), "--port", failing.url]) == 1
    capsys.readouterr()
    # a user's mistake is a one-line message and exit 2, before any port is opened
    assert main(["print", str(tmp_path / "missing.gcode"), "--port", sim.url]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["print", str(job)]) == 2
    assert "--port" in capsys.readouterr().err
    capsys.readouterr()
    assert main(["jobs", "--json"]) == 0
    jobs = json.loads(capsys.readouterr().out)
    outcomes = {j["outcome"] for j in jobs if j["kind"] == "print"}
    assert {"finished", "failed"} <= outcomes


def test_cli_print_ctrl_c_cancels_safely(tmp_path):
    sim = SimulatedUM2(SimulatorConfig(time_scale=0.05, move_time_s=0.2, reset_time_s=0.05), name="tcp")
    port = [serve(sim)]
    job = write_job(tmp_path / "j.gcode", moves=400, heat=False)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "acetadesk", "print", str(job), "--port", port[0]],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 30
    while len(sim.job_commands()) < 30 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "cancelled" in err
    commands = [c for c in sim.job_commands() if c != "M105"]
    assert commands[-9:-6] == ["M104 S0", "M140 S0", "M107"] and commands[-1] == "M84"


def test_write_to_card_uses_an_83_name(tmp_path):
    card = tmp_path / "card"
    card.mkdir()
    gcode = write_job(tmp_path / "Case 2024-017 shell v2.gcode", moves=20)
    first = write_to_card(gcode, card)
    second = write_to_card(gcode, card)
    assert first.name == "CASE2024.GCO" and second.name == "CASE20~1.GCO"
    assert first.read_text() == gcode.read_text()
    with pytest.raises(SDCardError, match="insert the card"):
        write_to_card(gcode, tmp_path / "nocard")


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("shell.gcode", "SHELL.GCO"),
        ("Hemipelvis links.gcode", "HEMIPELV.GCO"),
        ("ä.gcode", "A.GCO"),
        ("???.gcode", "MODEL.GCO"),
    ],
)
def test_dos_names(name, expected):
    assert dos_name(name) == expected


@pytest.mark.parametrize(
    ("raw", "sent"),
    [
        ("G1 X10 Y20 ; move", "G1 X10 Y20"),
        ("; only a comment", None),
        ("   ", None),
        ("M117 Layer: 3 of N=9; ok", "M117 Layer 3 of n=9"),
        ("M117 Schönes Modell*", "M117 Schones Modell"),
    ],
)
def test_commands_are_cleaned_before_framing(raw, sent):
    assert sanitize_command(raw) == sent


def test_printing_never_imports_qt():
    code = (
        "import sys, importlib, pkgutil, acetadesk.printing as p, acetadesk.commands.printing_cmds\n"
        "for m in pkgutil.iter_modules(p.__path__):\n"
        "    importlib.import_module('acetadesk.printing.' + m.name)\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('PySide6', 'PyQt5', 'PyQt6', 'pyvistaqt', "
        "'qtpy')]\n"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stdout + out.stderr


def test_cli_warns_about_an_open_model_and_names_a_broken_file(engine, tmp_path, capsys):
    closed, holed = tmp_path / "closed.stl", tmp_path / "holed.stl"
    box(20, 20, 6).export(closed)
    mesh = box(20, 20, 6)
    mesh.update_faces(np.arange(len(mesh.faces)) != 0)  # one triangle gone: three open edges
    mesh.export(holed)
    assert main(["estimate", str(closed), str(holed), "--json", "--orient", "asis"]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert data[0]["warnings"] == []
    assert len(data[1]["warnings"]) == 1 and "3 open edges" in data[1]["warnings"][0]
    assert "warning: holed.stl: the model is not closed (3 open edges)" in captured.err
    assert "closed.stl" not in captured.err
    garbage = tmp_path / "garbage.stl"
    garbage.write_text("this is not a model\n")
    assert main(["estimate", str(garbage)]) == 2
    err = capsys.readouterr().err
    assert "garbage.stl is not an STL model" in err and "export the model again" in err
    assert "Traceback" not in err


def _job_ids(capsys) -> set[int]:
    capsys.readouterr()
    assert main(["jobs", "--json", "--limit", "0"]) == 0
    return {j["id"] for j in json.loads(capsys.readouterr().out)}


def test_input_mistakes_are_refused_before_a_job_is_recorded(cura_resources, tmp_path, capsys):
    good = tmp_path / "box.stl"
    box(20, 20, 6).export(good)
    garbage = tmp_path / "garbage.stl"
    garbage.write_text("this is not a model\n")
    notes = tmp_path / "notes.txt"
    notes.write_text("a text file\n")
    folder = tmp_path / "models"
    folder.mkdir()
    cases = [
        (
            ["estimate", str(tmp_path / "missing.stl")],
            "No model file at " + str(tmp_path / "missing.stl") + "; check the path",
        ),
        (["estimate", str(folder)], f"{folder} is a folder, not a model file"),
        (["estimate", str(notes)], "cannot read .txt; use STL"),
        (["estimate", str(garbage)], "garbage.stl is not an STL model"),
        (["estimate", str(good), str(tmp_path / "typo.stl")], "typo.stl; check the path"),
        (["estimate", str(good), "--price-per-kg", "-3"], "--price-per-kg must not be negative (got -3)"),
        (["estimate", str(good), "--price-per-kg", "nan"], "--price-per-kg must be a finite number"),
        (["estimate", str(good), "--orient", "90,nan,0"], "the three angles must be finite numbers"),
        (["slice", str(garbage), "--out", str(tmp_path / "g.gcode")], "garbage.stl is not an STL model"),
        (["slice", str(folder), "--out", str(tmp_path / "g.gcode")], "is a folder, not a model file"),
        (["slice", str(good), "--out", str(folder)], "is a folder; give the G-code file"),
        (["slice", str(good), "--out", str(tmp_path / "g.gcode"), "--set", "infil=20"], "not a Cura setting"),
        (
            ["print", str(tmp_path / "j.gcode"), "--port", "loop://", "--baud", "0"],
            "--baud must be a positive number (got 0)",
        ),
        (["jobs", "--limit", "-1"], "--limit must not be negative (got -1)"),
        (["jobs", "--note", "x", "text"], "give the job's number first"),
    ]
    before = _job_ids(capsys)
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("acetadesk: ") and err.count("\n") == 1, (argv, err)
        assert message in err, (argv, err)
    assert _job_ids(capsys) == before  # the print room shows none of these

    # a model that reads but cannot be sliced (too large for the printer) is a failed job
    huge = tmp_path / "huge.stl"
    box(400, 400, 400).export(huge)
    assert main(["estimate", str(huge), "--orient", "asis", "--case", "T-big"]) == 2
    assert "huge.stl" not in capsys.readouterr().out
    new = _job_ids(capsys) - before
    assert len(new) == 1
    with JobRecord() as record:
        row = record.get(new.pop())
    assert row["outcome"] == "failed" and row["case_label"] == "T-big" and row["model_file"] == "huge.stl"


def _run_into_closed_reader(argv: list[str], env: dict, read_first_line: bool) -> subprocess.CompletedProcess:
    """Run the CLI with stdout into a pipe whose reader closes early (like `| head -1`)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "acetadesk", *argv],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    if read_first_line:
        assert proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    return subprocess.CompletedProcess(argv, proc.returncode, "", err)


def test_a_closed_stdout_ends_quietly(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "ACETADESK_HOME": str(tmp_path / "home")}
    empty = _run_into_closed_reader(["jobs", "--json"], env, read_first_line=False)  # fails at the flush
    with JobRecord(tmp_path / "home" / "data" / "jobs.sqlite") as record:
        for i in range(400):  # far more JSON than a pipe holds: the write itself fails
            record.finish(record.start("estimate", f"T-{i}"), "finished", "estimated " * 20)
    full = _run_into_closed_reader(["jobs", "--json", "--limit", "0"], env, read_first_line=True)
    version = _run_into_closed_reader(["--version"], env, read_first_line=False)
    for proc in (empty, full, version):
        assert proc.stderr == "", proc.stderr  # no BrokenPipeError traceback, no "Exception ignored"
        assert proc.returncode == 141, proc.args  # 128 + SIGPIPE, as a shell reports for `cat`
