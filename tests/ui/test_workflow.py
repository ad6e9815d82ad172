"""The whole workflow in the real window on the phantom: load, view, segment, filter, print, print room.

One test walks the usual path as a user would (mouse on the slice views, buttons, shortcuts) and
checks the state after every step; a screenshot of each step goes to tests/_artifacts/screenshots.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt

from acetadesk.sample.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM, PhantomGeometry
from acetadesk.segmentation.threshold import threshold_mask

from .conftest import fast_filter_parameters

pytestmark = [pytest.mark.gui]

GEOMETRY = PhantomGeometry()
ILIAC_CREST_MM = np.array([-59.0, 7.0, 94.0])  # high on the phantom's iliac wing
POSTERIOR_WALL_GAP_MM = np.asarray(GEOMETRY.gaps[3].centre)  # the 4 mm fracture of the posterior wall
CROP_HALF_MM = 11.0  # a 22 mm cube around it: a model that slices in seconds and prints 25k lines
CROP_BOX_MM = tuple(float(v) for c in POSTERIOR_WALL_GAP_MM for v in (c - CROP_HALF_MM, c + CROP_HALF_MM))
SIMULATED_PRINTER = "um2sim://uiworkflow"


def _point(view, mm) -> QPoint:
    """Widget position of a patient point on a slice view (on the slice through the cursor)."""
    _, col, row = view.geometry_.screen_of_mm(view.c.volume, np.asarray(mm, float))
    x, y = view.to_widget(col, row)
    return QPoint(round(float(x)), round(float(y)))


def _voxel(c, mm, reach: int = 2) -> bool:
    """Whether the segmentation holds bone within `reach` voxels of a point (cancellous holes aside)."""
    i, j, k = np.rint(c.volume.physical_to_index(np.asarray(mm, float))).astype(int)
    r = reach
    return bool(
        c.labelmap.mask[max(k - r, 0) : k + r + 1, max(j - r, 0) : j + r + 1, max(i - r, 0) : i + r + 1].any()
    )


def _drag(qtbot, widget, points: list[QPoint]) -> None:
    """Press at the first point, move through the others, release at the last."""
    from PySide6.QtCore import QPointF
    from PySide6.QtGui import QMouseEvent
    from PySide6.QtWidgets import QApplication

    def send(kind, p, buttons):
        ev = QMouseEvent(
            kind,
            QPointF(p),
            widget.mapToGlobal(QPointF(p)),
            Qt.MouseButton.LeftButton,
            buttons,
            Qt.KeyboardModifier.NoModifier,
        )
        QApplication.sendEvent(widget, ev)

    send(QMouseEvent.Type.MouseButtonPress, points[0], Qt.MouseButton.LeftButton)
    for p in points[1:]:
        send(QMouseEvent.Type.MouseMove, p, Qt.MouseButton.LeftButton)
    send(QMouseEvent.Type.MouseButtonRelease, points[-1], Qt.MouseButton.NoButton)
    qtbot.wait(10)


@pytest.mark.timeout(300)
def test_the_usual_path_from_ct_to_finished_print(window, phantom_dicom: Path):
    d, w, c = window, window.w, window.c
    qtbot = d.qtbot

    # --- 1 Load: a DICOM folder; the series is listed, the patient shown, the window moves on
    c.open_path(phantom_dicom)
    d.wait(lambda: c.volume is not None and not c.busy, 60, "the CT to load")
    assert c.volume.array.shape == (152, 120, 120)
    load = w.panels["load"]
    assert load.series.rowCount() == 1 and load.series.item(0, 1).text() == "usable"
    assert load.patient["name"].text() == "PHANTOM^HEMIPELVIS"  # on screen only
    assert load.ct_info.text().startswith(f"{phantom_dicom.name}: 120 x 120 x 152 voxels")
    assert w.step == "view" and w.step_enabled("segment") and not w.step_enabled("filter")
    assert c.case is not None and "PHANTOM" not in c.case.label
    # the status bar's message is shown, beside (not under) the HU/position read-out
    sb = w.statusBar()
    assert sb.currentMessage().startswith("CT loaded")
    assert w.hover.width() < sb.width() * 0.6
    w.actions_["step_filter"].trigger()  # Steps > Filter (Alt+4) before a threshold: it says why not
    assert w.step == "view" and "Threshold the bone first" in sb.currentMessage()
    # the 3D view shows the CT's bone at once, named as not yet segmented: all of it (femur, sacrum)
    d.wait(lambda: w.view3d.plotter.actors.get("ct_preview") is not None, 30, "the CT in 3D")
    assert "not yet segmented" in w.view3d.hint.text()
    k, j, i = np.nonzero(threshold_mask(c.volume, c.ct_preview_hu))
    extent = np.array([[i.min(), j.min(), k.min()], [i.max(), j.max(), k.max()]], float)
    corners = c.volume.index_to_physical(extent)
    bone_lo, bone_hi = corners.min(axis=0), corners.max(axis=0)
    b = np.asarray(c.ct_preview.bounds).reshape(3, 2)
    assert np.all(np.abs(b[:, 0] - bone_lo) < 3.0) and np.all(np.abs(b[:, 1] - bone_hi) < 3.0)
    d.shot("01_load")

    # --- 2 View: linked crosshair, window/level presets, measuring, HU under the cursor
    axial, coronal = w.slices["axial"], w.slices["coronal"]
    c.set_cursor(SAMPLE_SEED_MM)
    before = c.slice_index("coronal")
    target = np.asarray(SAMPLE_SEED_MM) + np.array([0.0, 15.0, 0.0])  # 15 mm posterior, same slice
    qtbot.mouseClick(axial, Qt.MouseButton.LeftButton, pos=_point(axial, target))
    assert abs(c.slice_index("coronal") - before - 10) <= 1  # 15 mm at 1.5 mm a slice
    assert abs(c.cursor_mm[1] - target[1]) < 1.0
    qtbot.mouseClick(
        w.panels["view"].findChild(type(w.next), "preset_soft_tissue"), Qt.MouseButton.LeftButton
    )
    assert (c.display.window, c.display.level) == (400.0, 40.0)
    qtbot.keyClick(w, Qt.Key.Key_F5)  # the bone preset's shortcut
    assert (c.display.window, c.display.level) == (1800.0, 400.0)
    c.set_tool("measure")
    a = np.asarray(SAMPLE_SEED_MM)
    b = a + np.array([30.0, 40.0, 0.0])
    _drag(qtbot, axial, [_point(axial, a), _point(axial, (a + b) / 2), _point(axial, b)])
    assert axial.measured_mm() == pytest.approx(50.0, abs=1.5)
    assert "50." in w.panels["view"].measured.text() or "49." in w.panels["view"].measured.text()
    axial.hovered.emit(axial.hover_text(_point(axial, a)))
    assert "HU at (" in w.hover.text()
    c.set_tool("navigate")
    d.shot("02_view_measure")

    # --- 3 Segment: live threshold preview, apply, keep the hemipelvis, scissors, undo/redo, crop
    w.go_to("segment")
    seg = w.panels["segment"]
    # the crop box shows the whole CT from the start (not zeros until the first edit)
    assert [sp.value() for sp in seg.box_spins] == pytest.approx(list(c.crop_box), abs=0.06)
    assert seg.box_spins[1].value() - seg.box_spins[0].value() > 50
    seg.lower_hu.slider.setValue(400)  # dragging the slider: the preview follows on the shown slices
    assert c.display.preview and c.display.lower_hu == 400 and seg.lower_hu.spin.value() == 400
    shown = axial._overlay_image(c.slice_index("axial"))
    assert shown is not None and axial._overlay[0][2] == "preview"
    d.shot("03_threshold_preview")
    seg.lower_hu.spin.setValue(int(SAMPLE_LOWER_HU))
    assert c.display.lower_hu == SAMPLE_LOWER_HU and seg.lower_hu.slider.value() == SAMPLE_LOWER_HU
    qtbot.mouseClick(seg.apply, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 30, "the threshold")
    expected = int(threshold_mask(c.volume, SAMPLE_LOWER_HU, 3071).sum())
    assert c.labelmap.voxel_count == expected and not c.display.preview
    assert _voxel(c, GEOMETRY.cup_centre)  # the femoral head is bone too, for now
    d.wait(lambda: w.view3d.plotter.actors.get("segmentation") is not None, 30, "the segmentation in 3D")
    assert w.view3d.plotter.actors.get("ct_preview") is None  # the segmentation replaces the CT
    assert "not yet segmented" not in w.view3d.hint.text()

    c.set_cursor(SAMPLE_SEED_MM)
    qtbot.mouseClick(seg.tool_buttons["keep_island"], Qt.MouseButton.LeftButton)
    assert c.tool == "keep_island"
    qtbot.mouseClick(axial, Qt.MouseButton.LeftButton, pos=_point(axial, SAMPLE_SEED_MM))
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Keep island", 30, "keep island")
    kept = c.labelmap.voxel_count
    assert kept < expected
    assert not _voxel(c, GEOMETRY.cup_centre)  # the femoral head (a separate piece) is gone
    assert _voxel(c, SAMPLE_SEED_MM) and _voxel(c, ILIAC_CREST_MM)
    d.wait_3d()
    d.shot("04_keep_island")

    # scissors on the coronal view around the top of the iliac wing: cut through every coronal slice
    c.set_cursor(ILIAC_CREST_MM)
    qtbot.mouseClick(seg.tool_buttons["scissors"], Qt.MouseButton.LeftButton)
    y = ILIAC_CREST_MM[1]
    outline = [(-110, 85), (-15, 85), (-15, 125), (-110, 125), (-110, 85)]
    _drag(qtbot, coronal, [_point(coronal, (x, y, z)) for x, z in outline])
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Scissors", 30, "the scissors")
    assert not _voxel(c, ILIAC_CREST_MM) and _voxel(c, SAMPLE_SEED_MM)
    cut = c.labelmap.voxel_count
    assert cut < kept
    d.wait_3d()
    d.shot("05_scissors")

    qtbot.keyClick(w, Qt.Key.Key_Z, Qt.KeyboardModifier.ControlModifier)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count == kept, 30, "undo")
    assert _voxel(c, ILIAC_CREST_MM) and seg.redo.isEnabled()
    qtbot.keyClick(w, Qt.Key.Key_Y, Qt.KeyboardModifier.ControlModifier)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count == cut, 30, "redo")
    assert not _voxel(c, ILIAC_CREST_MM)
    assert [seg.history.item(i).text() for i in range(seg.history.count())] == [
        "Threshold 250..3071 HU",
        "Keep island",
        "Scissors",
    ]

    c.set_tool("crop")
    c.set_crop_box(CROP_BOX_MM)
    assert [round(s.value()) for s in seg.box_spins] == [round(v) for v in CROP_BOX_MM]
    c.set_cursor(POSTERIOR_WALL_GAP_MM)
    d.shot("06_crop_box")
    qtbot.mouseClick(
        w.panels["segment"].findChild(type(w.next), "button_apply_crop"), Qt.MouseButton.LeftButton
    )
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Crop to box", 30, "the crop")
    assert c.labelmap.voxel_count < cut
    c.set_tool("navigate")
    assert w.step_enabled("filter") and w.next.isEnabled()

    # --- 4 Filter: progress names the stage; the shell shows in 3D and as the verification view
    qtbot.mouseClick(w.next, Qt.MouseButton.LeftButton)
    assert w.step == "filter"
    fp = w.panels["filter"]
    assert not fp.advanced.content.isVisible()  # the parameters sit in a collapsed panel
    fp.set_parameters(fast_filter_parameters())
    assert "changed" in fp.advanced.toggle.text()
    stages: list[str] = []
    fractions: list[float] = []
    c.progress.connect(
        lambda job, stage, f: (stages.append(stage), fractions.append(f)) if job == "Surface filter" else None
    )
    qtbot.mouseClick(fp.run, Qt.MouseButton.LeftButton)
    d.wait(lambda: fp.bar.isVisible(), 10, "the filter's progress bar")
    d.wait(lambda: "shrinkwrap" in stages, 60, "the shrinkwrap stage")
    assert fp.stage.text().startswith("Filter: ")
    d.wait(lambda: not c.busy and "shell" in c.models, 120, "the filter")
    assert {"envelope", "shrinkwrap", "prune", "solidify"} <= set(stages)
    # the bar shows the whole job: it only grows, and is far from full when the shrinkwrap starts
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    assert fractions[stages.index("shrinkwrap")] < 0.5
    report = c.case.filter_report
    assert report["checks"]["printable"] and report["shell"]["faces"] > 1000
    assert c.display.show_outline and c.display.show_section and fp.verify.isChecked()
    red = axial.section_lines(c.slice_index("axial"))
    assert len(red) > 50  # the shell's cross-section on the shown slice
    d.wait(lambda: w.view3d.plotter.actors.get("shell") is not None, 10, "the shell in 3D")
    assert w.view3d.plotter.actors.get("segmentation") is not None
    assert not c.shell_stale
    d.shot("07_filter_verification")

    # --- 5 Print: estimates side by side, the bed, slice, ready-at against the target
    qtbot.mouseClick(w.next, Qt.MouseButton.LeftButton)
    assert w.step == "print"
    pp = w.panels["print"]
    pr = w.printing
    assert pp.estimate.isEnabled() and not pp.send.isEnabled()
    qtbot.mouseClick(pp.estimate, Qt.MouseButton.LeftButton)
    d.wait(lambda: not pr.busy and "shell" in pr.estimates, 150, "the shell's estimate")
    assert pp.table.item(0, 0).text().endswith(" h")  # shown without waiting for the comparison
    d.wait(lambda: "segmentation" in pr.estimates, 150, "the unfiltered comparison (background)")
    shell, solid = pr.estimates["shell"], pr.estimates["segmentation"]
    assert 0 < shell["print_time_s"] < solid["print_time_s"]
    assert pr.reduction_percent() > 20 and "% faster" in pp.reduction.text()
    assert pp.table.item(0, 0).text().endswith(" h") and pp.table.item(3, 1).text() != "–"
    assert pr.placement["fits"] and "Fits" in pp.fit.text()
    qtbot.mouseClick(pp.bed, Qt.MouseButton.LeftButton)
    assert w.view3d.scene == "bed" and w.view3d.plotter.actors.get("placed") is not None
    assert "uncovered" not in w.view3d.plotter.actors  # the case's coverage patch is not on the bed
    d.shot("08_estimate_bed")

    assert pp.flavor.currentData() == "marlin" and pp.slice.isEnabled()
    qtbot.mouseClick(pp.slice, Qt.MouseButton.LeftButton)
    d.wait(lambda: not pr.busy and pr.sliced is not None, 120, "slicing")
    gcode = Path(pr.sliced["gcode"])
    assert gcode.is_file() and pr.sliced["layer_count"] > 5
    assert pp.ready.text().startswith("Ready at ")
    assert any(j["kind"] == "slice" for j in pr.list_jobs())

    # --- send to the simulated printer, pause, resume, finish
    from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig

    # fast clock and a fast wire (the real UM2+ runs at 250000 baud): the job's 25k lines take seconds
    sim = SimulatedUM2(
        SimulatorConfig(time_scale=0.0002, baudrate=4_000_000, reset_time_s=0.05), name="uiworkflow"
    )
    pp.port.setEditText(SIMULATED_PRINTER)
    qtbot.mouseClick(pp.connect_button, Qt.MouseButton.LeftButton)
    d.wait(lambda: pr.printer_state == "ready", 30, "the printer to connect")
    assert "Marlin" in pr.firmware and pp.send.isEnabled()
    d.shot("09_slice_connected")
    qtbot.mouseClick(pp.send, Qt.MouseButton.LeftButton)
    d.wait(lambda: pr.printer_state == "printing", 10, "the print to start")
    room = w.room
    d.wait(lambda: pr.job_progress is not None and pr.job_progress.lines_acked > 200, 60, "progress")
    qtbot.mouseClick(room.pause, Qt.MouseButton.LeftButton)
    d.wait(lambda: pr.printer_state == "paused", 30, "the pause")
    d.wait(lambda: room.resume.isEnabled() and not room.pause.isEnabled(), 10, "the room's buttons")
    w.go_to("room")
    assert w.center.currentWidget() is room

    # The plot shows the heating up to the latest reading, not just the first one.
    def heating() -> bool:  # heating up from room temperature (a reading every few seconds)
        hot = [x[1] for x in pr.temperature_log if x[1] is not None]
        return len(hot) >= 2 and max(hot) > min(hot) + 5

    d.wait(heating, 60, "the plot to show the heating up")

    def plotted_latest() -> bool:
        ys = room.hotend.getData()[1]
        latest = [x[1] for x in pr.temperature_log if x[1] is not None][-1]
        return ys is not None and len(ys) >= 2 and abs(ys[-1] - latest) < 1.0

    d.wait(plotted_latest, 5, "the plot to catch up")
    d.shot("10_print_room_paused")

    def job_lines() -> int:  # what the printer ran of the job (temperature polls aside)
        return sum(1 for c in sim.job_commands() if c != "M105")

    def polls() -> int:
        return sum(1 for _n, c in sim.executed if c == "M105")

    at_pause, acked, polled = job_lines(), pr.job_progress.lines_acked, polls()
    # the window goes on polling temperatures while paused: two more polls prove time went by ...
    d.wait(lambda: polls() >= polled + 2, 30, "two temperature polls while paused")
    assert job_lines() == at_pause  # ... and no job line was sent meanwhile
    assert pr.job_progress.lines_acked == acked
    qtbot.mouseClick(room.resume, Qt.MouseButton.LeftButton)
    d.wait(lambda: pr.printer_state == "printing", 30, "the resume")
    ended: list[str] = []
    pr.jobEnded.connect(lambda outcome, _m: ended.append(outcome))
    d.wait(
        lambda: ended or (pr.printer_state == "ready" and pr.job_progress.fraction >= 1.0),
        180,
        "the print to finish",
    )
    d.wait(lambda: pr.printer_state == "ready", 10, "the printer to be ready again")
    assert pr.job_progress.fraction == 1.0
    job = pr.record.get(pr.job_id)
    assert job["outcome"] == "finished" and job["kind"] == "print"
    assert job["case_label"] == c.case.label.replace(" ", "_")
    assert len(pr.temperature_log) > 0
    room.refresh_jobs()
    outcomes = [room.table.item(r, 3).text() for r in range(room.table.rowCount())]
    assert "finished" in outcomes and room.table.rowCount() >= 2
    d.shot("11_print_room_finished")

    # the case remembers every step and how long it took
    steps = [r.step for r in c.case.record]
    for step in ("load", "segment", "filter", "estimate", "slice"):
        assert step in steps, steps
    assert [j["kind"] for j in c.case.jobs] == ["slice", "print"]
