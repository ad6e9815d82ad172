"""The Reduce step's model without Qt: the case's fragments, the gates, nudges and their undo, the
reduction saved with the case and reopened, the reduced model offered to the Print step."""

from __future__ import annotations

import time

import numpy as np
import pytest

from acetadesk.base.errors import CaseError, ExportError, ReductionError
from acetadesk.base.progress import Task
from acetadesk.imaging.files import write_volume_file
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import reduce_fragments
from acetadesk.reduction.synthetic import broken_bone
from acetadesk.segmentation.fragment_files import fragments_from_labels
from acetadesk.surface.mesh import extract_surface
from acetadesk.tasks.filter_task import write_mask
from acetadesk.tasks.reduce_task import ReductionResult
from acetadesk.workspace import Workspace
from acetadesk.workspace import work as ws_work
from acetadesk.workspace.reduce_work import ModelInputs, fractured_side
from acetadesk.workspace.reduction import (
    FRAGMENTS_FIRST,
    STALE,
    ReductionSession,
    guess_side,
    read_fragment_file,
)
from acetadesk.workspace.steps import LOAD_FIRST, action_gates, next_step, step_gate
from tests.reduction.shapes import toy_bone


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    mask, vol = toy_bone()
    broken = broken_bone(mask, vol, [np.array([0.2, 1.0, 0.3])], seed=3)
    red = reduce_fragments(broken.labels, vol, mask)
    other = write_mask(tmp_path_factory.mktemp("other") / "other.npz", mask, vol)
    return vol, broken, ReductionResult(red, 0.0, dict(red.timings_s), "", str(other)), mask


def _case(tmp_path, vol, broken) -> Workspace:
    """A case on the broken bone's CT (a file, so that it reopens) with its fragments."""
    ct = write_volume_file(
        vol.with_array(np.where(broken.labels > 0, 1200, -1000).astype(np.int16)), tmp_path / "ct.nii.gz"
    )
    ws = Workspace()
    ws.new_case(vol, ct, None, time.time())
    fs = fragments_from_labels(broken.labels.astype(np.uint8), vol.voxel_volume_mm3)
    ws.fragments.take_file(fs, ws.labelmap.revision, "frag.nii.gz")
    return ws


def test_a_fragment_file_becomes_the_case_fragments_with_an_undo(tmp_path, reduced):
    vol, broken, _, _ = reduced
    path = write_volume_file(vol.with_array(broken.labels.astype(np.uint8)), tmp_path / "frag.nii.gz")
    ws = Workspace()
    ws.new_case(vol, tmp_path / "ct.nrrd", None, time.time())
    fs = read_fragment_file(path, vol)
    assert fs.count == 2 and fs.fragment(1).name == "main fragment"
    assert "2 fragments from frag.nii.gz" in ws.fragments.take_file(fs, ws.labelmap.revision, path.name)
    assert ws.reducing.summary(ws.fragments.fragments).startswith("2 fragments: main fragment ")
    assert ws.fragments.undo() == "Undid: Open fragments frag.nii.gz"
    assert ws.fragments.fragments is None
    assert ws.reducing.summary(None) == FRAGMENTS_FIRST
    with pytest.raises(ReductionError, match=r"Split the bone into its fragments first"):
        ws.reducing.check_ready(None)
    with pytest.raises(ReductionError, match="not the CT's"):
        read_fragment_file(path, Volume(np.zeros((5, 5, 5), np.int16), vol.spacing, vol.origin))
    left = np.zeros_like(broken.labels)
    left[:, :, -10:] = 1  # LPS: +x is the patient's left
    assert guess_side(left, vol) == "left" and guess_side(left[:, :, ::-1], vol) == "right"


def test_the_step_and_its_actions_say_why_they_are_closed(tmp_path, reduced):
    vol, broken, result, _ = reduced
    ws = Workspace()
    assert step_gate(ws, "reduce").why == LOAD_FIRST
    ws.new_case(vol, tmp_path / "ct.nrrd", None, time.time())
    gate = step_gate(ws, "reduce")
    assert not gate.open and gate.why == FRAGMENTS_FIRST
    assert next_step(ws, "filter") == "print"
    assert action_gates(ws, working=False)["open_fragment_file"].open
    fs = fragments_from_labels(broken.labels.astype(np.uint8), vol.voxel_volume_mm3)
    ws.fragments.take_file(fs, ws.labelmap.revision, "f.nii.gz")
    assert step_gate(ws, "reduce").open and next_step(ws, "filter") == "reduce"
    gates = action_gates(ws, working=False)
    assert gates["reduce"].open and not gates["reduced_model"].open
    ws.reducing.take(result, fs, 250.0, False)
    assert action_gates(ws, working=False)["reduced_model"].open
    assert not action_gates(ws, working=True)["reduce"].open
    assert fractured_side(ws) == ws.reducing.side
    ws.new_case(vol, tmp_path / "ct.nrrd", None, time.time())  # a new CT: its own reduction
    assert ws.reducing.result is None and not step_gate(ws, "reduce").open


