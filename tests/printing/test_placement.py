"""Placement: the acetabular cup is found, the paper's pose lays the wing down with the cup up, the
automatic choice keeps the cup free of support, and support from the plate only stays off the model."""

from __future__ import annotations

import json

import manifold3d
import numpy as np
import pytest

from acetadesk.printing.slicing import profiles as profiles_mod
from acetadesk.printing.slicing.placement import (
    PAPER_POSE_LABEL,
    Orientation,
    find_cup,
    paper_orientation,
    rotation_from_euler_deg,
    score_geometry,
    wing_axis,
)
from acetadesk.printing.slicing.slicer import build_volume, rank_orientations, slice_model

from .conftest import box, to_trimesh


def cup_block(size=(44.0, 44.0, 24.0), radius=18.0):
    """A block with a hemispherical pocket in its top face: a cup opening towards +z."""
    x, y, z = size
    block = manifold3d.Manifold.cube((x, y, z), True).translate((0, 0, z / 2))
    pocket = manifold3d.Manifold.sphere(radius, 96).translate((0, 0, z))
    return to_trimesh(block - pocket)


def winged_cup():
    """A thin plate (the iliac wing, 90 x 70 x 3 mm) with a cup block on its +z side, opening +z."""
    wing = manifold3d.Manifold.cube((90, 70, 3), True).translate((0, 0, 1.5))
    x, y, z = 44.0, 44.0, 24.0
    block = manifold3d.Manifold.cube((x, y, z), True).translate((0, 0, 3 + z / 2))
    pocket = manifold3d.Manifold.sphere(18.0, 96).translate((0, 0, 3 + z))
    return to_trimesh(wing + block - pocket)


def opening_after(orientation, cup):
    """The cup's opening direction on the plate."""
    return np.asarray(orientation.rotation) @ cup.opening


def test_find_cup_on_a_pocket_and_not_on_a_box():
    cup = find_cup(cup_block())
    assert cup is not None
    assert abs(cup.radius_mm - 18.0) <= 2.0
    assert np.allclose(cup.center, (0, 0, 24), atol=2.5)
    assert cup.opening @ (0, 0, 1) > 0.95
    assert cup.area_mm2 > 0.6 * 2 * np.pi * 18**2
    assert find_cup(box(40, 40, 20)) is None


def test_cup_overhang_counts_a_cup_facing_down(paper_profile):
    model = cup_block()
    cup = find_cup(model)
    resolved = paper_profile.resolve()
    volume = build_volume(paper_profile, resolved)
    up = score_geometry(model, Orientation(np.eye(3), "cup up"), volume, 70, cup=cup)
    flipped = Orientation(rotation_from_euler_deg(180, 0, 0), "cup down")
    down = score_geometry(model, flipped, volume, 70, cup=cup)
    assert up.cup_overhang_mm2 == 0
    # facing down, the floor of the pocket within 20 degrees of flat needs support: 2 pi r^2 (1 - cos 20)
    assert down.cup_overhang_mm2 == pytest.approx(2 * np.pi * 18**2 * (1 - np.cos(np.radians(20))), rel=0.3)


def test_paper_pose_lays_the_wing_down_and_the_cup_up():
    model = winged_cup()
    model.apply_transform(np.r_[np.c_[rotation_from_euler_deg(180, 0, 30), np.zeros(3)], [[0, 0, 0, 1]]])
    cup = find_cup(model)
    assert cup is not None and cup.opening @ (0, 0, -1) > 0.95  # loaded upside down
    assert abs(wing_axis(model) @ (0, 0, 1)) > 0.95
    pose = paper_orientation(model, cup)
    assert pose is not None and pose.label == PAPER_POSE_LABEL
    assert opening_after(pose, cup) @ (0, 0, 1) > 0.95  # cup up
    heights = model.vertices @ np.asarray(pose.rotation)[2]
    assert heights.max() - heights.min() == pytest.approx(27.0, abs=0.5)  # on the wing's face
    assert paper_orientation(box(40, 30, 5)) is None  # no cup: no fossa to tell


def test_auto_keeps_the_cup_free_of_support(engine, paper_profile, tmp_path):
    model = cup_block()
    model.apply_transform(np.r_[np.c_[rotation_from_euler_deg(180, 0, 0), np.zeros(3)], [[0, 0, 0, 1]]])
    ranked = rank_orientations(model, paper_profile, paper_profile.resolve())
    as_loaded = next(r for _, r in ranked if r.label == "as loaded")
    assert not as_loaded.cup_clean and as_loaded.cup_overhang_mm2 > 100
    assert ranked[0][1].cup_clean
    fast = {"infill_sparse_density": 10}
    auto = slice_model(
        model, tmp_path / "auto.gcode", paper_profile, fast, orientation="auto", top_k=1, threads=1
    )
    cup = find_cup(model)
    chosen = next(c for c in auto.orientation_candidates if c["chosen"])
    assert opening_after(Orientation(np.array(chosen["rotation"]), ""), cup) @ (0, 0, 1) > 0.9
    assert chosen["cup_clean"] and chosen["print_time_s"] == auto.print_time_s
    assert auto.gcode_path.is_file() and not list(tmp_path.glob("acetadesk-orient-*"))
    paper = slice_model(model, tmp_path / "paper.gcode", paper_profile, fast, orientation="paper", threads=1)
    assert paper.orientation.startswith(PAPER_POSE_LABEL)


