"""Cura's definitions flattened and evaluated: the leaf settings the engine reads follow the user's."""

from __future__ import annotations

import math

import pytest

from acetadesk.printing.slicing.cura_definitions import DefinitionTree
from acetadesk.printing.slicing.cura_formula import Formula, SettingsError
from acetadesk.printing.slicing.profiles import parse_assignments

LW = 0.4  # the shipped profile's line width (the nozzle's); Cura's UM2+ quality would give 0.35


def ev(source: str, **values):
    return Formula(source).evaluate(lambda name: values[name], {})


def test_formula_arithmetic_and_conditionals():
    assert ev("(a * 100) / b * (2 if p == 'grid' else 1)", a=0.35, b=20, p="grid") == pytest.approx(3.5)
    assert ev("math.ceil(round(t / h, 4))", t=0.8, h=0.3) == 3
    assert ev("max(map(abs, [-3, 2]))") == 3
    assert ev("all(p != 'surface' for p in ['normal', 'both'])") is True
    assert ev("x > 1 and y or 7", x=2, y=0) == 7
    assert ev("float('inf') if not r else 4", r=False) == math.inf


@pytest.mark.parametrize(
    "source",
    [
        "__import__('os').system('true')",
        "().__class__.__bases__",
        "open('/etc/passwd')",
        "(lambda: 1)()",
        "math.__dict__",
        "2 ** 100000",
        "'a' * 10**9",
        "{1: 2}",
    ],
)
def test_formula_refuses_what_settings_never_need(source):
    with pytest.raises(SettingsError):
        Formula(source).evaluate(lambda name: 1, {})


def test_inheritance_is_flattened_with_overrides(cura_resources):
    tree = DefinitionTree("ultimaker2_plus", cura_resources)
    assert tree.chain == ["fdmprinter", "ultimaker", "ultimaker2", "ultimaker2_plus"]
    assert tree.get("machine_width", "value") == 223  # ultimaker2 override
    assert tree.get("machine_height", "value") == 205
    assert tree.get("machine_acceleration", "value") == 3000
    # ultimaker2_plus turns speed_infill into a formula of speed_print
    assert tree.get("speed_infill", "value").source == "speed_print"
    assert "infill_line_distance" in tree.settings["infill_sparse_density"].children
    assert tree.settings["infill_line_distance"].is_leaf


def test_paper_profile_leaf_values(paper_profile):
    r = paper_profile.resolve()
    # infill 100% as lines of 0.4 mm: lines 0.4 mm apart (the engine reads only this)
    assert r["infill_sparse_density"] == 100
    assert r["infill_pattern"] == "lines"
    assert r["infill_line_distance"] == pytest.approx(LW)
    # support lines at 5%: 0.4 * 100 / 5
    assert r["support_line_distance"] == pytest.approx(8.0)
    assert r["support_pattern"] == "lines"
    assert r["support_angle"] == 70
    assert r.global_values["support_enable"] is True
    # every speed follows speed_print through the nozzle variant's and quality's formulas
    assert r["speed_print"] == 60
    assert r["speed_infill"] == 60
    assert r["speed_wall"] == 50  # ceil(60 * 50 / 60), quality
    assert r["speed_wall_0"] == 40  # max(speed_wall - 10, 1), nozzle variant
    assert r["speed_wall_x"] == 50
    assert r["speed_topbottom"] == 30  # ceil(60 * 30 / 60), quality
    assert r["speed_layer_0"] == 30
    assert r["speed_support"] == r["speed_wall_0"]
    assert r["speed_travel"] == 150
    assert r.global_values["layer_height"] == 0.2
    assert r["layer_height_0"] == pytest.approx(0.27)  # round(0.4 / 1.5, 2), UM2+ definition
    # the profile's 0.4 mm lines reach every line width (Cura's UM2+ default: 0.35)
    for key in (
        "line_width",
        "wall_line_width_0",
        "wall_line_width_x",
        "skin_line_width",
        "infill_line_width",
        "support_line_width",
        "skirt_brim_line_width",
    ):
        assert r[key] == pytest.approx(LW), key
    assert r["wall_line_count"] == 2  # two walls fill the 0.8 mm shell
    assert r["material_print_temperature"] == 200  # generic PLA for the UM2+
    assert r.global_values["material_bed_temperature"] == 60
    assert r["material_diameter"] == pytest.approx(2.85)
    assert r["machine_nozzle_size"] == pytest.approx(0.4)
    # the printer's real limits reach the engine's time estimate
    assert r.global_values["machine_acceleration"] == 3000
    assert r.global_values["machine_max_feedrate_x"] == 300
    assert r.global_values["machine_max_feedrate_y"] == 300
    assert r.global_values["machine_gcode_flavor"] == "RepRap (Marlin/Sprinter)"


