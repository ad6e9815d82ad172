"""The Filter step with fragments, without the window: one body per fragment, kept, saved, reopened,
exported; one joined shell when asked; a new shell drops the old bodies."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from acetadesk.base.errors import FilterError
from acetadesk.base.progress import Task
from acetadesk.surface.fragment_shells import DEFAULT_CLEARANCE_MM, read_3mf_objects
from acetadesk.workspace import Workspace
from acetadesk.workspace import work as ws_work
from acetadesk.workspace.fragment_filter import (
    bodies,
    export_bodies,
    fragments_for_filter,
    result_text,
)
from acetadesk.workspace.fragment_work import make_fragment_shells
from tests.segmentation.test_fragments import LEFT, RIGHT, blocks

pytestmark = [pytest.mark.slow]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    from acetadesk.imaging.files import write_volume_file

    tmp = tmp_path_factory.mktemp("fragfilter")
    vol, _ = blocks()
    ct = write_volume_file(vol, tmp / "ct.nii.gz")
    ws = Workspace()
    ws.new_case(vol, ct, None, 0.0)
    ws.edit("threshold", lower_hu=250.0, upper_hu=3071.0)
    ws.edit("fragment_seed", point_mm=LEFT)
    ws.edit("fragment_seed", point_mm=RIGHT)
    fragments = fragments_for_filter(ws)
    assert fragments is not None and fragments.count == 2
    _mask, vol, params, revision = ws.filter_inputs()
    stages = []
    task = Task(lambda stage, f: stages.append(f))
    result = make_fragment_shells(fragments, vol, params, ws.fragment_filter.clearance_mm, tmp, task)
    ws.shell_made(
        result.models, result.sections, result.report, result.files, revision, {}, 0.0, result.body_sections
    )
    return ws, result, stages, tmp


def test_one_watertight_body_per_fragment_in_its_colour_with_the_text(made):
    ws, result, stages, _ = made
    got = bodies(ws)
    assert [b.label for b in got] == [1, 2]
    assert [b.name for b in got] == ["main fragment", "fragment 2"]
    assert got[0].colour == (0xE6, 0x9F, 0x00) and got[1].colour == (0x56, 0xB4, 0xE9)
    assert all(b.watertight for b in got) and all(b.own_area_share >= 0.95 for b in got)
    assert set(ws.body_sections) == {1, 2}
    frag = result.report["fragments"]
    assert frag["min_gap_mm"] >= DEFAULT_CLEARANCE_MM
    text = result_text(result.report)
    assert text.startswith("2 bodies, one per fragment: main fragment: watertight")
    assert f"clearance {DEFAULT_CLEARANCE_MM:.2f}" in text and "smallest gap between bodies" in text
    # the shell the Print step gets is the union of the bodies (printed in place)
    assert ws.models["shell"].n_cells == sum(b.mesh.n_cells for b in got)
    assert stages == sorted(stages) and stages[-1] == 1.0 and len(stages) > 10


def test_saved_with_the_case_and_reopened(made):
    ws, _, _, tmp = made
    ws.fragment_filter.set_clearance(0.6)
    ws.case_folder = tmp / "case.acetacase"
    payload = ws.save_payload()
    payload.write()
    ws.saved(payload)
    reopened = ws_work.read_case(tmp / "case.acetacase", Task())
    again = Workspace()
    again.restore(
        reopened.opened,
        reopened.volume,
        reopened.labelmap,
        reopened.models,
        reopened.sections,
        reopened.surface,
        reopened.reduction,
        reopened.body_sections,
    )
    before, after = bodies(ws), bodies(again)
    assert [(b.label, b.name, b.colour) for b in after] == [(b.label, b.name, b.colour) for b in before]
    for a, b in zip(before, after, strict=True):
        assert a.mesh.n_cells == b.mesh.n_cells
        assert np.allclose(a.mesh.bounds, b.mesh.bounds, atol=1e-3)
    assert set(again.body_sections) == {1, 2}
    assert again.fragment_filter.clearance_mm == 0.6
    assert not again.shell_stale
    ws.fragment_filter.set_clearance(DEFAULT_CLEARANCE_MM)


def test_exports_all_in_one_per_fragment_folder_and_3mf(made, tmp_path):
    ws, _, _, _ = made
    written = export_bodies(ws, tmp_path / "case_fragments.stl")
    assert [p.name for p in written] == [
        "case_fragments.stl",
        "case_fragments_1_main-fragment.stl",
        "case_fragments_2_fragment-2.stl",
    ]
    assert len(trimesh.load(written[0]).split(only_watertight=False)) >= 2
    folder = export_bodies(ws, tmp_path / "case_fragments")
    assert [p.name for p in folder] == ["fragment_1_main-fragment.stl", "fragment_2_fragment-2.stl"]
    (threemf,) = export_bodies(ws, tmp_path / "case.3mf")
    objects = read_3mf_objects(threemf)
    assert [(o["name"], o["colour"]) for o in objects] == [
        ("main fragment", "#E69F00FF"),
        ("fragment 2", "#56B4E9FF"),
    ]


def test_one_joined_shell_when_asked_and_a_clearance_the_slicer_fuses_is_refused(made):
    ws, _, _, _ = made
    with pytest.raises(FilterError, match=r"between 0\.05 mm"):
        ws.fragment_filter.set_clearance(0.01)
    ws.fragment_filter.per_fragment = False
    try:
        assert fragments_for_filter(ws) is None
    finally:
        ws.fragment_filter.per_fragment = True
    assert fragments_for_filter(ws) is not None


def test_a_single_shell_after_a_fragmented_one_drops_its_bodies(tmp_path):
    vol, _ = blocks()
    ws = Workspace()
    ws.new_case(vol, tmp_path / "ct.nii.gz", None, 0.0)
    ws.case.models = {"shell": {"file": "models/shell.stl"}, "fragment_1": {"file": "models/fragment_1.stl"}}
    ws.unsaved_models = {"fragment_1": tmp_path / "x.stl"}
    box = trimesh.creation.box((5, 5, 5))
    from acetadesk.surface.mesh import make_mesh

    shell = make_mesh(np.asarray(box.vertices), np.asarray(box.faces))
    ws.shell_made({"shell": shell}, None, {}, {"shell": tmp_path / "shell.stl"}, 0, {}, 0.0)
    assert "fragment_1" not in ws.case.models and "fragment_1" not in ws.unsaved_models
    assert bodies(ws) == [] and ws.body_sections == {}