def test_nudges_move_the_fragment_the_table_follows_and_undo_steps_back(reduced):
    vol, broken, result, _ = reduced
    s = ReductionSession()
    fs = fragments_from_labels(broken.labels.astype(np.uint8), vol.voxel_volume_mm3).renamed(
        2, "posterior wall"
    )
    s.take(result, fs, 250.0, False)
    rows = {r.label: r for r in s.rows()}
    assert rows[1].translation_mm == 0.0 and not rows[2].nudged and rows[2].name == "posterior wall"
    assert rows[2].residual_mm < rows[2].residual_before_mm
    computed = s.matrix(2).copy()
    for _ in range(3):
        s.nudge(2, axis=2, mm=1.0)
    assert s.matrix(2)[:3, 3] - computed[:3, 3] == pytest.approx([0.0, 0.0, 3.0])
    s.nudge(2, axis=0, deg=4.0)
    turned = rigid.relative(computed, s.matrix(2))
    assert rigid.angle_deg(turned) == pytest.approx(4.0, abs=1e-6)
    after = {r.label: r for r in s.rows()}
    assert after[2].nudged and after[2].residual_mm > rows[2].residual_mm + 0.3
    assert s.deviation(2).mean() > s.deviation(1).mean()
    assert s.nudged().fragment(2).matrix == pytest.approx(s.matrix(2))
    assert result.reduction.fragment(2).matrix == pytest.approx(computed)  # the result is kept
    assert s.undo() == "Undid the last nudge"
    assert s.matrix(2)[:3, 3] - computed[:3, 3] == pytest.approx([0.0, 0.0, 3.0], abs=1e-9)
    s.reset(2)
    assert s.matrix(2) == pytest.approx(computed) and not s.rows()[1].nudged
    s.undo()
    assert s.matrix(2)[:3, 3] - computed[:3, 3] == pytest.approx([0.0, 0.0, 3.0], abs=1e-9)
    with pytest.raises(ReductionError, match="axis"):
        s.nudge(2, axis=3, mm=1.0)
    new = fragments_from_labels(broken.labels.astype(np.uint8), vol.voxel_volume_mm3)
    assert not s.stale(fs) and s.stale(new) and s.summary(new).endswith(STALE)


def test_the_reduction_is_saved_with_the_case_and_reopened_as_it_was(tmp_path, reduced):
    vol, broken, result, mask = reduced
    ws = _case(tmp_path, vol, broken)
    fs = ws.fragments.fragments
    ws.reducing.side = "right"
    ws.reducing.take(result, fs, 250.0, True)
    ws.reducing.nudge(2, axis=1, mm=-2.0)
    ws.reducing.mode, ws.reducing.clearance_mm = "apart", 0.6
    reduced_mesh = extract_surface(broken.labels > 0, vol)
    ws.reduced_models_made(
        {"reduced": reduced_mesh, "mirror": reduced_mesh}, {"reduced": reduced_mesh, "mirror": reduced_mesh}
    )
    ws.set_print_model("reduced")
    payload = ws.save_payload()
    assert payload.reduction is not None
    folder = payload.write()
    ws.saved(payload)
    assert ws.save_payload().reduction is None  # nothing new: not written again
    ws.reducing.nudge(2, axis=1, mm=1.0)
    nudged = ws.save_payload()
    assert nudged.reduction is not None and nudged.reduction[1] is None  # the manifest alone
    ws.reducing.undo()
    ws.retarget(tmp_path / "moved")  # "Save as": everything into the new folder, the reduction too
    moved = ws.save_payload()
    assert moved.reduction is not None and moved.fragments is not None
    assert (moved.write() / "reduction.npz").is_file()
    saved = (folder / "case.json").read_text()
    assert '"template_source": "the patient\'s left hemipelvis mirrored' in saved

    r = ws_work.read_case(folder, Task())
    again = Workspace()
    again.restore(r.opened, r.volume, r.labelmap, r.models, r.sections, r.surface, r.reduction)
    s = again.reducing
    assert s.side == "right" and s.mode == "apart" and s.clearance_mm == 0.6 and s.used_separation
    assert s.matrix(2) == pytest.approx(ws.reducing.matrix(2))
    assert s.matrix(2)[:3, 3] - result.reduction.fragment(2).matrix[:3, 3] == pytest.approx([0, -2.0, 0])
    assert [(a.label, a.name, a.nudged) for a in s.rows()] == [
        (b.label, b.name, b.nudged) for b in ws.reducing.rows()
    ]
    assert [a.residual_mm for a in s.rows()] == pytest.approx([b.residual_mm for b in ws.reducing.rows()])
    assert s.other is not None and (s.other == mask).all()  # the mirror template's side came along
    assert not s.stale(again.fragments.fragments)
    ModelInputs.of(again, tmp_path)  # ready to make the models without reducing again
    assert again.save_payload().reduction is None
    assert {"reduced", "mirror"} <= set(again.models) and again.print_model == "reduced"
    assert again.models["reduced"].n_cells == reduced_mesh.n_cells


