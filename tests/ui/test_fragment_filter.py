"""The Filter step with three fragments: "Make the shell" makes three bodies, each in its fragment's
colour in 3D and on the slices; the result says the bodies, their checks, the gap and the clearance;
the Print step offers them in place or laid apart."""

from __future__ import annotations

import pytest
from PySide6.QtWidgets import QCheckBox, QComboBox, QDoubleSpinBox, QLabel, QTableWidget

from tests.ui.conftest import fast_filter_parameters
from tests.ui.test_fragments import fractured  # noqa: F401  (the fixture)

pytestmark = [pytest.mark.slow, pytest.mark.gui]


@pytest.mark.timeout(600)
def test_three_fragments_make_three_coloured_bodies(window, fractured, monkeypatch):  # noqa: F811
    import acetadesk.sample.phantom as phantom
    from acetadesk.segmentation.threshold import BONE_UPPER_HU
    from acetadesk.workspace.fragment_filter import bodies

    folder, seeds = fractured
    monkeypatch.setattr(phantom, "sample_case_dir", lambda task=None: folder)
    d, w, c = window, window.w, window.c
    c.open_sample()
    d.wait(lambda: c.volume is not None and not c.busy, 120, "the fractured phantom")
    c.edit("threshold", lower_hu=phantom.SAMPLE_LOWER_HU, upper_hu=BONE_UPPER_HU)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 60, "the threshold")
    c.edit("keep_island", point_mm=seeds[0])
    d.wait(lambda: not c.busy, 60, "keep the hemipelvis")
    c.ws.fragments.set_seeds(c.labelmap, [tuple(s) for s in seeds], "three seeds")
    c.fragmentsChanged.emit()
    assert c.ws.fragments.fragments.count == 3
    w.go_to("filter")
    fp = w.panels["filter"]
    fp.set_parameters(fast_filter_parameters())
    assert fp.findChild(QCheckBox, "fragment_bodies").isChecked()
    clearance = fp.findChild(QDoubleSpinBox, "fragment_clearance")
    assert clearance.value() == pytest.approx(0.4)
    fp.run.click()
    d.wait(lambda: not c.busy and len(bodies(c.ws)) == 3, 500, "three bodies")
    made = bodies(c.ws)
    assert [b.name for b in made] == ["main fragment", "fragment 2", "fragment 3"]
    assert len({b.colour for b in made}) == 3
    actors = set(w.view3d.plotter.actors)
    assert {"body_1", "body_2", "body_3"} <= actors and "shell" not in actors
    text = fp.result.text()
    assert text.startswith("3 bodies, one per fragment: main fragment: watertight")
    assert "clearance 0.40" in text and "closer than the clearance" not in text
    assert c.case.filter_report["fragments"]["min_gap_mm"] >= 0.4
    # the bodies' coverage of the whole bone, as for a single shell
    coverage = fp.findChild(QLabel, "filter_coverage").text()
    assert coverage.startswith("Coverage: ") and "of the bone's outer surface" in coverage
    assert c.case.filter_report["coverage"]["outer_voxels"] > 0 and "uncovered_voxels" in c.models
    # each body's contour on the slices, in its fragment's colour
    c.set_cursor(seeds[1])
    view = w.slices["axial"]
    lines = view.body_section_lines(c.slice_index("axial"))
    drawn = {colour for colour, seg in lines if len(seg)}
    assert drawn and drawn <= {b.colour for b in made}
    d.wait_3d()
    w.view3d._place_camera(None, (-1.0, 0.25, 0.35), (0.0, 0.0, 1.0))  # lateral: all three bodies
    w.view3d.plotter.render()
    assert d.shot("filter_fragments").is_file()
    # the Print step: the laid-apart column and the choice appear for a fragmented shell
    w.go_to("print")
    pp = w.panels["print"]
    pp.refresh()
    table = pp.findChild(QTableWidget, "estimate_table")
    assert not table.isColumnHidden(2) and table.horizontalHeaderItem(2).text() == "Fragments laid apart"
    choice = pp.findChild(QComboBox, "print_layout")
    assert choice.isVisibleTo(pp) and choice.count() == 2
    choice.setCurrentIndex(1)
    assert w.printing.layout == "laid_apart"
    assert not d.errors()
