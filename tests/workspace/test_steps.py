"""The step and action gates, without Qt: what may be done now, and the sentence when not."""

from __future__ import annotations

import time

import numpy as np
import pytest

from acetadesk.imaging.volume import Volume
from acetadesk.workspace import Workspace
from acetadesk.workspace.steps import STEPS, action_gates, step_gate


def _cube() -> Volume:
    a = np.full((10, 10, 10), -1000, np.int16)
    a[3:7, 3:7, 3:7] = 1000
    return Volume(a, (1.0, 1.0, 1.0))


def test_each_step_opens_when_what_it_needs_exists_and_says_what_to_do_before(tmp_path):
    ws = Workspace()
    closed = {k: step_gate(ws, k) for k, _ in STEPS}
    assert [k for k, g in closed.items() if g.open] == ["load", "room"]
    assert "Load a CT first" in closed["segment"].why
    ws.new_case(_cube(), tmp_path / "ct.nrrd", None, time.time())
    assert step_gate(ws, "segment").open
    filter_gate = step_gate(ws, "filter")
    assert not filter_gate.open and "Threshold the bone first" in filter_gate.why
    ws.edit("threshold", lower_hu=500, upper_hu=3000)
    assert step_gate(ws, "filter").open
    assert "Make the shell first" in step_gate(ws, "print").why
    ws.models["shell"] = object()
    assert step_gate(ws, "print").open and step_gate(ws, "validate").open
    with pytest.raises(ValueError, match="no step"):
        step_gate(ws, "cook")


def test_actions_need_their_inputs_and_wait_for_a_running_task(tmp_path):
    ws = Workspace()
    gates = action_gates(ws, working=False)
    assert not gates["export_shell"].open and "Make the shell first" in gates["export_shell"].why
    assert not gates["save"].open and not gates["undo"].open
    ws.new_case(_cube(), tmp_path / "ct.nrrd", None, time.time())
    ws.edit("threshold", lower_hu=500, upper_hu=3000)
    gates = action_gates(ws, working=False)
    assert gates["save"].open and gates["undo"].open and gates["filter"].open
    assert not gates["redo"].open and not gates["export_shell"].open
    busy = action_gates(ws, working=True)
    assert not busy["filter"].open and "running task" in busy["filter"].why
    assert busy["save"].open  # saving is queued behind the task, not refused
