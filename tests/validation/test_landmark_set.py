"""The Validate tab's landmark pairs (Qt-free): numbering, pairing, move/delete, checks, files."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from acetadesk.base.errors import ValidationError
from acetadesk.validation.landmark_set import (
    PAIR_COLOURS,
    LandmarkSet,
    pair_colour,
    pair_colour_hex,
    write_landmark_file,
)
from acetadesk.validation.landmarks import Landmarks, read_landmarks

PTS = np.array([[0, 0, 0], [30, 0, 0], [0, 25, 0], [0, 0, 20], [12, 14, 9]], dtype=float)


def filled(n: int = 5) -> LandmarkSet:
    ls = LandmarkSet()
    for p in PTS[:n]:
        ls.add("planned", p)
        ls.add("printed", p + np.array([5.0, -2.0, 1.0]))
    return ls


def test_clicks_fill_pairs_in_either_order():
    ls = LandmarkSet()
    assert ls.add("planned", [1, 2, 3]) == 0
    assert ls.add("planned", [4, 5, 6]) == 1  # all planned points first ...
    assert ls.add("printed", [7, 8, 9]) == 0  # ... then the printed ones fill pairs 1, 2
    assert ls.selected == ("printed", 0)
    assert ls.add("printed", [1, 1, 1]) == 1
    assert ls.add("printed", [2, 2, 2]) == 2  # a third pair, planned point still missing
    assert ls.counts() == {"planned": 2, "printed": 3, "complete": 2}
    assert ls.add("planned", [3, 3, 3]) == 2  # fills the gap
    a, b, idx = ls.complete_pairs()
    assert idx == [0, 1, 2] and a.shape == b.shape == (3, 3)


def test_pair_colours_are_shared_and_distinct():
    assert len(set(PAIR_COLOURS)) == len(PAIR_COLOURS) >= 10
    assert pair_colour(0) == pair_colour(len(PAIR_COLOURS))
    assert pair_colour_hex(0) == "#1f78b5"


def test_move_and_delete_renumber():
    ls = filled(4)
    ls.move("planned", 1, [9, 9, 9])
    assert np.allclose(ls.point("planned", 1), [9, 9, 9])
    rev = ls.revision
    ls.remove("planned", 0)  # one point: the pair stays with a gap, numbers unchanged
    assert len(ls) == 4 and ls.point("planned", 0) is None and ls.revision > rev
    assert ls.add("planned", [0, 0, 1]) == 0  # the next click on the plan fills that gap
    ls.remove_pair(1)  # a whole pair: later pairs move up one number
    assert len(ls) == 3 and np.allclose(ls.point("planned", 1), PTS[2])
    ls.select("printed", 2)
    assert ls.remove_selected() and ls.selected is None
    ls.remove("planned", 2)  # now empty on both sides: the pair goes
    assert len(ls) == 2
    assert not ls.remove_selected()
    ls.clear("printed")
    assert ls.counts() == {"planned": 2, "printed": 0, "complete": 0}
    ls.clear()
    assert len(ls) == 0


def test_checks_give_readable_errors():
    ls = filled(2)
    ls.add("planned", PTS[2])
    with pytest.raises(ValidationError, match="at least 3") as err:
        ls.check()
    assert "3 (printed)" in str(err.value)  # says which pair lacks which point
    line = LandmarkSet()
    for t in (0.0, 10.0, 20.0, 30.0):
        line.add("planned", [t, 2 * t, 0.0])
        line.add("printed", [t, 2 * t, 5.0])
    with pytest.raises(ValidationError, match="one line"):
        line.check()
    with pytest.raises(ValidationError):
        LandmarkSet().add("planned", [np.nan, 0, 0])
    a, b = filled(4).check()
    assert a.shape == b.shape == (4, 3)


def test_residuals_under_a_transform():
    ls = filled(5)
    m = np.eye(4)
    m[:3, 3] = [-5, 2, -1]  # the exact printed -> planned motion
    assert np.allclose(ls.residuals(m), 0.0)
    ls.add("planned", [1, 1, 1])
    res = ls.residuals(np.eye(4))
    assert res[-1] is None and res[0] == pytest.approx(np.sqrt(30))


@pytest.mark.parametrize("name", ["lm.json", "lm.mrk.json", "lm.fcsv"])
def test_export_and_import_round_trip(tmp_path, name):
    ls = filled(5)
    ls.add("planned", [7, 7, 7])  # pair 6 has no printed point
    path = tmp_path / name
    assert ls.export_file("printed", path) == [5]
    assert ls.export_file("planned", tmp_path / f"planned_{name}") == []
    back = read_landmarks(path)
    assert np.allclose(back.points, ls.complete_pairs()[1]) and back.labels[0] == "1"
    other = LandmarkSet()
    assert other.import_file("planned", tmp_path / f"planned_{name}") == 6
    assert other.import_file("printed", path) == 5
    assert other.counts() == {"planned": 6, "printed": 5, "complete": 5}
    assert np.allclose(other.complete_pairs()[0], PTS)
    with pytest.raises(ValidationError, match="no landmark"):
        LandmarkSet().export_file("planned", tmp_path / "empty.json")
    with pytest.raises(ValidationError, match=r"\.fcsv"):
        write_landmark_file(tmp_path / "x.txt", back)


def test_import_pairs_by_label_when_both_files_name_their_points(tmp_path):
    names = ["ASIS", "AIIS", "pubis", "ischium"]
    write_landmark_file(tmp_path / "a.mrk.json", Landmarks(PTS[:4], names))
    order = [2, 0, 3, 1]
    write_landmark_file(tmp_path / "b.fcsv", Landmarks(PTS[order] + 1.0, [names[k] for k in order]))
    ls = LandmarkSet()
    ls.import_file("planned", tmp_path / "a.mrk.json")
    ls.import_file("printed", tmp_path / "b.fcsv")
    a, b, _ = ls.complete_pairs()
    assert np.allclose(b - a, 1.0)  # matched by name, not by order


def test_tab_tasks_import_without_qt():
    """The child process of the Validate tab imports its tasks and the landmark set without Qt."""
    code = textwrap.dedent("""
        import importlib.abc, sys
        class NoQt(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("PySide6", "shiboken6", "pyvistaqt", "pyqtgraph"):
                    raise ImportError(name + " is blocked")
        sys.meta_path.insert(0, NoQt())
        import acetadesk.tasks.validate_tasks, acetadesk.validation.landmark_set
        print("OK")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "OK" in out.stdout, out.stderr[-2000:]


def test_pairs_round_trip_through_json_and_bad_entries_are_refused():
    ls = LandmarkSet()
    ls.add("planned", (1.0, 2.0, 3.0))
    ls.add("printed", (4.0, 5.0, 6.5))
    ls.add("planned", (7.0, 8.0, 9.0))  # a pair left half done
    ls.pairs[0].label = "ASIS"
    back = LandmarkSet.from_json(json.loads(json.dumps(ls.to_json())))
    assert back.to_json() == ls.to_json()
    assert back.counts() == {"planned": 2, "printed": 1, "complete": 1}
    assert back.pairs[0].label == "ASIS" and back.pairs[1].printed is None
    assert len(LandmarkSet.from_json(None)) == 0
    with pytest.raises(ValidationError, match="pair 2"):
        LandmarkSet.from_json([{"planned": [1, 2, 3]}, {"planned": [1, "x", 3]}])
    with pytest.raises(ValidationError, match="pair 1"):
        LandmarkSet.from_json([{"printed": [1, 2, float("nan")]}])