def test_the_print_step_takes_the_reduced_model_when_asked(tmp_path, reduced):
    vol, broken, _, mask = reduced
    ws = _case(tmp_path, vol, broken)
    assert not step_gate(ws, "print").open
    shell = extract_surface(mask, vol)
    ws.models.update({"shell": shell, "segmentation": shell})
    assert ws.print_meshes() == {"shell": shell, "segmentation": shell}
    reduced_mesh = extract_surface(broken.labels == 1, vol)
    ws.reduced_models_made({"reduced": reduced_mesh, "mirror": shell}, {})
    assert ws.printable_models() == ["shell", "reduced", "mirror"]
    ws.set_print_model("reduced")
    assert ws.print_meshes() == {"shell": reduced_mesh}  # no unfiltered comparison for it
    ws.shell_made({"shell": shell}, None, {}, {}, ws.labelmap.revision, {}, time.time())
    assert "reduced" in ws.models, "a new shell keeps the reduced model"
    with pytest.raises(CaseError, match="The mirror template is not made yet"):
        Workspace().set_print_model("mirror")


def test_apart_shells_made_before_are_offered_for_reuse_only_when_they_match(tmp_path, reduced):
    from types import SimpleNamespace

    from acetadesk.workspace.reduce_work import made_before

    vol, broken, result, _ = reduced
    ws = _case(tmp_path, vol, broken)
    ws.reducing.take(result, ws.fragments.fragments, 250.0, False)
    params = ws.filter_parameters.as_dict()
    body = extract_surface(broken.labels == 2, vol)
    ws.models.update({"shell": body, "fragment_2": body})  # the Filter step's body, CT position
    ws.filter_revision = ws.labelmap.revision
    ws.fragment_filter = SimpleNamespace(clearance_mm=0.4)
    assert made_before(ws, params) == {}  # no filter report: not known to be these parameters
    ws.case.filter_report = {"parameters": params}
    offered = made_before(ws, params)
    assert list(offered) == [2] and offered[2][0] == pytest.approx(np.eye(4)) and offered[2][1] is body
    ws.reducing.clearance_mm = 0.6
    assert made_before(ws, params) == {}  # another clearance
    at = rigid.motion(np.eye(3), (5.0, 0.0, 0.0))
    ws.reducing.bodies = {2: (at, body)}
    ws.reducing.bodies_key = (0.6, repr(sorted(params.items())))
    assert made_before(ws, params)[2][0] == pytest.approx(at)  # the last apart model's
    ws.reducing.mode = "apart"
    inputs = ModelInputs.of(ws, tmp_path)
    moved = inputs.made[2]
    want = rigid.apply(result.reduction.fragment(2).matrix @ np.linalg.inv(at), np.asarray(body.points))
    assert np.asarray(moved.points) == pytest.approx(want)


def test_an_apart_reduced_model_is_exported_as_its_bodies(tmp_path, reduced):
    from acetadesk.surface.fragment_shells import read_3mf_objects
    from acetadesk.surface.mesh import read_mesh
    from acetadesk.workspace.reduce_work import export_reduced

    vol, broken, _, _ = reduced
    ws = _case(tmp_path, vol, broken)
    with pytest.raises(ExportError, match="There is no reduced model yet"):
        export_reduced(ws, tmp_path / "none.stl")
    one, two = (extract_surface(broken.labels == k, vol) for k in (1, 2))
    union = extract_surface(broken.labels > 0, vol)
    ws.reduced_models_made({"reduced": union, "mirror": union}, {})
    ws.reducing.last_model = {"mode": "joined"}
    assert export_reduced(ws, tmp_path / "joined.3mf") == [tmp_path / "joined.3mf"]
    assert len(read_3mf_objects(tmp_path / "joined.3mf")) == 1  # one piece: one object
    ws.reducing.last_model = {"mode": "apart"}
    ws.reducing.bodies = {2: (np.eye(4), two), 1: (np.eye(4), one)}
    objects = read_3mf_objects(export_reduced(ws, tmp_path / "apart.3mf")[0])
    names = {f.label: f.name for f in ws.fragments.fragments.fragments}
    assert [o["name"] for o in objects] == [names[1], names[2]]
    assert [o["triangles"] for o in objects] == [one.n_cells, two.n_cells]
    assert all(o["colour"] for o in objects)  # each in its fragment's colour
    files = export_reduced(ws, tmp_path / "apart.stl")
    assert len(files) == 3 and files[0] == tmp_path / "apart.stl"
    assert read_mesh(files[0]).n_cells == union.n_cells  # all bodies in place, then one per fragment
    assert [read_mesh(f).n_cells for f in files[1:]] == [one.n_cells, two.n_cells]
    assert export_reduced(ws, tmp_path / "apart.ply") == [tmp_path / "apart.ply"]  # no bodies in a PLY
