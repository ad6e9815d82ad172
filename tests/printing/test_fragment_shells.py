"""One shell per fragment: watertight bodies over their own fragment, the clearance apart, printed
as separate islands by CuraEngine, exported as STLs and as a 3MF of named, coloured objects."""

from __future__ import annotations

import pytest
import trimesh

from acetadesk.segmentation.fragments import split_fragments
from acetadesk.surface.fragment_shells import (
    DEFAULT_CLEARANCE_MM,
    FragmentShells,
    bodies_coverage,
    body_paths,
    filter_fragments,
    read_3mf_objects,
    write_fragment_models,
)
from tests.segmentation.test_fragments import LEFT, RIGHT, blocks

pytestmark = [pytest.mark.slow]


@pytest.fixture(scope="module")
def shells():
    vol, _ = blocks()
    fragments = split_fragments(vol, vol.array >= 250, [LEFT, RIGHT])
    return filter_fragments(fragments, vol)


def test_one_watertight_body_per_fragment_the_clearance_apart(shells):
    assert len(shells.bodies) == 2
    for body in shells.bodies:
        assert body.result.checks is not None and body.result.checks.printable
        assert body.own_area_share >= 0.95
    assert shells.min_gap_mm >= DEFAULT_CLEARANCE_MM
    # the contact faces are kept apart, yet stay close to where the bone broke
    assert shells.min_gap_mm < DEFAULT_CLEARANCE_MM + 0.6


def test_the_bodies_together_are_measured_against_the_whole_bone(shells):
    cov = shells.coverage
    assert cov is not None and cov.outer_voxels > 1000
    assert cov.far_share < 0.01 and cov.uncovered_share < 0.05  # both blocks are covered
    assert set(cov.kind_voxels) == {"outside", "opened", "inside"}  # told against the wraps
    assert shells.report()["coverage"]["uncovered_share"] == round(cov.uncovered_share, 4)
    assert not shells.bodies[0].result.intermediates  # the wraps are let go after the measure
    # one body alone leaves the other fragment's bone uncovered, and the measure says so
    vol, _ = blocks()
    fragments = split_fragments(vol, vol.array >= 250, [LEFT, RIGHT])
    alone = bodies_coverage(
        FragmentShells(shells.bodies[:1], DEFAULT_CLEARANCE_MM), fragments.labels > 0, vol
    )
    assert alone.uncovered_share > 0.3 and alone.outer_voxels == cov.outer_voxels


def test_exports_stl_per_body_and_a_3mf_of_named_coloured_objects(shells, tmp_path):
    written = write_fragment_models(shells, tmp_path / "shell.stl")
    assert written[1:] == body_paths(tmp_path / "shell.stl", shells.bodies)
    whole = trimesh.load(written[0])
    assert len(whole.split(only_watertight=False)) >= 2
    for path, body in zip(written[1:], shells.bodies, strict=True):
        assert len(trimesh.load(path).faces) == body.shell.n_cells
    (threemf,) = write_fragment_models(shells, tmp_path / "shell.3mf")
    objects = read_3mf_objects(threemf)  # lxml, as a 3MF reader sees it
    assert [o["name"] for o in objects] == ["main fragment", "fragment 2"]
    assert objects[0]["colour"] == "#E69F00FF" and objects[1]["colour"] == "#56B4E9FF"
    scene = trimesh.load(threemf)  # and back through trimesh
    assert sorted(scene.geometry) == ["fragment 2", "main fragment"]
    assert [len(scene.geometry[b.name].faces) for b in shells.bodies] == [
        b.shell.n_cells for b in shells.bodies
    ]


def test_curaengine_prints_the_bodies_as_separate_islands(shells, engine, tmp_path):
    from acetadesk.printing.slicing.gcode_islands import layer_islands
    from acetadesk.printing.slicing.slicer import slice_model

    stl = write_fragment_models(shells, tmp_path / "both.stl")[0]
    slice_model(str(stl), tmp_path / "both.gcode")
    islands = layer_islands(tmp_path / "both.gcode")
    assert len(islands) > 20
    assert min(islands.values()) >= 2, {k: v for k, v in islands.items() if v < 2}


def test_slicer_fuses_bodies_closer_than_the_measured_limit(engine, tmp_path):
    """The measurement behind the default, kept true: 0.02 mm apart fuse, 0.05 mm stay apart."""
    from acetadesk.printing.slicing.gcode_islands import layer_islands
    from acetadesk.printing.slicing.slicer import slice_model

    counts = {}
    for gap in (0.02, 0.05):
        a = trimesh.creation.box((12, 12, 2))
        b = a.copy()
        a.apply_translation((-6 - gap / 2, 0, 1))
        b.apply_translation((6 + gap / 2, 0, 1))
        path = tmp_path / f"pair_{gap}.stl"
        trimesh.util.concatenate([a, b]).export(path)
        slice_model(str(path), tmp_path / f"pair_{gap}.gcode")
        counts[gap] = set(layer_islands(tmp_path / f"pair_{gap}.gcode").values())
    assert counts == {0.02: {1}, 0.05: {2}}
