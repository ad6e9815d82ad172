"""Landmark files in the three formats, Slicer's RAS/LPS field, pairing, and clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from acetadesk.base.errors import ValidationError
from acetadesk.validation.landmarks import (
    Landmarks,
    pair_landmarks,
    read_landmarks,
    write_landmarks_json,
)

POINTS_LPS = np.array([[10.5, -20.25, 30.0], [-4.0, 7.5, 12.0], [0.0, 1.0, -8.5], [3.0, 3.0, 3.0]])
RAS = POINTS_LPS * [-1, -1, 1]


def _fcsv(path: Path, header_system: str | None, pts: np.ndarray) -> Path:
    lines = ["# Markups fiducial file version = 4.11"]
    if header_system is not None:
        lines.append(f"# CoordinateSystem = {header_system}")
    lines.append("# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID")
    for i, (x, y, z) in enumerate(pts):
        lines.append(f"vtkMRMLMarkupsFiducialNode_{i},{x},{y},{z},0,0,0,1,1,1,0,F-{i + 1},,")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    ("system", "stored"),
    [("LPS", POINTS_LPS), ("RAS", RAS), ("0", RAS), ("1", POINTS_LPS), (None, RAS)],
)
def test_fcsv_is_read_in_lps_whatever_system_it_was_saved_in(tmp_path, system, stored):
    lm = read_landmarks(_fcsv(tmp_path / "a.fcsv", system, stored))
    np.testing.assert_allclose(lm.points, POINTS_LPS)
    assert lm.labels == ["F-1", "F-2", "F-3", "F-4"]


@pytest.mark.parametrize(("system", "stored"), [("LPS", POINTS_LPS), ("RAS", RAS)])
def test_mrk_json_is_read_in_lps(tmp_path, system, stored):
    doc = {
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/"
        "Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [
            {
                "type": "Fiducial",
                "coordinateSystem": system,
                "coordinateUnits": "mm",
                "controlPoints": [
                    {
                        "id": str(i + 1),
                        "label": f"P-{i + 1}",
                        "position": list(p),
                        "positionStatus": "defined",
                    }
                    for i, p in enumerate(stored)
                ],
            }
        ],
    }
    path = tmp_path / "a.mrk.json"
    path.write_text(json.dumps(doc))
    lm = read_landmarks(path)
    np.testing.assert_allclose(lm.points, POINTS_LPS)
    assert lm.labels[0] == "P-1"


def test_mrk_json_keeps_unplaced_points_as_gaps_so_pairs_keep_their_order(tmp_path):
    cps = [{"label": f"F-{i}", "position": list(p)} for i, p in enumerate(POINTS_LPS)]
    cps[1] = {"label": "F-1", "positionStatus": "undefined"}
    path = tmp_path / "b.mrk.json"
    path.write_text(json.dumps({"markups": [{"type": "Fiducial", "controlPoints": cps}]}))
    planned = read_landmarks(path)
    assert np.isnan(planned.points[1]).all()
    printed = Landmarks(POINTS_LPS + 1.0)
    a, b, labels = pair_landmarks(planned, printed)
    assert len(a) == 3 and labels == ["F-0", "F-2", "F-3"]
    np.testing.assert_allclose(b - a, 1.0)


@pytest.mark.parametrize("form", ["list", "dicts", "object_ras"])
def test_plain_json_forms(tmp_path, form):
    if form == "list":
        doc = POINTS_LPS.tolist()
    elif form == "dicts":
        doc = [{"label": f"L{i}", "position": p} for i, p in enumerate(POINTS_LPS.tolist())]
    else:
        doc = {"coordinate_system": "RAS", "points": RAS.tolist()}
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    np.testing.assert_allclose(read_landmarks(path).points, POINTS_LPS)


def test_written_json_reads_back(tmp_path):
    lm = Landmarks(POINTS_LPS, ["a", "b", "c", "d"])
    write_landmarks_json(tmp_path / "w.json", lm)
    back = read_landmarks(tmp_path / "w.json")
    np.testing.assert_allclose(back.points, POINTS_LPS)
    assert back.labels == lm.labels


def test_pairs_by_label_when_both_files_use_the_same_labels():
    planned = Landmarks(POINTS_LPS, ["a", "b", "c", "d"])
    printed = Landmarks(POINTS_LPS[[2, 0, 3, 1]] + 5.0, ["c", "a", "d", "b"])
    a, b, _ = pair_landmarks(planned, printed)
    np.testing.assert_allclose(b - a, 5.0)


def test_unequal_counts_say_what_to_do():
    with pytest.raises(ValidationError, match="in pairs"):
        pair_landmarks(Landmarks(POINTS_LPS), Landmarks(POINTS_LPS[:3], ["x", "y", "z"]))


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("x.json", "{not json", "not valid JSON"),
        ("x.json", "[[1, 2], [3, 4, 5]]", "three numbers"),
        ("x.txt", "1,2,3", ".json, .mrk.json or .fcsv"),
        ("x.fcsv", "# CoordinateSystem = IJK\n1,2,3,4\n", "not RAS or LPS"),
        ("x.fcsv", "# columns = id,x,y,z\nF,1,two,3\n", "cannot read a point"),
    ],
)
def test_bad_files_give_a_clear_error(tmp_path, name, text, match):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ValidationError, match=match):
        read_landmarks(path)


def test_missing_file(tmp_path):
    with pytest.raises(ValidationError, match="No landmark file"):
        read_landmarks(tmp_path / "nope.fcsv")
