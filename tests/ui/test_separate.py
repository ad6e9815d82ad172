"""The one-click separation in the Segment step: the button, the list of removed parts, take back, undo."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QPushButton, QRadioButton

from tests.ui.conftest import PHANTOM_SPACING_MM


@pytest.fixture(scope="module")
def separable_dicom(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample phantom at 1.5 mm with a 3 mm cartilage gap (a 2.5 mm gap closes at 1.5 mm voxels)."""
    from acetadesk.sample.phantom import PhantomGeometry, PhantomSpec, write_phantom_case

    folder = tmp_path_factory.mktemp("separable_dicom")
    spec = PhantomSpec(spacing=PHANTOM_SPACING_MM, geometry=PhantomGeometry(head_radius=25.0))
    return write_phantom_case(folder, spec)


@pytest.mark.timeout(240)
def test_separate_lists_the_removed_parts_takes_one_back_and_undoes(window, separable_dicom, monkeypatch):
    import acetadesk.sample.phantom as phantom
    from acetadesk.segmentation.threshold import BONE_UPPER_HU

    monkeypatch.setattr(phantom, "sample_case_dir", lambda task=None: separable_dicom)
    d, w, c = window, window.w, window.c
    c.open_sample()
    d.wait(lambda: c.volume is not None and not c.busy, 90, "the sample case")
    c.edit("threshold", lower_hu=phantom.SAMPLE_LOWER_HU, upper_hu=BONE_UPPER_HU)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 60, "the threshold")
    w.go_to("segment")
    panel = w.panels["segment"]
    thresholded = np.array(c.labelmap.mask)

    d.qtbot.mouseClick(panel.findChild(QRadioButton, "separate_side_left"), Qt.MouseButton.LeftButton)
    button = panel.findChild(QPushButton, "button_separate")
    assert button.text() == "Separate the left hemipelvis"
    assert c.tool_parameters["separate"]["side"] == "left"  # the choice is saved with the case
    d.qtbot.mouseClick(panel.findChild(QRadioButton, "separate_side_right"), Qt.MouseButton.LeftButton)
    assert button.text() == "Separate the right hemipelvis"
    d.qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and bool(panel.part_rows), 120, "the separation")
    texts = {name: label.text() for name, (label, _b) in panel.part_rows.items()}
    for name in ("femoral head", "sacrum/spine"):
        part = c.ws.separation.parts[name]
        assert texts[name] == f"{name} {part.volume_cm3:,.0f} cm³ removed" and part.volume_cm3 > 20
    assert c.tool_parameters["separate"]["side"] == "right"
    separated = np.array(c.labelmap.mask)
    assert separated.sum() < thresholded.sum() - c.ws.separation.parts["femoral head"].voxels
    assert {f"removed_{c.ws.separation.parts[n].label}" for n in texts} <= set(w.view3d.plotter.actors)
    d.wait_3d()
    d.shot("segment_separated")

    head = c.ws.separation.parts["femoral head"]
    d.qtbot.mouseClick(panel.part_rows["femoral head"][1], Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and "taken back" in panel.part_rows["femoral head"][0].text(), 60, "take back")
    assert not panel.part_rows["femoral head"][1].isEnabled()
    assert np.array_equal(np.asarray(c.labelmap.mask), separated | head.mask)
    assert f"removed_{head.label}" not in w.view3d.plotter.actors  # it is the model again

    d.qtbot.mouseClick(panel.undo, Qt.MouseButton.LeftButton)  # undo the take-back
    d.wait(lambda: not c.busy and "removed" in panel.part_rows["femoral head"][0].text(), 60, "undo")
    assert np.array_equal(np.asarray(c.labelmap.mask), separated)
    d.qtbot.mouseClick(panel.undo, Qt.MouseButton.LeftButton)  # undo the separation
    d.wait(lambda: not c.busy and not panel.part_rows, 60, "the second undo")
    assert np.array_equal(np.asarray(c.labelmap.mask), thresholded)
    assert panel.parts_layout.count() == 0  # the list went with the separation


@pytest.mark.timeout(120)
def test_a_refusal_is_one_sentence_and_changes_nothing(loaded):
    d, w, c = loaded, loaded.w, loaded.c
    w.go_to("segment")
    panel = w.panels["segment"]
    before = np.array(c.labelmap.mask)
    d.qtbot.mouseClick(panel.findChild(QRadioButton, "separate_side_left"), Qt.MouseButton.LeftButton)
    d.qtbot.mouseClick(panel.findChild(QPushButton, "button_separate"), Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and bool(d.errors()), 120, "the refusal")
    _title, text = d.errors()[-1]
    assert "left" in text and "Traceback" not in text and text.count(". ") == 0
    assert np.array_equal(np.asarray(c.labelmap.mask), before) and not panel.part_rows
