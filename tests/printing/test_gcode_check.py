"""The completeness and content check of a print job (pure: no port, no thread)."""

from __future__ import annotations

from pathlib import Path

import pytest

from acetadesk.printing.gcode import GcodeError
from acetadesk.printing.gcode_check import IncompleteJob, NotGcode, check_print_file

from .test_connection import write_job


def complete(tmp_path: Path, **kw) -> Path:
    return write_job(tmp_path / "job.gcode", **kw)


def edited(tmp_path: Path, old: str, new: str) -> Path:
    path = complete(tmp_path, moves=40, layers=4)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_complete_job_passes_with_its_counts(tmp_path):
    checked = check_print_file(complete(tmp_path, moves=100, layers=10, heat=True))
    assert (checked.commands, checked.moves, checked.layer_count) == (100 + 4 + 6, 100, 10)
    assert checked.flavor == "Marlin" and checked.total_time_s == 600.0
    assert checked.still_matches(tmp_path / "job.gcode")
    (tmp_path / "job.gcode").write_text("changed\n")
    assert not checked.still_matches(tmp_path / "job.gcode")


@pytest.mark.parametrize(
    ("old", "new", "error", "words"),
    [
        (";LAYER:3\n", ";LAYER:5\n", IncompleteJob, "out of order"),
        (";LAYER_COUNT:4\n", ";LAYER_COUNT:3\n", IncompleteJob, "more layers"),
        (";TIME:600\n", ";TIME:900\n", IncompleteJob, "600 s of the 900 s"),
        (";LAYER_COUNT:4\n", "", IncompleteJob, "cannot show that it is complete"),
        (";End of Gcode\n", "", IncompleteJob, "stops in layer 3 of 4, without the end G-code"),
        (";End of Gcode\n", ";End of Gcode\nG1 X1 Y1\n", IncompleteJob, "goes on after its end"),
        ("G92 E0\n", "G92 E0\nhello world\n", NotGcode, "'hello world'"),
        ("G92 E0\n", "G92 E0\nG1 X1 \xe9\n", NotGcode, "not a G-code command"),
        ("G92 E0\n", "G92 E0\nG1 " + "X1 " * 30 + "\n", NotGcode, "characters long"),
        ("G92 E0\n", "G92 E0\n\x00\x01\x02\n", NotGcode, "binary data"),
        (";FLAVOR:Marlin", ";FLAVOR:UltiGCode", GcodeError, "print cold over USB"),
    ],
)
def test_damaged_jobs_are_refused_with_the_reason(tmp_path, old, new, error, words):
    path = edited(tmp_path, old, new)
    with pytest.raises(error, match=words):
        check_print_file(path)


def test_empty_layers_left_out_at_the_top_are_fine(tmp_path):
    # CuraEngine counts an empty top layer in ;LAYER_COUNT: but writes no ;LAYER: for it
    path = edited(tmp_path, ";LAYER_COUNT:4\n", ";LAYER_COUNT:5\n")
    assert check_print_file(path).layer_count == 5


def test_comments_after_the_end_mark_are_fine_and_ultigcode_goes_to_the_card(tmp_path):
    path = edited(tmp_path, ";End of Gcode\n", ';End of Gcode\n;SETTING_3 {"global_quality": "x"}\n')
    assert check_print_file(path).layer_count == 4
    ulti = edited(tmp_path, ";FLAVOR:Marlin", ";FLAVOR:UltiGCode")
    assert check_print_file(ulti, "sd-card").flavor == "UltiGCode"
    assert check_print_file(ulti, "sd-upload").flavor == "UltiGCode"


def test_a_slice_of_curaengine_passes(engine, small_box_stl, tmp_path):
    from acetadesk.printing.slicing.slicer import slice_model

    result = slice_model(small_box_stl, tmp_path / "box.gcode", orientation="asis")
    checked = check_print_file(result.gcode_path)
    assert checked.layer_count == result.layer_count and checked.moves > 100


def test_a_missing_file_says_so(tmp_path):
    with pytest.raises(GcodeError, match="cannot read"):
        check_print_file(tmp_path / "nothing.gcode")
