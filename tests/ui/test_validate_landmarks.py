"""The Validate tab's landmark picking: real clicks on the two models, move, delete, register, overlay.

A synthetic case: the planned shell is the validation tests' cup shell; the "surface scan of the
print" is the same shell turned 35 degrees about an oblique axis and shifted, with 0.05 mm noise.
Landmarks are placed by clicking (QTest) where a vertex of the plan, and the same vertex of the
moved copy, are on screen; the registration must recover the motion.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest

from tests.validation.conftest import motion, motion_error

pytestmark = [pytest.mark.gui]

MOTION = motion((0.3, -0.5, 0.8), 35.0, (12.5, -7.3, 4.1))  # planned -> printed (scanner)
PAIRS = 6


@pytest.fixture
def case(window, tmp_path):
    """The window on the Validate step with the cup shell as the plan and its moved copy on disk."""
    from acetadesk import case as case_mod
    from acetadesk.validation.geometry import apply_matrix
    from acetadesk.validation.synthetic import cup_shell

    plan = cup_shell()
    scan = plan.to_polydata()
    rng = np.random.default_rng(7)
    scan.points = apply_matrix(MOTION, plan.vertices) + rng.normal(0.0, 0.05, plan.vertices.shape)
    path = tmp_path / "scan_of_print.stl"
    scan.save(path)
    c = window.c
    c.case = case_mod.Case(label="Case_validate_landmarks")
    c.models = {"shell": plan.to_polydata()}
    c.modelsChanged.emit()
    window.w.go_to("validate")
    assert window.w.step == "validate"
    panel = window.w.panels["validate"]
    window.wait(lambda: panel.views.plotter is not None, 10, "the validate views")
    window.plan = plan
    window.scan_path = path
    return window


def click(driver, views, side: str, point) -> None:
    """A real left click (press and release) on the plotter where `point` of `side`'s view is."""
    x, y = views.widget_position(side, point)
    QTest.mouseClick(views.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, QPoint(x, y))
    driver.settle()  # the views hand a pick on with a 0 ms timer


def visible(views, side: str, point, tol_mm: float = 0.3) -> bool:
    """True when the picker, at the point's screen position, hits the surface at that point."""
    x, y, _ = views.display_position(side, point)
    ren = views.renderer(side)
    (x0, y0), (w, h) = ren.GetOrigin(), ren.GetSize()
    if not (x0 + 10 < x < x0 + w - 10 and y0 + 10 < y < y0 + h - 10):
        return False  # outside its view
    hit = views.pick_surface(side, round(x), round(y))
    return hit is not None and float(np.linalg.norm(hit - point)) < tol_mm


def spread_vertices(plan, views) -> list[int]:
    """Vertices seen on both models, spread over the shell (farthest-point order)."""
    from acetadesk.validation.geometry import apply_matrix

    moved = apply_matrix(MOTION, plan.vertices)
    rng = np.random.default_rng(3)
    cands = [int(k) for k in rng.choice(len(plan.vertices), 400, replace=False)]
    cands = [
        k
        for k in cands
        if visible(views, "planned", plan.vertices[k]) and visible(views, "printed", moved[k], 0.5)
    ]
    # far apart on the screen in both views (a click near a landmark would grab it)
    xy = {
        s: np.array([views.display_position(s, p)[:2] for p in pts])
        for s, pts in (("planned", plan.vertices[cands]), ("printed", moved[cands]))
    }
    chosen = [0]
    while len(chosen) < PAIRS + 1 and len(chosen) < len(cands):
        gaps = [np.linalg.norm(xy[s][:, None] - xy[s][chosen][None], axis=2).min(axis=1) for s in xy]
        d = np.min(gaps, axis=0)
        chosen.append(int(np.argmax(d)))
    return [cands[k] for k in chosen]


