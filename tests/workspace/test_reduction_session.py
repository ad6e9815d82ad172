"""The Reduce step's model without Qt: the fragment file, the table, nudges, the gates."""

from __future__ import annotations

import time

import numpy as np
import pytest

from acetadesk.base.errors import ReductionError
from acetadesk.imaging.files import write_volume_file
from acetadesk.imaging.volume import Volume
from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import reduce_fragments
from acetadesk.reduction.synthetic import broken_bone
from acetadesk.tasks.reduce_task import ReductionResult
from acetadesk.workspace import Workspace
from acetadesk.workspace.reduction import OPEN_FRAGMENTS_FIRST, ReductionSession, guess_side
from acetadesk.workspace.steps import action_gates, step_gate
from tests.reduction.shapes import toy_bone


@pytest.fixture(scope="module")
def reduced():
    mask, vol = toy_bone()
    broken = broken_bone(mask, vol, [np.array([0.2, 1.0, 0.3])], seed=3)
    red = reduce_fragments(broken.labels, vol, mask)
    return vol, broken, ReductionResult(red, 0.0, dict(red.timings_s), "", "")


def test_fragment_file_is_read_checked_and_summarised(tmp_path, reduced):
    vol, broken, _ = reduced
    path = write_volume_file(vol.with_array(broken.labels.astype(np.uint8)), tmp_path / "frag.nii.gz")
    s = ReductionSession()
    assert s.summary() == OPEN_FRAGMENTS_FIRST
    with pytest.raises(ReductionError, match="Open the fragment labels first"):
        s.check_ready()
    labels = ReductionSession.read_fragments(path, vol)
    s.fragments_opened(labels, path, vol)
    assert s.summary().startswith("2 fragments: main fragment ")
    assert s.selected == 1 and s.result is None
    with pytest.raises(ReductionError, match="not the CT's"):
        ReductionSession.read_fragments(path, Volume(np.zeros((5, 5, 5), np.int16), vol.spacing, vol.origin))
    # LPS: +x is the patient's left
    left = np.zeros_like(broken.labels)
    left[:, :, -10:] = 1
    assert guess_side(left, vol) == "left" and guess_side(left[:, :, ::-1], vol) == "right"


def test_nudges_move_the_fragment_and_the_table_follows(reduced):
    vol, broken, result = reduced
    s = ReductionSession()
    s.fragments_opened(broken.labels, "frag.nii.gz", vol)
    s.take(result)
    rows = {r.label: r for r in s.rows()}
    assert rows[1].translation_mm == 0.0 and not rows[2].nudged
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
    s.reset(2)
    assert s.matrix(2) == pytest.approx(computed) and not s.rows()[1].nudged
    with pytest.raises(ReductionError, match="axis"):
        s.nudge(2, axis=3, mm=1.0)


def test_reduce_step_and_actions_gate_on_a_ct_fragments_and_a_result(tmp_path, reduced):
    vol, broken, result = reduced
    ws = Workspace()
    assert not step_gate(ws, "reduce").open
    ws.new_case(vol, tmp_path / "ct.nrrd", None, time.time())
    assert step_gate(ws, "reduce").open
    gates = action_gates(ws, working=False)
    assert not gates["reduce"].open and "Open the fragment labels first" in gates["reduce"].why
    ws.reducing.fragments_opened(broken.labels, "f.nii.gz", vol)
    ws.reducing.take(result)
    gates = action_gates(ws, working=False)
    assert gates["reduce"].open and gates["reduced_model"].open
    assert not action_gates(ws, working=True)["reduce"].open
    ws.new_case(vol, tmp_path / "ct.nrrd", None, time.time())  # a new CT: its own reduction
    assert ws.reducing.result is None and ws.reducing.labels is None
