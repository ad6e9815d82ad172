"""The Reduce step: open fragments, reduce onto the mirrored other side, nudge, make the models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QPushButton, QRadioButton

from tests.ui.conftest import fast_filter_parameters


def _halved(volume, array):
    """Every second voxel (an eighth of the pelvis's 512 x 512 x 274: the test's time, not the method's)."""
    from acetadesk.imaging.volume import Volume

    sub = np.ascontiguousarray(array[::2, ::2, ::2])
    return Volume(sub, tuple(2 * s for s in volume.spacing), volume.origin, volume.direction)


def _side_by_side(paths: list[Path], titles: tuple[str, ...], out: Path) -> None:
    """The pictures in a row, each with its title (for the README)."""
    from PIL import Image, ImageDraw

    images = [Image.open(p).convert("RGB") for p in paths]
    h = max(i.height for i in images)
    sheet = Image.new("RGB", (sum(i.width for i in images), h), (27, 31, 36))
    x = 0
    for image, title in zip(images, titles, strict=True):
        sheet.paste(image, (x, 0))
        ImageDraw.Draw(sheet).text((x + 12, h - 28), title, fill=(235, 235, 235))
        x += image.width
    sheet.save(out)


@pytest.fixture(scope="module")
def pelvis_files(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    """The real pelvis (left side broken), every second voxel, as a file; a seed deep in each of its
    two fragments (001_LI_mask labels 1 and 3), patient mm."""
    from scipy import ndimage

    from acetadesk.imaging.files import read_volume_file, write_volume_file

    folder = shared_data / "pelvic-fracture-001"
    ct = read_volume_file(folder / "001_pelvis_bone_only.nii.gz", hu=True)
    frag = read_volume_file(folder / "001_LI_mask.nii.gz")
    out = tmp_path_factory.mktemp("reduce_gui")
    half = _halved(ct, ct.array)
    labels = frag.array[::2, ::2, ::2]
    seeds = []
    for k in (1, 3):
        depth = ndimage.distance_transform_edt(labels == k)
        kji = np.unravel_index(int(depth.argmax()), depth.shape)
        seeds.append(half.index_to_physical(np.array(kji[::-1], dtype=float)))
    return write_volume_file(half, out / "pelvis.nii.gz"), seeds


def _rows(table) -> list[tuple[str, ...]]:
    return [
        tuple(table.item(i, j).text() for j in range(table.columnCount())) for i in range(table.rowCount())
    ]


@pytest.mark.slow
@pytest.mark.gui
@pytest.mark.shared_data
@pytest.mark.timeout(1800)
def test_segment_fragments_filter_then_reduce_nudge_print_and_reopen(window, pelvis_files, tmp_path):
    from acetadesk.segmentation.threshold import BONE_UPPER_HU
    from acetadesk.workspace.reduction import FRAGMENTS_FIRST
    from acetadesk.workspace.tools import GestureInput

    ct_file, seeds = pelvis_files
    d, w, c = window, window.w, window.c
    c.open_path(ct_file)
    d.wait(lambda: c.volume is not None and not c.busy, 120, "the CT")
    c.edit("threshold", lower_hu=250.0, upper_hu=BONE_UPPER_HU)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 60, "the threshold")
    c.separate("left")
    d.wait(lambda: not c.busy and c.ws.separation is not None, 300, "the separation")
    w.go_to("reduce")  # no fragments yet: the step stays closed and says why
    assert w.step != "reduce" and w.statusBar().currentMessage().endswith(FRAGMENTS_FIRST)
    w.go_to("segment")
    for n, p in enumerate(seeds, start=1):
        c.gesture("fragment_seed", GestureInput([p]))
        d.wait(
            lambda n=n: (
                not c.busy and c.ws.fragments.fragments is not None and c.ws.fragments.fragments.count == n
            ),
            300,
            f"seed {n}",
        )
    c.ws.filter_parameters = fast_filter_parameters()
    w.go_to("filter")
    c.run_filter()
    d.wait(lambda: ("shell" in c.models and not c.busy) or bool(d.errors()), 900, "the shell")
    assert not d.errors()
    w.next_step()  # Filter -> Reduce: the case has fragments
    assert w.step == "reduce"
    panel = w.panels["reduce"]
    assert panel.fragments_label.text().startswith("2 fragments: main fragment")
    assert panel.side.currentData() == "left"  # the separation's side
    run = panel.findChild(QPushButton, "run_reduce")
    d.qtbot.mouseClick(run, Qt.MouseButton.LeftButton)
    d.wait(lambda: c.ws.reducing.result is not None and not c.busy, 900, "the reduction")
    assert not d.errors()
    assert c.ws.reducing.used_separation  # the Segment step's separation, not made again
    table = panel.table
    assert [r[0] for r in _rows(table)] == ["main fragment", "fragment 2"]
    moved = float(table.item(1, 1).text())
    assert moved > 2.0 and float(table.item(0, 1).text()) == 0.0
    before, after = (float(v) for v in table.item(1, 3).text().split(" → "))
    assert after < before
    assert {"template", "fragment_1", "fragment_2", "ghost_2"} <= set(w.view3d.plotter.actors)
    d.shot("reduce_window")
    pictures = []
    for key in ("before", "after"):
        d.qtbot.mouseClick(panel.findChild(QRadioButton, f"reduce_show_{key}"), Qt.MouseButton.LeftButton)
        d.settle()
        assert "ghost_2" not in w.view3d.plotter.actors
        pictures.append(d.shots / f"reduce_{key}_3d.png")
        w.view3d.screenshot(str(pictures[-1]))
    _side_by_side(pictures, ("before (the CT)", "after (reduced)"), d.shots / "reduce_before_after.png")
    d.qtbot.mouseClick(panel.findChild(QRadioButton, "reduce_show_both"), Qt.MouseButton.LeftButton)

    table.selectRow(1)
    assert c.ws.reducing.selected == 2
    panel.axis.setCurrentIndex(0)
    plus = panel.findChild(QPushButton, "nudge_mm_plus")
    for _ in range(3):
        d.qtbot.mouseClick(plus, Qt.MouseButton.LeftButton)
    d.settle()
    assert table.item(1, 0).text() == "fragment 2 (nudged)"
    nudged_after = float(table.item(1, 3).text().split(" → ")[1])
    assert nudged_after > after  # 3 mm off the computed place fits the template worse
    shift = c.ws.reducing.matrix(2)[:3, 3] - c.ws.reducing.result.reduction.fragment(2).matrix[:3, 3]
    assert shift == pytest.approx([3.0, 0.0, 0.0], abs=1e-6)
    d.shot("reduce_nudged")
    d.qtbot.mouseClick(panel.findChild(QPushButton, "nudge_undo"), Qt.MouseButton.LeftButton)
    shift = c.ws.reducing.matrix(2)[:3, 3] - c.ws.reducing.result.reduction.fragment(2).matrix[:3, 3]
    assert (
        shift == pytest.approx([2.0, 0.0, 0.0], abs=1e-6) and table.item(1, 0).text() == "fragment 2 (nudged)"
    )

    panel.colour.setCurrentIndex(1)
    d.settle()
    assert w.view3d.plotter.scalar_bars
    d.shot("reduce_deviation")

    panel.mode.setCurrentIndex(1)  # apart: the Filter step's per-fragment shells, the clearance apart
    assert c.ws.reducing.mode == "apart" and c.ws.reducing.clearance_mm == pytest.approx(0.4)
    d.qtbot.mouseClick(panel.findChild(QPushButton, "make_reduced"), Qt.MouseButton.LeftButton)
    d.wait(lambda: "mirror" in c.models and not c.busy, 1200, "the models")
    assert not d.errors()
    m = c.ws.reducing.last_model
    assert m["mode"] == "apart" and m["bodies"] == 2
    assert m["min_gap_mm"] > 0.05  # separate bodies for CuraEngine (the gap is measured, and shown)
    assert panel.model_label.text().startswith("Made: apart, 2 bodies, at least")
    d.qtbot.mouseClick(panel.findChild(QPushButton, "print_reduced"), Qt.MouseButton.LeftButton)
    assert c.ws.print_model == "reduced" and c.ws.print_meshes()["shell"] is c.models["reduced"]
    w.next_step()
    assert w.step == "print"
    combo = w.panels["print"].model
    assert combo.currentData() == "reduced" and combo.count() == 3
    d.settle()
    estimates = w.panels["print"].table
    assert estimates.horizontalHeaderItem(0).text() == "Reduced model"  # not "Shell"
    assert estimates.isColumnHidden(1) and estimates.isColumnHidden(2)  # the shell's comparisons
    d.shot("reduce_print_model")
    out = tmp_path / "reduced.stl"
    panel.export_models(str(out))
    d.wait(lambda: (tmp_path / "reduced_mirror.stl").is_file() and not c.busy, 120, "the export")
    assert len(list(tmp_path.glob("reduced_[0-9]_*.stl"))) == 2  # apart: one STL per body beside it

    saved_rows = _rows(table)
    c.save_case(tmp_path / "reduced_case")
    d.wait(
        lambda: not c.busy and (tmp_path / "reduced_case.acetacase" / "reduction.npz").is_file(),
        120,
        "the save",
    )
    c.open_case(tmp_path / "reduced_case.acetacase")
    d.wait(
        lambda: not c.busy and c.ws.reducing.result is not None and "reduced" in c.models, 300, "reopening"
    )
    assert not d.errors()
    w.go_to("reduce")
    assert w.step == "reduce"
    assert _rows(panel.table) == saved_rows  # the nudged table as it was left
    assert c.ws.print_model == "reduced"
    w.go_to("view")
    assert w.step == "view" and "template" not in w.view3d.plotter.actors  # the case's scene is back
