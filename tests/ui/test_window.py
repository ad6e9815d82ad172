"""What a user expects of the window beyond the usual path: cases reopen as left, errors read well,
closing while printing asks, settings persist, a crash is recoverable, the sample is one click away."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QPushButton, QToolButton

from acetadesk import case as case_mod
from acetadesk.sample.phantom import SAMPLE_LOWER_HU, SAMPLE_SEED_MM

from .conftest import close_window, open_window

pytestmark = [pytest.mark.gui]


def _drag(widget, points) -> None:
    def send(kind, p, buttons):
        QApplication.sendEvent(
            widget,
            QMouseEvent(
                kind,
                QPointF(p),
                widget.mapToGlobal(QPointF(p)),
                Qt.MouseButton.LeftButton,
                buttons,
                Qt.KeyboardModifier.NoModifier,
            ),
        )

    send(QMouseEvent.Type.MouseButtonPress, points[0], Qt.MouseButton.LeftButton)
    for p in points[1:]:
        send(QMouseEvent.Type.MouseMove, p, Qt.MouseButton.LeftButton)
    send(QMouseEvent.Type.MouseButtonRelease, points[-1], Qt.MouseButton.NoButton)


def _point(view, mm) -> QPoint:
    _, col, row = view.geometry_.screen_of_mm(view.c.volume, np.asarray(mm, float))
    x, y = view.to_widget(col, row)
    return QPoint(round(float(x)), round(float(y)))


def write_job(path: Path, moves: int) -> Path:
    """A complete Marlin job (CuraEngine's marks) of `moves` slow moves (heating skipped): long
    enough to be running when asked."""
    lines = [";FLAVOR:Marlin", ";TIME:600", ";LAYER_COUNT:1", "G28", "G92 E0", ";LAYER:0"]
    lines += [
        f"G1 X{(i * 37) % 200 + 0.5:.2f} Y{(i * 53) % 200 + 0.5:.2f} E{i * 0.05:.3f} F3000"
        for i in range(moves)
    ]
    lines += [";TIME_ELAPSED:600.0", "M84", ";End of Gcode"]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.timeout(120)
def test_a_saved_case_reopens_exactly_as_left(loaded, qtbot, screenshot_dir, tmp_path):
    d, w, c = loaded, loaded.w, loaded.c
    c.edit("keep_island", point_mm=SAMPLE_SEED_MM)
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Keep island", 30, "keep island")
    w.go_to("segment")
    seg = w.panels["segment"]
    qtbot.mouseClick(seg.tool_buttons["paint"], Qt.MouseButton.LeftButton)
    seg.radius.setValue(4.0)
    c.set_cursor(SAMPLE_SEED_MM)
    axial = w.slices["axial"]
    start = np.asarray(SAMPLE_SEED_MM) + np.array([-30.0, 0.0, 0.0])
    _drag(axial, [_point(axial, start + np.array([dx, 0.0, 0.0])) for dx in range(0, 12, 2)])
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Paint 4 mm", 30, "the brush stroke")
    assert len(c.labelmap.history()) == 3  # the stroke of six dabs is one undo step
    c.set_preset("Soft tissue")
    mask, history = c.labelmap.mask.copy(), c.labelmap.history()
    target = tmp_path / "reopen"
    c.save_case(target)
    d.wait(lambda: not c.busy and (tmp_path / "reopen.acetacase" / "case.json").is_file(), 30, "the save")
    folder = tmp_path / "reopen.acetacase"
    assert str(folder) in d.w.settings.recent()
    recent = d.w.panels["load"].recent
    items = [recent.item(i) for i in range(recent.count())]
    shown = {it.data(Qt.ItemDataRole.UserRole): it.text() for it in items}
    assert shown[str(folder)] == c.case.label  # a case is listed by its label, not its folder's name
    blob = b"".join(p.read_bytes() for p in folder.rglob("*") if p.is_file())
    assert b"PHANTOM" not in blob.upper() and b"ACETA-0001" not in blob  # de-identified
    close_window(d)

    again = open_window(qtbot, screenshot_dir)
    try:
        c2 = again.c
        again.c.open_path(folder)
        again.wait(lambda: c2.labelmap is not None and not c2.busy, 60, "the case to open")
        assert np.array_equal(c2.labelmap.mask, mask)
        assert c2.labelmap.history() == history
        assert (c2.display.window, c2.display.level) == (400.0, 40.0)
        assert again.w.step == "segment"
        assert [
            again.w.panels["segment"].history.item(i).text()
            for i in range(again.w.panels["segment"].history.count())
        ] == history
        again.shot("12_case_reopened")
        c2.undo()
        again.wait(lambda: not c2.busy and c2.labelmap.history() == history[:-1], 30, "undo after reopening")
    finally:
        close_window(again)


@pytest.mark.timeout(90)
def test_errors_are_readable_messages_never_tracebacks(window, tmp_path, monkeypatch):
    d, w, c = window, window.w, window.c
    c.open_path(tmp_path / "nowhere.nii.gz")
    d.wait(lambda: w.messages, 20, "a message")
    _title, text = w.messages[-1]
    assert "No such file" in text and "Traceback" not in text
    assert w.last_message.isVisible() and w.last_message.text() == text
    w.last_message.accept()

    broken = tmp_path / "broken.nii.gz"
    broken.write_bytes(b"\x1f\x8b" + b"not really a volume" * 10)
    c.open_path(broken)
    d.wait(lambda: len(w.messages) >= 2, 20, "a second message")
    assert "Traceback" not in w.messages[-1][1] and "broken.nii.gz" in w.messages[-1][1]

    c.run_filter()  # nothing loaded: says what to do first
    assert "threshold the CT" in w.messages[-1][1]

    # a bug inside a job: one readable sentence, the traceback in the log file, the window lives on
    from acetadesk.segmentation import islands
    from acetadesk.ui.app import log_file

    def broken_tool(*_a, **_k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(islands, "keep_island_at", broken_tool)
    from acetadesk.imaging.volume import Volume

    c.volume_loaded(Volume(np.full((8, 8, 8), 500, np.int16), (1, 1, 1)), tmp_path / "x.nrrd", None, 0.0)
    c.edit("keep_island", point_mm=(4, 4, 4))
    d.wait(lambda: any("internal error" in m[1] for m in w.messages), 20, "the bug's message")
    text = [m[1] for m in w.messages if "internal error" in m[1]][-1]
    assert "Traceback" not in text and str(log_file()) in text
    assert "ZeroDivisionError: a bug" in log_file().read_text()
    assert c.labelmap.voxel_count == 0 and not c.busy


@pytest.mark.timeout(90)
def test_closing_while_printing_asks_first(window, tmp_path):
    from acetadesk.printing.simulator import SimulatedUM2, SimulatorConfig

    d, w = window, window.w
    pr = w.printing
    SimulatedUM2(SimulatorConfig(time_scale=0.05, move_time_s=0.02, reset_time_s=0.05), name="uiclose")
    pr.connect_printer("um2sim://uiclose")
    d.wait(lambda: pr.printer_state == "ready", 30, "the printer")
    pr.sliced = {
        "gcode": str(write_job(tmp_path / "long.gcode", 3000)),
        "print_time_s": 600.0,
        "flavor": "marlin",
        "printer": "Ultimaker 2+",
    }
    pr.send_to_printer()
    d.wait(lambda: pr.printer_state == "printing", 10, "printing")
    job_id = pr.job_id
    d.answers = [False]
    w.close()
    assert w.isVisible() and pr.printing and "A print is running" in d.questions[-1]
    d.answers = [True]
    w.close()
    assert not w.isVisible()
    from acetadesk.printing.jobs import JobRecord

    with JobRecord() as rec:
        assert rec.get(job_id)["outcome"] == "cancelled"


@pytest.mark.timeout(60)
def test_settings_persist_between_sessions(qtbot, screenshot_dir):
    first = open_window(qtbot, screenshot_dir)
    try:
        first.c.set_window(1234, 321)
        first.c.set_threshold(275, 2000)
        first.w.panels["print"].port.setEditText("socket://printroom:5000")
        first.w.panels["print"].flavor.setCurrentIndex(1)
        first.w.main_split.setSizes([140, 900, 470])
        sizes = first.w.main_split.sizes()
    finally:
        close_window(first)
    second = open_window(qtbot, screenshot_dir)
    try:
        d = second.c.display
        assert (d.window, d.level, d.lower_hu, d.upper_hu) == (1234, 321, 275, 2000)
        assert second.w.panels["segment"].lower_hu.value() == 275
        assert second.w.panels["print"].port.currentText() == "socket://printroom:5000"
        assert second.w.panels["print"].flavor.currentData() == "ultigcode"
        assert abs(second.w.main_split.sizes()[2] - sizes[2]) <= 2
    finally:
        second.c.set_window(1800, 400)
        second.c.set_threshold(250, 3071)
        second.w.panels["print"].flavor.setCurrentIndex(0)
        close_window(second)


@pytest.mark.timeout(90)
def test_a_crashed_session_is_offered_for_recovery(window, phantom_dicom, tmp_path):
    from acetadesk.case import Case, CtReference, save_case
    from acetadesk.imaging.load import load_ct
    from acetadesk.segmentation.labelmap import LabelMap
    from acetadesk.segmentation.threshold import apply_threshold

    vol = load_ct(phantom_dicom)
    lm = LabelMap(vol)
    apply_threshold(lm, 300)
    case = Case(
        label="Case crashed", ct=CtReference.of(vol, phantom_dicom, None), ui_state={"step": "segment"}
    )
    folder = save_case(case_mod.autosave_folder(case), case, lm, ct_volume=vol)
    code = (
        "import os; from pathlib import Path; from acetadesk.case import SessionLock; "
        f"SessionLock().update(Path({str(folder)!r})); os._exit(1)"
    )
    subprocess.run([sys.executable, "-c", code], check=False)
    d, w, c = window, window.w, window.c
    d.answers = [True]
    assert w.offer_recovery()
    assert "Case crashed" in d.questions[-1]
    d.wait(lambda: c.labelmap is not None and not c.busy, 60, "the recovered case")
    assert c.case.label == "Case crashed" and c.labelmap.voxel_count == lm.voxel_count
    assert w.step == "segment"
    assert not [r for r in case_mod.recoverable_sessions() if r.folder == folder]


@pytest.mark.timeout(90)
def test_the_sample_case_is_one_click_away(window, phantom_dicom, monkeypatch):
    import acetadesk.sample.phantom as phantom

    calls = []
    monkeypatch.setattr(phantom, "sample_case_dir", lambda task=None: calls.append(1) or phantom_dicom)
    d, w, c = window, window.w, window.c
    button = w.panels["load"].findChild(QToolButton, "button_open_sample")
    assert button.text() == "Open the sample case"
    d.qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    d.wait(lambda: c.volume is not None and not c.busy, 60, "the sample")
    assert calls == [1]
    assert c.display.lower_hu == SAMPLE_LOWER_HU and np.allclose(c.sample_seed_mm, SAMPLE_SEED_MM)
    assert w.panels["segment"].lower_hu.value() == int(SAMPLE_LOWER_HU)


@pytest.mark.timeout(90)
def test_scissors_in_the_3d_view_cut_along_the_line_of_sight(loaded):
    d, w, c = loaded, loaded.w, loaded.c
    d.wait_3d()
    before = c.labelmap.voxel_count
    mask_before = c.labelmap.mask.copy()
    w.go_to("segment")
    d.qtbot.mouseClick(
        w.panels["segment"].findChild(QPushButton, "button_scissors_3d"), Qt.MouseButton.LeftButton
    )
    assert w.view3d.drawing
    drawn = []
    w.view3d.scissorsDrawn.connect(lambda poly, direction, eye: drawn.append((poly, direction, eye)))
    iren = w.view3d.plotter.iren.interactor
    wx, wy = w.view3d.plotter.render_window.GetSize()
    square = [
        (wx // 2 - 40, wy // 2 - 40),
        (wx // 2 + 40, wy // 2 - 40),
        (wx // 2 + 40, wy // 2 + 40),
        (wx // 2 - 40, wy // 2 + 40),
    ]
    iren.SetEventInformation(*square[0], 0, 0)
    iren.InvokeEvent("LeftButtonPressEvent")
    for x, y in square[1:] + square[:1]:
        iren.SetEventInformation(x, y, 0, 0)
        iren.InvokeEvent("MouseMoveEvent")
    d.shot("13_scissors_3d_drawing")
    iren.InvokeEvent("LeftButtonReleaseEvent")
    assert not w.view3d.drawing
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Scissors", 30, "the 3D cut")
    after = c.labelmap.voxel_count
    assert 0 < after < before
    # the cut runs along the view (front to back): a tunnel through the bone's whole depth, inside
    # the outline drawn (projected along y, the front view's line of sight)
    ((poly, direction, _eye),) = drawn
    assert abs(direction[1]) > 0.99
    removed = np.argwhere(mask_before & ~c.labelmap.mask)[:, ::-1].astype(float)  # (i, j, k)
    pts = c.volume.index_to_physical(removed)
    assert np.ptp(pts[:, 1]) > 40
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    margin = 4.0  # perspective: the prism widens a little away from the focal plane
    for axis in (0, 2):
        assert lo[axis] - margin <= pts[:, axis].min() and pts[:, axis].max() <= hi[axis] + margin
    d.wait_3d()
    d.shot("14_scissors_3d_cut")


@pytest.mark.timeout(120)
def test_a_click_on_a_piece_in_3d_removes_it(loaded, monkeypatch):
    """With the remove tool, a click (not a drag) on a piece in the 3D view removes that piece."""
    from acetadesk.segmentation.islands import first_segmented_along, label_islands

    d, w, c = loaded, loaded.w, loaded.c
    d.wait_3d()
    labels, sizes = label_islands(c.labelmap.mask)
    big = [int(n) for n in np.argsort(sizes)[::-1][:3] if n > 0 and sizes[n] > 1000]
    assert len(big) >= 2  # hemipelvis, femoral head, sacrum: separate pieces at 250 HU
    view = w.view3d
    ren, iren = view.plotter.renderer, view.plotter.iren.interactor
    cam = view.plotter.camera
    target = None
    for label in big[1:]:  # not the hemipelvis: a smaller piece that is seen from here
        kji = np.argwhere(labels == label)
        centre = c.volume.index_to_physical(kji[:, ::-1].mean(axis=0))
        ren.SetWorldPoint(*centre, 1.0)
        ren.WorldToDisplay()
        x, y, _ = ren.GetDisplayPoint()
        picker = __import__("vtk").vtkCellPicker()
        picker.SetTolerance(0.0005)
        if picker.Pick(round(x), round(y), 0, ren):
            hit = np.asarray(picker.GetPickPosition())
            inside = first_segmented_along(c.labelmap, hit, hit - np.asarray(cam.position))
            if inside is not None:
                i, j, k = np.rint(c.volume.physical_to_index(inside)).astype(int)
                if labels[k, j, i] == label:
                    target = (label, round(x), round(y))
                    break
    assert target is not None, "no smaller piece is visible in the 3D view"
    label, x, y = target
    queued: list[str] = []  # every edit job the session starts from here on
    run_job = c.run_job

    def counting(name, *args, **kwargs):
        if name != "Saving the case":  # an autosave of earlier edits may come at any time
            queued.append(name)
        return run_job(name, *args, **kwargs)

    monkeypatch.setattr(c, "run_job", counting)

    c.set_tool("navigate")  # with another tool a click only turns the view
    for event in ("LeftButtonPressEvent", "LeftButtonReleaseEvent"):
        iren.SetEventInformation(x, y, 0, 0)
        iren.InvokeEvent(event)
    d.settle()  # the view hands a pick on with a 0 ms timer
    assert queued == []  # no edit was queued
    c.set_tool("remove_island")
    iren.SetEventInformation(x, y, 0, 0)
    iren.InvokeEvent("LeftButtonPressEvent")
    iren.SetEventInformation(x + 30, y, 0, 0)  # a drag turns the view and removes nothing
    iren.InvokeEvent("LeftButtonReleaseEvent")
    d.settle()  # the view hands a pick on with a 0 ms timer
    assert queued == []
    before = c.labelmap.voxel_count
    for event in ("LeftButtonPressEvent", "LeftButtonReleaseEvent"):
        iren.SetEventInformation(x, y, 0, 0)
        iren.InvokeEvent(event)
    d.wait(lambda: not c.busy and c.labelmap.history()[-1] == "Remove island", 30, "the removal")
    assert c.labelmap.voxel_count == before - int(sizes[label])
    assert queued == ["Remove island"]  # the same counting sees a real pick
    assert not c.labelmap.mask[labels == label].any()
    for other in big:
        if other != label:
            assert c.labelmap.mask[labels == other].all()


@pytest.mark.timeout(120)
def test_the_crop_box_can_be_dragged_in_3d(loaded):
    """With the crop tool, the crop box is a box in the 3D view, the same as on the slices."""
    d, w, c = loaded, loaded.w, loaded.c
    d.wait_3d()
    view = w.view3d
    assert view.crop_box_widget_bounds() is None  # only with the crop tool
    c.set_tool("crop")
    assert view.crop_box_widget_bounds() == pytest.approx(c.crop_box, abs=1e-3)
    # dragging the box's faces in 3D (what the widget does at the end of a drag) sets the crop box
    x0, x1, y0, y1, z0, z1 = c.crop_box
    inner = (x0 + 10, x1 - 15, y0 + 5, y1 - 5, z0 + 20, z1 - 10)
    view._box_widget.PlaceWidget(inner)
    view._box_widget.InvokeEvent("EndInteractionEvent")
    d.wait(lambda: c.crop_box == pytest.approx(inner, abs=1e-3), 5, "the crop box from 3D")
    # typed or drawn on a slice: the 3D box follows
    other = (x0 + 5, x1 - 5, y0 + 5, y1 - 5, z0 + 5, z1 - 5)
    c.set_crop_box(other)
    assert view.crop_box_widget_bounds() == pytest.approx(other, abs=1e-3)
    w.go_to("segment")
    d.shot("20_crop_box_3d")
    before = c.labelmap.voxel_count
    c.edit("crop")
    d.wait(lambda: not c.busy and c.labelmap.voxel_count < before, 30, "the crop")
    c.set_tool("navigate")
    assert view.crop_box_widget_bounds() is None


@pytest.mark.timeout(60)
def test_steps_follow_what_exists_and_the_cli_knows_the_windows(window):
    w = window.w
    assert w.step == "load"
    from acetadesk.ui.main_window import STEPS

    rows = {key: row for row, (key, _title) in enumerate(STEPS)}
    for key in ("view", "segment", "filter", "print", "validate"):
        assert not w.step_enabled(key)
        assert not w.steps.item(rows[key]).flags() & Qt.ItemFlag.ItemIsEnabled  # greyed from the start
    w.go_to("filter")  # refused: nothing to filter, and the window says what to do first
    assert w.step == "load"
    assert "Load a CT first" in w.statusBar().currentMessage()
    assert not w.actions_["export_shell"].isEnabled()  # no shell to export yet
    assert "Make the shell first" in w.actions_["export_shell"].statusTip()
    assert w.next.text() == "Next: View ›" and not w.next.isEnabled()
    assert w.actions_["undo"].shortcut().toString() == "Ctrl+Z"
    assert "Ctrl+Y" in [s.toString() for s in w.actions_["redo"].shortcuts()]
    from acetadesk.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["gui", "--sample"])
    assert args.sample and args.path is None and callable(args.func)
    assert callable(parser.parse_args(["monitor"]).func)
    assert json.loads(json.dumps(w.ui_state())) == {"step": "load"}


def test_every_filter_parameter_is_described_with_a_range_holding_its_default():
    from dataclasses import fields

    from acetadesk.surface.pipeline import FilterParameters
    from acetadesk.ui.panels.filter_panel import PARAMETERS

    defaults = FilterParameters()
    for f in fields(FilterParameters):
        assert f.name in PARAMETERS, f"describe {f.name} in the filter panel"
        _label, unit, lo, hi, _step, tip = PARAMETERS[f.name]
        assert lo <= getattr(defaults, f.name) <= hi and len(tip) > 20
        assert unit == ("mm" if f.name.endswith("_mm") else "")


@pytest.mark.timeout(90)
def test_dropping_a_dicom_folder_opens_it(window, phantom_dicom):
    from PySide6.QtCore import QMimeData, QUrl
    from PySide6.QtGui import QDropEvent

    d, w, c = window, window.w, window.c
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(phantom_dicom))])
    event = QDropEvent(
        QPointF(400, 300),
        Qt.DropAction.CopyAction,
        mime,
        Qt.MouseButton.LeftButton,
        Qt.KeyboardModifier.NoModifier,
    )
    w.dropEvent(event)
    d.wait(lambda: c.volume is not None and not c.busy, 60, "the dropped CT")
    assert c.volume.array.shape == (152, 120, 120) and w.step == "view"


@pytest.mark.timeout(90)
def test_gui_sample_opens_the_window_on_the_sample_case(qtbot, phantom_dicom, monkeypatch):
    import acetadesk.sample.phantom as phantom
    from acetadesk.ui.app import open_main_window

    monkeypatch.setattr(phantom, "sample_case_dir", lambda task=None: phantom_dicom)
    w = open_main_window(sample=True)  # what `acetadesk gui --sample` shows before its event loop
    try:
        qtbot.waitUntil(lambda: w.c.volume is not None and not w.c.busy, timeout=60000)
        assert w.isVisible() and w.step == "view" and w.c.display.lower_hu == SAMPLE_LOWER_HU
    finally:
        w._closing_ok = True
        w.close()
        w.view3d.close_plotter()


def test_session_folders_go_even_without_a_shutdown(tmp_path):
    """The controllers' work folders (meshes made from the CT) never outlive the program."""
    import os
    import subprocess
    import sys

    script = (
        "from acetadesk.ui.app import make_app\n"
        "from acetadesk.ui.controller import Controller\n"
        "from acetadesk.ui.print_controller import PrintController\n"
        "make_app(); c = Controller(); p = PrintController(c)\n"
        "for f in (c.host.folder, p.host.folder):\n"
        "    (f / 'shell.stl').write_text('solid x')\n"
        "    print(f)\n"
        # no shutdown(): the program just ends, as after an unhandled error
    )
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen", "ACETADESK_HOME": str(tmp_path / "home")}
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120, check=True
    ).stdout.split()
    assert len(out) == 2 and all("acetadesk-" in f for f in out)
    assert not any(os.path.exists(f) for f in out)


