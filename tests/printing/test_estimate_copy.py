"""Estimates of big models slice a decimated copy; the print's slice the model; known poses are reused.

The engine is replaced by `FakeEngine` (monkeypatched `slicer.slice_placed`): it records what it
was given to slice (triangles, pose height) and answers a print time from the pose, so that engine
runs can be counted and the fastest pose is known in advance.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from acetadesk.printing.slicing import estimate_copy as estimate_copy_mod
from acetadesk.printing.slicing import slicer
from acetadesk.printing.slicing.estimate import EstimateCache, estimate_model, model_digest
from acetadesk.printing.slicing.estimate_copy import copy_note, deviation_mm, estimate_copy

from .conftest import box
from .fake_engine import FakeEngine

SPHERE_FACES = 20_480  # trimesh's icosphere, 5 subdivisions


@pytest.fixture
def small_budget(monkeypatch):
    """A copy above 10 k triangles, of 4 k: the behaviour of the 200 k / 140 k budget on a small sphere."""
    monkeypatch.setattr(estimate_copy_mod, "COPY_ABOVE_FACES", 10_000)
    monkeypatch.setattr(estimate_copy_mod, "COPY_FACES", 4_000)


@pytest.fixture
def sphere_stl(tmp_path) -> Path:
    path = tmp_path / "sphere.stl"
    trimesh.creation.icosphere(subdivisions=5, radius=20.0).export(path)
    return path


def _pose_engine(monkeypatch, seconds_for_height) -> FakeEngine:
    fake = FakeEngine(seconds_for_height)
    monkeypatch.setattr(slicer, "slice_placed", fake)
    return fake


def test_a_mesh_within_the_budget_is_sliced_as_it_is():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    chosen = estimate_copy(mesh, above_faces=len(mesh.faces))
    assert chosen.mesh is mesh and not chosen.is_copy and chosen.record() is None
    assert copy_note(chosen.record()) == ""


def test_a_mesh_above_the_budget_gets_a_decimated_copy_with_its_measured_deviation():
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=20.0)
    chosen = estimate_copy(mesh, above_faces=10_000, faces=4_000)
    rec = chosen.record()
    assert chosen.is_copy and 3_900 <= chosen.triangles <= 4_000
    assert rec["model_triangles"] == SPHERE_FACES and rec["triangles"] == chosen.triangles
    # a 4 k-triangle sphere of 20 mm lies within a few hundredths of a mm of the 20 k one, not on it
    assert 0 < rec["deviation_mean_mm"] <= rec["deviation_p99_mm"] <= rec["deviation_max_mm"] < 0.2
    assert "4 k-triangle copy (of 20 k)" in copy_note(rec)


def test_the_deviation_measures_how_far_the_copy_lies():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    shifted = mesh.copy()
    shifted.apply_translation((0.0, 0.0, 1.0))
    mean, _p99, worst = deviation_mm(mesh, shifted, samples=2_000)
    assert 0.3 < mean < 1.0 and worst == pytest.approx(1.0, abs=0.05)
    assert deviation_mm(mesh, mesh, samples=2_000)[2] < 1e-6


def test_a_big_model_is_estimated_on_its_copy_and_says_so(
    monkeypatch, small_budget, sphere_stl, paper_profile, tmp_path
):
    fake = _pose_engine(monkeypatch, lambda h: 3600.0)
    est = estimate_model(sphere_stl, paper_profile, top_k=1, keep_gcode=tmp_path / "kept.gcode")
    assert [r["triangles"] for r in fake.runs] == [est.triangles] and est.triangles <= 4_000
    data = est.to_json()
    assert data["sliced_copy"]["model_triangles"] == SPHERE_FACES
    assert data["sliced_copy"]["deviation_max_mm"] > 0 and "copy" in est.copy_note
    assert not (tmp_path / "kept.gcode").exists()  # a copy's G-code is never kept: it cannot be printed
    full = estimate_model(sphere_stl, paper_profile, top_k=1, copy=False, keep_gcode=tmp_path / "full.gcode")
    assert fake.runs[-1]["triangles"] == SPHERE_FACES and full.sliced_copy is None
    assert (tmp_path / "full.gcode").is_file() and full.copy_note == ""


def test_the_cache_keeps_estimates_on_a_copy_apart_from_full_ones(
    monkeypatch, small_budget, sphere_stl, paper_profile, tmp_path
):
    fake = _pose_engine(monkeypatch, lambda h: 3600.0)
    cache = EstimateCache(tmp_path / "cache")
    estimate_model(sphere_stl, paper_profile, top_k=1, cache=cache)
    estimate_model(sphere_stl, paper_profile, top_k=1, cache=cache)
    assert len(fake.runs) == 1  # the second came from the cache
    full = estimate_model(sphere_stl, paper_profile, top_k=1, cache=cache, copy=False)
    assert len(fake.runs) == 2 and full.triangles == SPHERE_FACES
    assert len(list(cache.folder.glob("*.json"))) == 2
    digest = model_digest(sphere_stl)
    key = cache.key(digest, paper_profile, copy=[10_000, 4_000])
    assert key != cache.key(digest, paper_profile, copy=None)
    assert key != cache.key(digest, paper_profile, copy=[200_000, 140_000])


def test_the_print_slice_always_slices_the_whole_model(monkeypatch, small_budget, sphere_stl, tmp_path):
    from acetadesk.base.progress import Task
    from acetadesk.tasks.print_tasks import slice_for_print

    fake = _pose_engine(monkeypatch, lambda h: 3600.0)
    slice_for_print(Task(), str(sphere_stl), str(tmp_path / "p.gcode"), None, "marlin", np.eye(3).tolist())
    slice_for_print(Task(), str(sphere_stl), str(tmp_path / "q.gcode"), None, "marlin", None)  # auto
    assert len(fake.runs) >= 2 and {r["triangles"] for r in fake.runs} == {SPHERE_FACES}


# a 80 x 40 x 20 mm block: ranked lowest first (no support anywhere), so its poses stand 20, 20, 40 mm
# high in the order they are tried; the fake times decide which wins
def _block(tmp_path) -> Path:
    path = tmp_path / "block.stl"
    box(80, 40, 20).export(path)
    return path


def test_known_poses_are_not_sliced_again_and_a_faster_one_wins(monkeypatch, paper_profile, tmp_path):
    fake = _pose_engine(monkeypatch, lambda h: 1000.0 + 10.0 * abs(h - 40.0))  # the 40 mm pose is fastest
    model = _block(tmp_path)
    first = estimate_model(model, paper_profile, top_k=1)
    assert len(fake.runs) == 1 and fake.runs[0]["height"] == 20.0 and first.print_time_s == 1200.0
    refined = estimate_model(model, paper_profile, top_k=3, known=[json.loads(json.dumps(first.to_json()))])
    assert len(fake.runs) == 3  # two more poses; the first one's figures were reused
    assert [r["height"] for r in fake.runs[1:]] == [20.0, 40.0]
    assert refined.print_time_s == 1000.0 and refined.size_mm[2] == pytest.approx(40.0)
    sliced = [c for c in refined.orientation_candidates if c["print_time_s"] is not None]
    assert len(sliced) == 3 and sum(c["chosen"] for c in sliced) == 1
    assert sliced[0]["print_time_s"] == 1200.0  # the known pose, with the first estimate's time


def test_when_the_known_pose_stays_the_fastest_its_estimate_is_kept(monkeypatch, paper_profile, tmp_path):
    fake = _pose_engine(monkeypatch, lambda h: 1000.0 + 10.0 * h)  # the lowest pose is fastest
    model = _block(tmp_path)
    first = estimate_model(model, paper_profile, top_k=1)
    refined = estimate_model(
        model, paper_profile, top_k=3, known=[first.to_json()], keep_gcode=tmp_path / "r.gcode"
    )
    assert len(fake.runs) == 3 and refined.print_time_s == first.print_time_s == 1200.0
    assert refined.layer_count == first.layer_count
    assert refined.size_mm == pytest.approx(first.size_mm, abs=0.01)
    assert not (tmp_path / "r.gcode").exists()  # nothing new was sliced for the winner
    chosen = [c for c in refined.orientation_candidates if c["chosen"]]
    assert chosen[0]["rotation"] == next(c for c in first.orientation_candidates if c["chosen"])["rotation"]


def test_a_known_pose_of_another_mesh_is_sliced(monkeypatch, paper_profile, tmp_path):
    fake = _pose_engine(monkeypatch, lambda h: 1000.0 + 10.0 * h)
    model = _block(tmp_path)
    first = estimate_model(model, paper_profile, top_k=1).to_json()
    first["triangles"] = 999  # as if estimated on another mesh
    estimate_model(model, paper_profile, top_k=2, known=[first])
    assert len(fake.runs) == 3


def test_refine_pose_moves_the_model_on_the_bed_only_when_a_faster_pose_wins(
    monkeypatch, paper_profile, tmp_path
):
    from acetadesk.base.progress import Task
    from acetadesk.tasks.print_tasks import estimate_case, refine_pose

    monkeypatch.setenv("ACETADESK_ESTIMATE_CACHE", str(tmp_path / "cache"))
    fake = _pose_engine(monkeypatch, lambda h: 1000.0 + 10.0 * abs(h - 40.0))
    model = str(_block(tmp_path))
    out = str(tmp_path / "out")
    first = estimate_case(Task(), {"shell": model}, paper_profile.id, out)
    assert len(fake.runs) == 1 and first["placement"]["size_mm"][2] == pytest.approx(20.0)
    res = refine_pose(Task(), model, "shell", paper_profile.id, out, known=first["estimates"]["shell"])
    assert len(fake.runs) == 3 and res["changed"]
    assert res["placement"]["size_mm"][2] == pytest.approx(40.0)
    assert Path(res["placement"]["placed"]).is_file()
    again = refine_pose(Task(), model, "shell", paper_profile.id, out, known=res["estimate"])
    assert len(fake.runs) == 3 and not again["changed"] and again["placement"] is None  # cached


def test_the_cli_line_says_when_a_model_was_estimated_on_a_copy(
    monkeypatch, small_budget, sphere_stl, tmp_path, capsys
):
    from acetadesk.cli import main

    monkeypatch.setenv("ACETADESK_ESTIMATE_CACHE", str(tmp_path / "cache"))
    small = tmp_path / "small.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=10.0).export(small)
    fake = _pose_engine(monkeypatch, lambda h: 3600.0)
    assert main(["estimate", str(sphere_stl), str(small), "--orient", "asis"]) == 0
    lines = capsys.readouterr().out.splitlines()
    big_line = next(line for line in lines if line.startswith("sphere.stl:"))
    small_line = next(line for line in lines if line.startswith("small.stl:"))
    assert "4 k-triangle copy (of 20 k)" in big_line and "copy" not in small_line
    assert main(["estimate", str(sphere_stl), "--orient", "asis", "--full-mesh"]) == 0
    assert "copy" not in capsys.readouterr().out and fake.runs[-1]["triangles"] == SPHERE_FACES


def test_the_bed_shows_the_copy_but_the_fit_is_judged_on_the_model(
    monkeypatch, small_budget, sphere_stl, tmp_path
):
    import pyvista as pv

    from acetadesk.base.progress import Task
    from acetadesk.tasks.print_tasks import chosen_rotation, estimate_case

    monkeypatch.setenv("ACETADESK_ESTIMATE_CACHE", str(tmp_path / "cache"))
    fake = _pose_engine(monkeypatch, lambda h: 3600.0)
    res = estimate_case(Task(), {"shell": str(sphere_stl)}, None, str(tmp_path / "out"))
    est, placement = res["estimates"]["shell"], res["placement"]
    assert fake.runs[0]["triangles"] == est["triangles"] <= 4_000 and "gcode" not in est
    shown = pv.read(placement["placed"])
    assert shown.n_cells == est["triangles"]  # the estimate's copy, not a second decimation
    full = trimesh.load(sphere_stl)
    turned = np.asarray(full.vertices) @ chosen_rotation(est).T
    assert placement["size_mm"] == pytest.approx(list(np.ptp(turned, axis=0)), abs=1e-6)
    assert shown.bounds[4] == pytest.approx(0.0, abs=0.05)  # standing on the plate