@pytest.mark.timeout(120)
def test_landmarks_by_clicking_register_the_print(case, tmp_path):
    d, w, c = case, case.w, case.c
    from acetadesk.validation.geometry import apply_matrix
    from acetadesk.validation.landmark_set import pair_colour, pair_colour_hex

    panel = w.panels["validate"]
    views = panel.views
    assert w.center.currentWidget() is views  # the two views replace the slices during this step
    assert views.models["planned"] is not None and views.mode == "pick"

    # fewer than 3 pairs, or pairs on one line: a readable message, no job, no traceback
    d.qtbot.mouseClick(panel.register, Qt.MouseButton.LeftButton)
    title, text = d.errors()[-1]
    assert title == "Register with landmarks" and "at least 3" in text and "Traceback" not in text
    for t in (0.0, 8.0, 16.0):
        panel.place_landmark("planned", [t, 0.5 * t, 1.0])
        panel.place_landmark("printed", [t, 0.5 * t, 3.0])
    d.qtbot.mouseClick(panel.register, Qt.MouseButton.LeftButton)
    assert "one line" in d.errors()[-1][1] and not c.busy
    panel._clear_all()
    assert panel.table.rowCount() == 0

    stages: list[tuple[str, str]] = []  # the status bar's progress (job, stage)
    c.progress.connect(lambda job, stage, _f: stages.append((job, stage)))
    panel.path.setText(str(case.scan_path))
    d.qtbot.mouseClick(panel.load, Qt.MouseButton.LeftButton)
    d.wait(lambda: panel.printed_surface is not None and not c.busy, 60, "the printed model to load")
    assert "12,802 vertices (surface scan)" in panel.printed_info.text()
    assert ("Loading the printed model", "Loading the printed model") in stages
    assert views.models["printed"] is not None

    plan = case.plan
    moved = apply_matrix(MOTION, plan.vertices)
    picks = spread_vertices(plan, views)
    assert len(picks) == PAIRS + 1, "too few vertices visible on both models"
    wrong, picks = picks[-1], picks[:PAIRS]
    # pair 1 starts at a wrong point of the plan; it is dragged to its place below
    click(d, views, "planned", plan.vertices[wrong])
    click(d, views, "printed", moved[picks[0]])
    for k in picks[1:]:
        click(d, views, "planned", plan.vertices[k])
        click(d, views, "printed", moved[k])
    ls = panel.landmarks
    assert ls.counts() == {"planned": PAIRS, "printed": PAIRS, "complete": PAIRS}, ls.counts()
    for i, k in enumerate(picks[1:], start=1):
        assert np.linalg.norm(ls.point("planned", i) - plan.vertices[k]) < 0.3
        assert np.linalg.norm(ls.point("printed", i) - moved[k]) < 0.5

    # numbered, and pair N has one colour on both models and in the table
    assert panel.table.rowCount() == PAIRS
    assert [panel.table.item(r, 0).text() for r in range(PAIRS)] == [str(r + 1) for r in range(PAIRS)]
    for r in range(PAIRS):
        assert panel.table.item(r, 0).background().color().name() == pair_colour_hex(r)
        for side in ("planned", "printed"):
            (m,) = [m for m in views.markers if m["view"] == side and m["index"] == r]
            assert m["label"] == str(r + 1) and m["colour"] == pair_colour(r)

    # drag landmark 1 on the plan from the wrong point to the right one; the camera stays put
    cam = views.renderer("planned").GetActiveCamera().GetPosition()
    start = QPoint(*views.widget_position("planned", ls.point("planned", 0)))
    end = QPoint(*views.widget_position("planned", plan.vertices[picks[0]]))
    QTest.mousePress(views.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    d.qtbot.wait(10)
    assert ls.selected == ("planned", 0)
    for f in np.linspace(0.0, 1.0, 6)[1:]:
        QTest.mouseMove(views.plotter, start + (end - start) * float(f))
        d.qtbot.wait(10)
    QTest.mouseRelease(views.plotter, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, end)
    d.qtbot.wait(10)
    assert views.renderer("planned").GetActiveCamera().GetPosition() == cam
    assert np.linalg.norm(ls.point("planned", 0) - plan.vertices[picks[0]]) < 0.3
    assert len(ls) == PAIRS  # moved, not added

    # an extra point (pair 7, planned only), selected by a click on it, deleted with Del
    click(d, views, "planned", plan.vertices[wrong])
    assert len(ls) == PAIRS + 1 and ls.selected == ("planned", PAIRS)
    click(d, views, "planned", plan.vertices[wrong])  # a click on a landmark selects, adds nothing
    assert len(ls) == PAIRS + 1
    views.plotter.setFocus()
    QTest.keyClick(views.plotter, Qt.Key.Key_Delete)
    d.qtbot.wait(20)
    assert len(ls) == PAIRS and ls.selected is None and panel.table.rowCount() == PAIRS
    click(d, views, "printed", ls.point("printed", 2))  # select pair 3's point on the print
    assert ls.selected == ("printed", 2) and panel.table.currentRow() == 2
    shown = [m["selected"] for m in views.markers if m["view"] == "printed"]
    assert shown == [False, False, True, False, False, False]  # drawn larger, white frame
    d.shot("17_validate_landmarks")

    # landmarks alone (as the paper), then refined by ICP
    panel.refine.setChecked(False)
    d.qtbot.mouseClick(panel.register, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and panel.result is not None, 60, "the landmark registration")
    res = panel.result
    assert res["summary"]["method"] == "landmarks"
    assert {("Validation", "Registering landmarks"), ("Validation", "Measuring distances")} <= set(stages)
    centre = plan.vertices.mean(axis=0)
    rot_lm, shift_lm = motion_error(np.asarray(res["matrix"]), MOTION, centre)
    # hand-picked points are off by a pixel's worth of surface (0.05-0.5 mm here): looser than ICP
    assert rot_lm < 1.5 and shift_lm < 0.5, (rot_lm, shift_lm)
    residuals = [panel.table.item(r, 3).text() for r in range(PAIRS)]
    assert all(t.endswith(" mm") and float(t.split()[0]) < 0.5 for t in residuals), residuals
    assert panel.verdict.text().startswith("PASS") and "Landmarks: 6 pairs" in panel.numbers.text()
    shown = re.search(r"onto the plan: ([0-9.]+)°", panel.numbers.text())  # the recovered motion
    assert shown and abs(float(shown.group(1)) - 35.0) < 1.5
    print(
        f"\nlandmarks only: rotation error {rot_lm:.3f} deg, translation error {shift_lm:.3f} mm, "
        f"landmark RMS {res['summary']['landmark_rms_mm']:.3f} mm"
    )

    panel.path.setText(str(tmp_path / "another_print.stl"))  # not the model the landmarks are on
    d.qtbot.mouseClick(panel.register, Qt.MouseButton.LeftButton)
    assert "press Load" in d.errors()[-1][1] and not c.busy
    panel.path.setText(str(case.scan_path))

    panel.refine.setChecked(True)
    panel.session.result = None
    d.qtbot.mouseClick(panel.register, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and panel.result is not None, 60, "the landmark + ICP registration")
    res = panel.result
    s = res["summary"]
    assert s["method"] == "landmarks+icp" and s["passed"] and s["mad_mm"] < 0.1
    rot, shift = motion_error(np.asarray(res["matrix"]), MOTION, centre)
    assert rot < 0.5 and shift < 0.3, (rot, shift)
    print(
        f"landmarks + ICP: rotation error {rot:.3f} deg, translation error {shift:.3f} mm, "
        f"MAD {s['mad_mm']:.3f} mm, ICP RMS {s['icp_rms_mm']:.3f} mm"
    )
    assert "validate" in [r.step for r in c.case.record]

    # the overlay: distance colouring with its colour bar, and the print registered onto the plan
    assert views.mode == "overlay" and views.overlay_button.isChecked()
    assert "distance to the print (mm)" in views.plotter.scalar_bars  # the colour bar
    printed_actor = views.plotter.renderers[1].actors["vv_overlay_printed"]
    assert np.allclose(np.asarray(printed_actor.user_matrix), np.asarray(res["matrix"]))
    r0, r1 = views.plotter.renderers[0], views.plotter.renderers[1]
    assert r0.GetActiveCamera() is r1.GetActiveCamera()  # one camera for both in the overlay
    registered = [m for m in views.markers if m["registered"]]
    assert len(registered) == PAIRS
    d.shot("18_validate_registered")

    # the report can be saved; the landmarks go out and come back in Slicer's formats
    saved = panel.save_report_to(tmp_path / "reports")
    assert saved is not None and (saved / "report.html").is_file()
    panel.export_landmarks("planned", tmp_path / "plan.mrk.json")
    panel.export_landmarks("printed", tmp_path / "print.fcsv")
    before = ls.complete_pairs()
    views.set_mode("pick")
    assert r0.GetActiveCamera() is not r1.GetActiveCamera()
    panel._clear_all()
    panel.import_landmarks("planned", tmp_path / "plan.mrk.json")
    panel.import_landmarks("printed", tmp_path / "print.fcsv")
    after = ls.complete_pairs()
    assert np.allclose(before[0], after[0], atol=1e-3) and np.allclose(before[1], after[1], atol=1e-3)
    assert panel.table.rowCount() == PAIRS and panel.table.item(0, 3).text() == ""  # not registered yet
    panel.import_landmarks("printed", tmp_path / "missing.json")
    assert d.errors()[-1][0] == "Import landmarks" and "No landmark file" in d.errors()[-1][1]
    w.go_to("load")
    assert w.center.currentIndex() == 0  # the slices and the 3D view are back


@pytest.mark.timeout(180)
def test_landmarks_and_the_printed_model_are_saved_with_the_case(loaded, qtbot, screenshot_dir, tmp_path):
    """Landmark pairs are the user's work: saved with the case, back (on their print) when reopened."""
    import json

    from acetadesk.validation.geometry import apply_matrix
    from acetadesk.validation.synthetic import cup_shell

    from .conftest import close_window, open_window

    d, w, c = loaded, loaded.w, loaded.c
    plan = cup_shell()
    scan = plan.to_polydata()
    scan.points = apply_matrix(MOTION, plan.vertices)
    scan_path = tmp_path / "scan_of_print.stl"
    scan.save(scan_path)
    c.models = {**c.models, "shell": plan.to_polydata()}
    c.ws.unsaved_models["shell"] = c.models["shell"]  # as a filter run registers its shell
    c.modelsChanged.emit()
    w.go_to("validate")
    panel = w.panels["validate"]
    panel.path.setText(str(scan_path))
    panel.tolerance.setValue(0.75)
    picks = [0, len(plan.vertices) // 3, 2 * len(plan.vertices) // 3]
    for k in picks:
        panel.place_landmark("planned", plan.vertices[k])
    for k in picks[:2]:  # the third pair is left half done, as a user may leave it
        panel.place_landmark("printed", apply_matrix(MOTION, plan.vertices[k : k + 1])[0])
    saved_pairs = panel.landmarks.to_json()
    c.save_case(tmp_path / "validated")
    folder = tmp_path / "validated.acetacase"
    d.wait(lambda: not c.busy and (folder / "case.json").is_file(), 30, "the save")
    stored = json.loads((folder / "case.json").read_text())["validation"]
    assert stored["landmarks"] == saved_pairs and len(stored["landmarks"]) == 3
    assert stored["landmarks"][2]["printed"] is None
    assert stored["printed_path"] == str(scan_path) and stored["tolerance_mm"] == 0.75
    close_window(d)

    again = open_window(qtbot, screenshot_dir)
    try:
        c2 = again.c
        c2.open_path(folder)
        again.wait(lambda: c2.labelmap is not None and not c2.busy, 60, "the case to open")
        p2 = again.w.panels["validate"]
        assert p2.landmarks.to_json() == saved_pairs
        assert p2.table.rowCount() == 3 and p2.path.text() == str(scan_path)
        assert p2.tolerance.value() == 0.75
        again.w.go_to("validate")  # the print is loaded again, and its landmarks stay on it
        assert again.w.step == "validate"
        again.wait(lambda: p2.views.models.get("printed") is not None and not c2.busy, 60, "the print")
        assert p2.landmarks.counts() == {"planned": 3, "printed": 2, "complete": 2}
        again.shot("19_validate_reopened")
    finally:
        close_window(again)