def test_support_type_buildplate_keeps_support_off_the_model(engine, paper_profile, tmp_path):
    # a table on a base: the top's underside lies above the base, so support could only stand on the model
    base = manifold3d.Manifold.cube((30, 30, 2), True).translate((0, 0, 1))
    leg = manifold3d.Manifold.cube((6, 6, 8), True).translate((0, 0, 6))
    top = manifold3d.Manifold.cube((30, 30, 2), True).translate((0, 0, 11))
    table = to_trimesh(base + leg + top)
    common = {"infill_sparse_density": 20}
    everywhere = slice_model(
        table, tmp_path / "e.gcode", paper_profile, {**common, "support_type": "everywhere"}, threads=1
    )
    plate = slice_model(
        table, tmp_path / "b.gcode", paper_profile, {**common, "support_type": "buildplate"}, threads=1
    )
    assert everywhere.support_filament_mm > 30  # 5% lines under a 30 x 30 mm top
    assert not plate.support_filament_mm


def test_closed_shell_gets_support_inside_only_when_it_may_stand_anywhere(engine, paper_profile, tmp_path):
    """The issue's point: a hollow 0.8 mm shell fills its cavity with support unless support may
    stand on the build plate only."""
    outer = manifold3d.Manifold.cube((30, 30, 16), True).translate((0, 0, 8))
    inner = manifold3d.Manifold.cube((28.4, 28.4, 14.4), True).translate((0, 0, 8))
    hollow = to_trimesh(outer - inner)
    everywhere = slice_model(
        hollow, tmp_path / "e.gcode", paper_profile, {"support_type": "everywhere"}, threads=1
    )
    plate = slice_model(
        hollow, tmp_path / "b.gcode", paper_profile, {"support_type": "buildplate"}, threads=1
    )
    assert everywhere.support_filament_mm > 50  # 5% lines under the 28 x 28 mm ceiling
    assert not plate.support_filament_mm
    assert plate.print_time_s < everywhere.print_time_s


def _profile_doc(revision: str) -> dict:
    path = profiles_mod.resources_dir() / "printers" / "ultimaker2_plus_paper.json"
    return {**json.loads(path.read_text()), "description": revision}


def test_untouched_user_copies_follow_the_shipped_profile(tmp_path, monkeypatch):
    bundled, user = tmp_path / "bundled", tmp_path / "user"
    bundled.mkdir()
    user.mkdir()
    monkeypatch.setattr(profiles_mod, "bundled_profiles_dir", lambda: bundled)
    monkeypatch.setattr(profiles_mod, "user_profiles_dir", lambda: user)
    shipped = bundled / "ultimaker2_plus_paper.json"
    shipped.write_text(json.dumps(_profile_doc("v1")))
    assert profiles_mod.get_profile("ultimaker2_plus_paper").description == "v1"
    shipped.write_text(json.dumps(_profile_doc("v2")))
    assert profiles_mod.get_profile("ultimaker2_plus_paper").description == "v2"  # never edited: updated
    edited = {**_profile_doc("mine")}
    (user / "ultimaker2_plus_paper.json").write_text(json.dumps(edited))
    shipped.write_text(json.dumps(_profile_doc("v3")))
    assert profiles_mod.get_profile("ultimaker2_plus_paper").description == "mine"  # edited: kept


def test_shipped_profile_prints_support_from_the_plate_only(paper_profile):
    """What the bench chose (docs/printing.md): no support in the shell's cavity or on its outer surface."""
    assert paper_profile.settings["support_type"] == "buildplate"
    resolved = paper_profile.resolve()
    assert resolved.global_values["support_type"] == "buildplate"
    assert resolved.global_values["support_enable"] is True and resolved["support_angle"] == 70


def test_manual_angles_turn_about_x_then_y_then_z_fixed_axes():
    # --orient 90,0,90: X takes +y to +z, then Z takes +x to +y (the CLI's documented order)
    r = rotation_from_euler_deg(90, 0, 90)
    assert np.allclose(r @ [1, 0, 0], [0, 1, 0]) and np.allclose(r @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(r @ [0, 0, 1], [1, 0, 0])
    # fixed axes: the same as Rz @ Ry @ Rx, not the other way round
    rx, ry, rz = (
        rotation_from_euler_deg(30, 0, 0),
        rotation_from_euler_deg(0, 40, 0),
        rotation_from_euler_deg(0, 0, 50),
    )
    assert np.allclose(rotation_from_euler_deg(30, 40, 50), rz @ ry @ rx)
    assert not np.allclose(rotation_from_euler_deg(30, 40, 50), rx @ ry @ rz)
