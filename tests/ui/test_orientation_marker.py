"""The 3D view says where the patient's sides are, in letters large enough to read, and which
hemipelvis the separation kept (issue 19 "Why" 3, issue 24): a real CT in the real window."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QPushButton, QRadioButton

from acetadesk.ui.views.orientation_marker import EDGE_FONT_PX, KEPT_COLOUR, direction_letters, edge_letters


def test_letters_follow_the_camera() -> None:
    # seen from the front (camera anterior, looking posterior), head up: the patient's left on the right
    assert edge_letters((0, 1, 0), (0, 0, 1)) == {"right": "L", "left": "R", "top": "S", "bottom": "I"}
    # seen from behind: the left is on the left
    assert edge_letters((0, -1, 0), (0, 0, 1))["left"] == "L"
    # from the feet, front up (an axial slice as radiology shows it): left on the right
    assert edge_letters((0, 0, 1), (0, -1, 0)) == {"right": "L", "left": "R", "top": "A", "bottom": "P"}
    # from the head, front up: mirrored
    assert edge_letters((0, 0, -1), (0, -1, 0))["right"] == "R"
    # turned 30 degrees about the long axis: two letters
    a = np.radians(30)
    assert edge_letters((np.sin(a), np.cos(a), 0), (0, 0, 1))["right"] == "LA"
    assert direction_letters((0.1, 0.0, -1.0)) == "I"


@pytest.mark.gui
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_kept_side_is_named_on_the_3d_view(window, shared_data: Path) -> None:
    d, w, c = window, window.w, window.c
    c.open_path(shared_data / "totalseg-example" / "example_ct.nii.gz")
    d.wait(lambda: c.volume is not None and not c.busy, 120, "the CT")
    d.wait(lambda: c.ct_preview is not None and not c.previews.busy, 120, "the CT in 3D")
    d.settle()
    marker = w.view3d.orientation
    w.view3d.plotter.render()
    assert marker.texts()["right"] == "L" and marker.texts()["left"] == "R"  # the front view
    assert marker.texts()["kept"] == ""
    assert marker.actors["right"].GetTextProperty().GetFontSize() == EDGE_FONT_PX >= 30
    c.edit("threshold", lower_hu=250.0, upper_hu=3071.0)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 60, "the threshold")
    w.go_to("segment")
    panel = w.panels["segment"]
    d.qtbot.mouseClick(panel.findChild(QRadioButton, "separate_side_left"), Qt.MouseButton.LeftButton)
    button = panel.findChild(QPushButton, "button_separate")
    assert button.text() == "Separate the left hemipelvis"
    d.qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and bool(panel.part_rows), 180, "the separation")
    d.wait_3d()
    w.view3d.plotter.render()
    assert marker.texts()["kept"] == "patient's LEFT hemipelvis kept"
    assert marker.actors["right"].GetTextProperty().GetColor() == pytest.approx(KEPT_COLOUR)
    assert marker.actors["left"].GetTextProperty().GetColor() != pytest.approx(KEPT_COLOUR)
    d.shot("separated_left_3d_marker")
    # the hint at the top left wraps before the top letter (centred), however long it is
    view = w.view3d
    view._set_hint("Segmentation (grey) and shell (bone colour); uncovered bone in orange, 12.3 cm2 of it")
    d.settle()
    assert view.hint.geometry().right() < view.width() // 2 - EDGE_FONT_PX // 2
    assert "uncovered bone" in view.hint.text()
    d.qtbot.mouseClick(panel.undo, Qt.MouseButton.LeftButton)  # undone: the caption goes
    d.wait(lambda: not c.busy and not panel.part_rows, 60, "the undo")
    d.wait(lambda: marker.texts()["kept"] == "", 30, "the caption to go")
