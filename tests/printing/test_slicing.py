"""Slicing with CuraEngine: each user setting changes the G-code, the real time replaces the
placeholder, the printer's limits matter, and a 0.8 mm shell prints several times faster."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh

from acetadesk.base.errors import Cancelled
from acetadesk.base.progress import CancelToken, Task
from acetadesk.printing.gcode import feature_extrusion_mm, summarize
from acetadesk.printing.slicing import engine as engine_mod
from acetadesk.printing.slicing.placement import ModelTooLarge, Orientation, rotation_from_euler_deg
from acetadesk.printing.slicing.slicer import slice_model

from .conftest import box, mushroom, open_shell_box


def slice_(tmp_path, profile, model, name="out", **overrides):
    return slice_model(model, tmp_path / f"{name}.gcode", profile, overrides, threads=1)


def feedrates(path: Path, feature: str) -> set[float]:
    """The F values (mm/min) of extrusion moves within one ;TYPE: feature."""
    out, current = set(), None
    for line in path.read_text().splitlines():
        if line.startswith(";TYPE:"):
            current = line[6:]
        elif current == feature and line.startswith("G1") and "E" in line and "F" in line:
            out.add(float(re.search(r"F([\d.]+)", line).group(1)))
    return out


def test_engine_alone_ignores_infill_density(engine, cura_resources, small_box_stl, tmp_path):
    """The trap: CuraEngine's command line never evaluates formulas, so -s infill_sparse_density
    changes nothing; the engine reads infill_line_distance."""
    definition = cura_resources / "definitions" / "ultimaker2_plus.def.json"
    env = {
        **os.environ,
        "CURA_ENGINE_SEARCH_PATH": os.pathsep.join(
            [str(cura_resources / "definitions"), str(cura_resources / "extruders")]
        ),
    }
    sizes = []
    for density in (10, 100):
        out = tmp_path / f"raw{density}.gcode"
        subprocess.run(
            [
                str(engine),
                "slice",
                "-j",
                str(definition),
                "-s",
                f"infill_sparse_density={density}",
                "-o",
                str(out),
                "-l",
                str(small_box_stl),
            ],
            check=True,
            capture_output=True,
            env=env,
            timeout=120,
        )
        sizes.append(feature_extrusion_mm(out).get("FILL", 0.0))
    assert sizes[0] == pytest.approx(sizes[1])


def test_infill_density_reaches_the_gcode(engine, paper_profile, tmp_path):
    model = box(20, 20, 10)
    solid = slice_(tmp_path, paper_profile, model, "solid")
    sparse = slice_(tmp_path, paper_profile, model, "sparse", infill_sparse_density=10)
    fill_solid = solid.feature_filament_mm["FILL"]
    fill_sparse = sparse.feature_filament_mm["FILL"]
    assert fill_sparse < 0.3 * fill_solid
    assert solid.filament_mm > 1.5 * sparse.filament_mm


def test_print_and_travel_speed_reach_the_gcode(engine, paper_profile, tmp_path):
    model = box(20, 20, 10)
    fast = slice_(tmp_path, paper_profile, model, "fast")
    slow = slice_(tmp_path, paper_profile, model, "slow", speed_print=30, speed_travel=100)
    assert feedrates(fast.gcode_path, "FILL") == {60 * 60.0}
    assert feedrates(slow.gcode_path, "FILL") == {30 * 60.0}
    assert 40 * 60.0 in feedrates(fast.gcode_path, "WALL-OUTER")  # speed_wall_0 from the nozzle variant
    assert 150 * 60 in {float(m) for m in re.findall(r"G0 F(\d+)", fast.gcode_path.read_text())}
    assert 100 * 60 in {float(m) for m in re.findall(r"G0 F(\d+)", slow.gcode_path.read_text())}
    assert slow.print_time_s > 1.5 * fast.print_time_s


def test_layer_height_reaches_the_gcode(engine, paper_profile, tmp_path):
    model = box(20, 20, 10)
    thick = slice_(tmp_path, paper_profile, model, "thick")
    thin = slice_(tmp_path, paper_profile, model, "thin", layer_height=0.1)
    assert thick.layer_count == 50  # 0.27 first layer, then 0.2
    assert thin.layer_count == 98
    assert thin.print_time_s > 1.6 * thick.print_time_s


def test_walls_and_brim_reach_the_gcode(engine, paper_profile, tmp_path):
    model = box(20, 20, 10)
    one = slice_(tmp_path, paper_profile, model, "one", wall_line_count=1, adhesion_type="none")
    four = slice_(tmp_path, paper_profile, model, "four", wall_line_count=4)
    assert "WALL-INNER" not in one.feature_filament_mm
    assert "SKIRT" not in one.feature_filament_mm
    assert four.feature_filament_mm["WALL-INNER"] > 0
    assert four.feature_filament_mm["SKIRT"] > 0  # Cura marks the brim as SKIRT


def test_support_on_off_density_and_pattern_reach_the_gcode(engine, paper_profile, tmp_path):
    model = mushroom()
    off = slice_(tmp_path, paper_profile, model, "off", support_enable=False)
    lines5 = slice_(tmp_path, paper_profile, model, "lines5")
    lines20 = slice_(tmp_path, paper_profile, model, "lines20", support_infill_rate=20)
    grid20 = slice_(tmp_path, paper_profile, model, "grid20", support_infill_rate=20, support_pattern="grid")
    assert not off.support_filament_mm
    assert lines5.support_filament_mm > 0
    assert lines20.support_filament_mm > 2.5 * lines5.support_filament_mm
    assert grid20.support_filament_mm != pytest.approx(lines20.support_filament_mm, rel=0.05)


def test_support_angle_reaches_the_gcode(engine, paper_profile, tmp_path):
    # a prism leaning 60 degrees from the vertical: its underside needs support below 60 degrees
    lean = np.tan(np.radians(60)) * 10
    corners = [(x, y, z) for x, z in ((0, 0), (10, 0), (10 + lean, 10), (lean, 10)) for y in (0, 15)]
    prism = trimesh.convex.convex_hull(np.array(corners, dtype=float))
    steep = slice_(tmp_path, paper_profile, prism, "a70")
    shallow = slice_(tmp_path, paper_profile, prism, "a50", support_angle=50)
    assert not steep.support_filament_mm
    assert shallow.support_filament_mm > 0


def test_real_time_replaces_the_placeholder_header(engine, paper_profile, tmp_path, small_box_stl):
    resolved = paper_profile.resolve()
    folder = tmp_path / "defs"
    definition = engine_mod.write_engine_definitions(resolved, folder)
    out = tmp_path / "raw.gcode"
    args = list(engine_mod.iter_engine_arguments(definition, [small_box_stl], out))
    run = engine_mod.run_engine(engine, args, env={"CURA_ENGINE_SEARCH_PATH": str(folder)})
    head = out.read_text().splitlines()[:3]
    assert ";TIME:6666" in head  # the engine's placeholder
    last = engine_mod.last_time_elapsed(out)
    assert run.print_time_s == pytest.approx(last, abs=1.0)
    assert run.print_time_s != 6666
    engine_mod.fix_gcode_header(out, run)
    assert summarize(out).total_time_s == pytest.approx(last)
    assert f";TIME:{run.header['TIME']}" in out.read_text().splitlines()[:3]


def test_machine_acceleration_changes_the_estimate(engine, paper_profile, tmp_path):
    model = box(30, 30, 5)
    um2 = slice_(tmp_path, paper_profile, model, "um2")
    sluggish = slice_(tmp_path, paper_profile, model, "slow", machine_acceleration=300)
    assert sluggish.print_time_s > 1.2 * um2.print_time_s
    assert sluggish.filament_mm == pytest.approx(um2.filament_mm, rel=1e-3)


def test_marlin_heats_homes_and_primes_ultigcode_does_not(engine, paper_profile, tmp_path, small_box_stl):
    marlin = slice_model(small_box_stl, tmp_path / "m.gcode", paper_profile, flavor="marlin")
    ulti = slice_model(small_box_stl, tmp_path / "u.gcode", paper_profile, flavor="ultigcode")
    lines = [ln.split(";")[0].strip() for ln in marlin.gcode_path.read_text().splitlines()]
    first_move = next(i for i, ln in enumerate(lines) if ln.startswith("G28"))
    before = lines[:first_move]
    assert "M190 S60" in before and "M109 S200" in before
    assert any(ln.startswith("G1 F200 E10") for ln in lines)  # prime
    text = ulti.gcode_path.read_text()
    assert ";FLAVOR:UltiGCode" in text
    assert "M109" not in text and "M190" not in text


def test_solid_takes_several_times_longer_than_its_shell(engine, paper_profile, tmp_path):
    solid = slice_(tmp_path, paper_profile, box(40, 40, 30), "solid")
    shell = slice_(tmp_path, paper_profile, open_shell_box(40, 40, 30, 0.8), "shell")
    ratio = solid.print_time_s / shell.print_time_s
    assert ratio > 3.0, ratio
    assert solid.filament_mm > 5 * shell.filament_mm


def test_slicing_reports_progress_and_can_be_cancelled(engine, paper_profile, tmp_path):
    seen = []
    token = CancelToken()

    def progress(stage, fraction):
        seen.append((stage, fraction))
        if fraction > 0.02:
            token.cancel()

    out = tmp_path / "cancelled.gcode"
    with pytest.raises(Cancelled):
        slice_model(box(60, 60, 40), out, paper_profile, task=Task(progress=progress, cancel=token))
    assert not out.exists()
    assert any(stage.startswith("slicing:") for stage, _ in seen)
    done = []
    slice_model(
        box(10, 10, 5), tmp_path / "ok.gcode", paper_profile, task=Task(progress=lambda s, f: done.append(f))
    )
    assert done[-1] == pytest.approx(1.0) and done == sorted(done)


def test_too_large_is_refused_with_the_overflow(engine, paper_profile, tmp_path):
    with pytest.raises(ModelTooLarge, match=r"too wide \(X\)") as info:
        slice_(tmp_path, paper_profile, box(230, 100, 50), "big")
    message = str(info.value)
    assert "223 x 223 x 205" in message and "230.0 x 100.0 x 50.0" in message
    assert re.search(r"(\d+\.\d) mm too wide", message).group(1) == f"{230 - (223 - 2 * 20 * 0.4):.1f}"
    with pytest.raises(ModelTooLarge, match="too tall"):
        slice_(tmp_path, paper_profile, box(50, 50, 210), "tall")
    # a manual turn that lays the tall box down makes it fit
    flat = Orientation(rotation_from_euler_deg(90, 0, 0), "lying")
    result = slice_model(
        box(50, 50, 210),
        tmp_path / "lying.gcode",
        paper_profile,
        {
            "adhesion_type": "none",
            "infill_sparse_density": 0,
            "top_bottom_thickness": 0.2,
            "wall_line_count": 1,
            "support_enable": False,
        },
        orientation=flat,
        threads=1,
    )
    assert result.size_mm[2] == pytest.approx(50, abs=0.01)


def test_missing_engine_says_how_to_get_it(monkeypatch):
    monkeypatch.setenv(engine_mod.ENGINE_ENV, "/nonexistent/CuraEngine")
    with pytest.raises(engine_mod.EngineMissing, match="apt-get install cura-engine"):
        engine_mod.find_engine()
    with pytest.raises(engine_mod.EngineMissing, match=r"Ultimaker Cura 4\.13"):
        engine_mod.engine_version()


def test_engine_version(engine):
    assert re.fullmatch(r"\d+\.\d+\.\d+.*", engine_mod.engine_version())


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".3mf"])
def test_other_model_formats(engine, paper_profile, tmp_path, suffix):
    path = tmp_path / f"box{suffix}"
    box(15, 15, 5).export(path)
    result = slice_model(path, tmp_path / "f.gcode", paper_profile, threads=1)
    reference = slice_model(box(15, 15, 5), tmp_path / "r.gcode", paper_profile, threads=1)
    assert result.print_time_s == pytest.approx(reference.print_time_s, rel=0.02)
    assert result.model == path.name


def test_auto_orientation_keeps_the_faster_pose_and_reports_both(engine, paper_profile, tmp_path):
    model = mushroom()  # cap on top: needs support; upside down it needs none
    asis = slice_(tmp_path, paper_profile, model, "asis")
    auto = slice_model(model, tmp_path / "auto.gcode", paper_profile, orientation="auto", threads=1, top_k=2)
    assert auto.print_time_s < asis.print_time_s
    assert (auto.support_filament_mm or 0) < asis.support_filament_mm
    chosen = [c for c in auto.orientation_candidates if c["chosen"]]
    assert len(chosen) == 1
    assert chosen[0]["print_time_s"] == pytest.approx(auto.print_time_s, rel=0.01)
    assert all("support_volume_mm3" in c for c in auto.orientation_candidates)
    tried = [c for c in auto.orientation_candidates if c["print_time_s"] is not None]
    assert len(tried) == 2


ORPHAN_SCRIPT = """
import sys
from pathlib import Path
from acetadesk.printing.slicing.engine import run_engine
run_engine(Path(sys.argv[1]), [])
"""


@pytest.mark.skipif(not engine_mod.orphan_guard(), reason="needs Linux's setpriv --pdeathsig")
def test_an_engine_dies_with_the_slicing_process_killed_outright(tmp_path):
    """kill -9 of the process that slices: its engine must not slice on for minutes by itself."""
    import signal
    import sys
    import time

    pid_file = tmp_path / "engine.pid"
    fake = tmp_path / "CuraEngine"
    fake.write_text(f"#!/bin/sh\necho $$ > {pid_file}\nexec sleep 120\n")
    fake.chmod(0o755)
    slicer = subprocess.Popen([sys.executable, "-c", ORPHAN_SCRIPT, str(fake)])
    try:
        deadline = time.monotonic() + 30
        while not (pid_file.exists() and pid_file.read_text().strip()) and time.monotonic() < deadline:
            time.sleep(0.05)
        engine_pid = int(pid_file.read_text())
        os.kill(engine_pid, 0)  # it runs
        slicer.send_signal(signal.SIGKILL)
        slicer.wait(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(engine_pid, 0)
            except ProcessLookupError:
                break
            # a zombie until init reaps it counts as gone
            if Path(f"/proc/{engine_pid}/stat").read_text().split()[2] == "Z":
                break
            time.sleep(0.05)
        else:
            os.kill(engine_pid, signal.SIGKILL)
            pytest.fail("the engine outlived the process that started it")
    finally:
        if slicer.poll() is None:
            slicer.kill()