def test_without_a_display_the_window_says_what_to_do(tmp_path):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    env["ACETADESK_HOME"] = str(tmp_path / "home")
    run = subprocess.run(
        [sys.executable, "-m", "acetadesk", "gui"], capture_output=True, text=True, env=env, timeout=120
    )
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [run.stderr.strip()]  # one line
    assert "no display" in run.stderr and "xvfb-run" in run.stderr


@pytest.mark.timeout(120)
def test_a_tool_declared_only_in_the_core_gets_its_button_and_settings(loaded, qtbot):
    """Fill holes has no code in ui/: "More tools" shows it from its declaration and applies it."""
    from PySide6.QtWidgets import QDoubleSpinBox, QPushButton

    d, w, c = loaded, loaded.w, loaded.c
    w.go_to("segment")
    seg = w.panels["segment"]
    fill = seg.findChild(QPushButton, "button_fill_holes")
    assert fill is not None and fill.text() == "Fill holes" and "closed cavities" in fill.toolTip()
    spin = seg.generic["fill_holes"]["max_mm3"]
    assert isinstance(spin, QDoubleSpinBox) and spin.suffix() == " mm³"
    spin.setValue(0)  # every hole
    assert c.tool_parameters["fill_holes"]["max_mm3"] == 0
    before = c.labelmap.voxel_count
    qtbot.mouseClick(fill, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and c.labelmap.history()[-1].startswith("Fill holes"), 30, "fill holes")
    assert c.labelmap.voxel_count > before  # the phantom's marrow is a closed cavity at 250 HU
    d.shot("segment_more_tools")