def test_without_the_profiles_line_width_cura_derives_the_um2_default(paper_profile):
    from dataclasses import replace

    bare = replace(
        paper_profile,
        settings={
            k: v for k, v in paper_profile.settings.items() if k not in ("line_width", "wall_thickness")
        },
    )
    r = bare.resolve()
    # machine_nozzle_size * 0.875 (the UM2+ 0.4 mm variant), then through every child line width
    assert r["line_width"] == pytest.approx(0.35) and r["wall_line_width_0"] == pytest.approx(0.35)
    assert r["infill_line_distance"] == pytest.approx(0.35)
    assert r["wall_line_count"] == 2  # wall_thickness 0.7 from the quality profile


@pytest.mark.parametrize(
    ("user", "leaf", "expected"),
    [
        ({"infill_sparse_density": 20}, "infill_line_distance", LW * 100 / 20 * 2),  # grid below 25%
        (
            {"infill_sparse_density": 50, "infill_pattern": "triangles"},
            "infill_line_distance",
            LW * 100 / 50 * 3,
        ),
        ({"infill_sparse_density": 0}, "infill_line_distance", 0),
        ({"support_infill_rate": 15}, "support_line_distance", LW * 100 / 15),
        ({"support_infill_rate": 10, "support_pattern": "grid"}, "support_line_distance", LW * 100 / 10 * 2),
        ({"speed_print": 40}, "speed_wall_0", math.ceil(40 * 50 / 60) - 10),
        ({"speed_print": 40}, "speed_topbottom", math.ceil(40 * 30 / 60)),
        ({"speed_print": 40}, "speed_infill", 40),
        ({"speed_print": 40}, "speed_support_infill", math.ceil(40 * 50 / 60) - 10),
        ({"speed_travel": 100}, "speed_travel_layer_0", 50),
        ({"wall_thickness": 1.6}, "wall_line_count", 4),
        ({"wall_line_count": 3}, "wall_line_count", 3),
        ({"layer_height": 0.1}, "top_layers", 8),  # ceil(0.75 / 0.1)
        ({"adhesion_type": "brim", "brim_width": 4}, "brim_line_count", math.ceil(4 / LW)),
        ({"support_angle": 45}, "support_angle", 45),
        ({"material_print_temperature": 210}, "material_print_temperature_layer_0", 210),
    ],
)
def test_user_settings_reach_the_leaves(paper_profile, user, leaf, expected):
    r = paper_profile.resolve(user)
    assert r[leaf] == pytest.approx(expected)


def test_support_off_and_support_type_are_global(paper_profile):
    r = paper_profile.resolve({"support_enable": False, "support_type": "buildplate"})
    assert r.global_values["support_enable"] is False
    assert r.global_values["support_type"] == "buildplate"
    assert r.extruder_values["support_enable"] is False  # not per extruder: the global value


def test_flavor_changes_start_gcode_and_heating(paper_profile):
    marlin = paper_profile.resolve(flavor="marlin")
    ulti = paper_profile.resolve(flavor="ultigcode")
    assert marlin.global_values["machine_gcode_flavor"] == "RepRap (Marlin/Sprinter)"
    assert "G28" in marlin.global_values["machine_start_gcode"]
    assert "E10" in marlin.global_values["machine_start_gcode"]  # primes
    assert marlin.global_values["material_bed_temp_prepend"] is True  # engine heats before start
    assert ulti.global_values["machine_gcode_flavor"] == "UltiGCode"
    assert "G28" not in ulti.global_values["machine_start_gcode"]


def test_start_gcode_tokens_are_expanded(paper_profile):
    r = paper_profile.resolve(
        {"machine_start_gcode": "M190 S{material_bed_temperature}\nM109 S{material_print_temperature}\nG28"}
    )
    assert r.global_values["machine_start_gcode"].splitlines()[:2] == ["M190 S60.0", "M109 S200.0"]
    # the user's start G-code heats, so the engine must not heat again before it
    assert r.global_values["material_bed_temp_prepend"] is False
    assert r.global_values["material_print_temp_prepend"] is False


def test_bad_settings_say_what_to_do(paper_profile):
    with pytest.raises(SettingsError, match="did you mean infill_sparse_density"):
        paper_profile.resolve({"infill_sparse_densty": 20})
    with pytest.raises(SettingsError, match="not one of"):
        paper_profile.resolve({"support_pattern": "spaghetti"})
    with pytest.raises(SettingsError, match="float"):
        paper_profile.resolve({"layer_height": "thin"})
    with pytest.raises(SettingsError, match="KEY=VALUE"):
        parse_assignments(["layer_height"])
    assert parse_assignments(["layer_height=0.1", "support_enable=false"]) == {
        "layer_height": "0.1",
        "support_enable": "false",
    }
    assert paper_profile.resolve(parse_assignments(["support_enable=false"]))["support_enable"] is False
