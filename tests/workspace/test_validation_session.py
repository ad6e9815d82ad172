"""The Validate step's work without Qt: what it refuses, what a result changes, the report copy."""

from __future__ import annotations

import time

import numpy as np
import pytest

from acetadesk.imaging.volume import Volume
from acetadesk.workspace import Workspace
from acetadesk.workspace.validation_session import ValidationInputError


@pytest.fixture
def ws(tmp_path) -> Workspace:
    w = Workspace()
    ct = Volume(np.zeros((4, 4, 4), np.int16), (1.0, 1.0, 1.0))
    w.new_case(ct, tmp_path / "ct.nrrd", None, time.time())
    return w


def _scratch(tmp_path):
    counter = iter(range(1000))
    return lambda stem, suffix="": tmp_path / f"{stem}-{next(counter)}{suffix}"


def _four_pairs(ws, shift=(0.0, 0.0, 0.0)) -> None:
    for p in ((0, 0, 0), (10, 0, 0), (0, 10, 0), (0, 0, 10)):
        ws.validation.landmarks.add("planned", p)
        ws.validation.landmarks.add("printed", tuple(np.add(p, shift)))


def test_missing_inputs_are_sentences_and_nothing_starts(ws, tmp_path):
    s = ws.validating
    with pytest.raises(ValidationInputError, match="Choose the printed model"):
        s.plan_load("", _scratch(tmp_path), {})
    with pytest.raises(ValidationInputError, match="make the shell first"):
        s.plan_validation(ws, str(tmp_path), _scratch(tmp_path))
    ws.models["shell"] = object()
    with pytest.raises(ValidationInputError, match="Choose the printed model"):
        s.plan_validation(ws, str(tmp_path / "nowhere.stl"), _scratch(tmp_path))


def test_another_printed_model_clears_its_landmarks_and_pairs_must_be_on_the_model_named(ws, tmp_path):
    s = ws.validating
    _four_pairs(ws)
    assert s.loaded("a.stl", {"name": "a"}) is None  # the first model keeps the pairs placed on it
    assert s.landmark_pairs("a.stl")[0].shape == (4, 3)
    with pytest.raises(ValidationInputError, match=r"placed on a\.stl"):
        s.landmark_pairs("b.stl")
    assert "cleared" in s.loaded("b.stl", {"name": "b"})
    assert ws.validation.landmarks.counts()["printed"] == 0


def test_a_result_is_recorded_with_its_residuals_and_the_report_copied(ws, tmp_path):
    s = ws.validating
    _four_pairs(ws, shift=(1.0, 0.0, 0.0))
    s.loaded("a.stl", {"name": "a"})
    ws.models["shell"] = object()
    planned = s.plan_validation(ws, "a.stl", _scratch(tmp_path), s.landmark_pairs("a.stl"))
    assert planned.surface == {"name": "a"} and planned.tolerance_mm == ws.validation.tolerance_mm
    report = tmp_path / "report"
    report.mkdir()
    (report / "report.html").write_text("<html></html>")
    matrix = np.eye(4)
    matrix[0, 3] = -1.0  # the print moved back onto the plan
    res = {"summary": {"mad_mm": 0.2, "passed": True, "method": "landmarks"}, "matrix": matrix.tolist()}
    res["report_dir"] = str(report)
    s.finished(ws, planned, res)
    assert ws.validation.last_result["passed"] is True
    step = ws.case.record[-1]
    assert step.step == "validate" and step.parameters["landmark_pairs"] == 4
    assert np.allclose(s.current_residuals(), 0.0)
    ws.validation.landmarks.add("planned", (5, 5, 5))  # the pairs changed since: no residuals shown
    assert s.current_residuals() is None
    copy = s.save_report(tmp_path, "Case A")
    assert (copy / "report.html").is_file() and copy.name.startswith("validation-Case A-")


def test_the_result_lines_give_the_papers_numbers_in_order():
    from acetadesk.workspace.validation_session import summary_lines

    res = {
        "summary": {"registration_rms_mm": 0.4, "n": 12345, "mad_mm": 0.21, "within_tolerance": 0.93},
        "registration": {"n_landmarks": 5, "landmark_rms_mm": 0.8},
        "matrix": np.eye(4).tolist(),
        "rotation_deg": 2.5,
    }
    res["summary"]["method"] = "landmarks"
    lines = summary_lines(res)
    assert lines[:4] == [
        "Registration RMS: 0.40 mm",
        "Vertices N: 12,345",
        "MAD: 0.21 mm",
        "Within tolerance: 93.0 %",
    ]
    assert "Landmarks: 5 pairs, RMS 0.80 mm" in lines and lines[-1].startswith(
        "Print moved onto the plan: 2.5°"
    )
