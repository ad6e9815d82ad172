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
def pelvis_files(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The real pelvis (left side broken) and its fragments, every second voxel, as files."""
    from acetadesk.imaging.files import read_volume_file, write_volume_file

    folder = shared_data / "pelvic-fracture-001"
    ct = read_volume_file(folder / "001_pelvis_bone_only.nii.gz", hu=True)
    frag = read_volume_file(folder / "001_LI_mask.nii.gz")
    out = tmp_path_factory.mktemp("reduce_gui")
    return (
        write_volume_file(_halved(ct, ct.array), out / "pelvis.nii.gz"),
        write_volume_file(_halved(ct, frag.array.astype(np.uint8)), out / "fragments.nii.gz"),
    )


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.timeout(900)
def test_reduce_step_puts_the_fragment_back_and_nudges_follow(window, pelvis_files, tmp_path):
    ct_file, frag_file = pelvis_files
    d, w, c = window, window.w, window.c
    c.open_path(ct_file)
    d.wait(lambda: c.volume is not None and not c.busy, 120, "the CT")
    w.go_to("reduce")
    assert w.step == "reduce"
    panel = w.panels["reduce"]
    run = panel.findChild(QPushButton, "run_reduce")
    assert not run.isEnabled() and "Open the fragment labels first" in panel.fragments_label.text()
    c.open_fragments(frag_file)
    d.wait(lambda: c.ws.reducing.labels is not None and not c.busy, 60, "the fragments")
    assert panel.fragments_label.text().startswith("2 fragments: main fragment")
    assert panel.side.currentData() == "left"  # guessed from where the fragments lie
    d.qtbot.mouseClick(run, Qt.MouseButton.LeftButton)
    d.wait(lambda: c.ws.reducing.result is not None and not c.busy, 600, "the reduction")
    assert not d.errors()
    table = panel.table
    assert table.rowCount() == 2
    names = [table.item(i, 0).text() for i in range(2)]
    assert names == ["main fragment", "fragment 3"]
    moved = float(table.item(1, 1).text())
    assert moved > 2.0 and float(table.item(0, 1).text()) == 0.0
    before, after = (float(v) for v in table.item(1, 3).text().split(" → "))
    assert after < before
    assert {"template", "fragment_1", "fragment_3", "ghost_3"} <= set(w.view3d.plotter.actors)
    d.shot("reduce_window")
    pictures = []
    for key in ("before", "after"):
        d.qtbot.mouseClick(panel.findChild(QRadioButton, f"reduce_show_{key}"), Qt.MouseButton.LeftButton)
        d.settle()
        assert "ghost_3" not in w.view3d.plotter.actors
        pictures.append(d.shots / f"reduce_{key}_3d.png")
        w.view3d.screenshot(str(pictures[-1]))
    _side_by_side(pictures, ("before (the CT)", "after (reduced)"), d.shots / "reduce_before_after.png")
    d.qtbot.mouseClick(panel.findChild(QRadioButton, "reduce_show_both"), Qt.MouseButton.LeftButton)

    table.selectRow(1)
    assert c.ws.reducing.selected == 3
    panel.axis.setCurrentIndex(0)
    plus = panel.findChild(QPushButton, "nudge_mm_plus")
    for _ in range(3):
        d.qtbot.mouseClick(plus, Qt.MouseButton.LeftButton)
    d.settle()
    assert table.item(1, 0).text() == "fragment 3 (nudged)"
    nudged_after = float(table.item(1, 3).text().split(" → ")[1])
    assert nudged_after > after  # 3 mm off the computed place fits the template worse
    shift = c.ws.reducing.matrix(3)[:3, 3] - c.ws.reducing.result.reduction.fragment(3).matrix[:3, 3]
    assert shift == pytest.approx([3.0, 0.0, 0.0], abs=1e-6)
    d.qtbot.mouseClick(panel.findChild(QPushButton, "nudge_reset"), Qt.MouseButton.LeftButton)
    assert table.item(1, 0).text() == "fragment 3" and float(table.item(1, 1).text()) == moved

    panel.colour.setCurrentIndex(1)
    d.settle()
    assert w.view3d.plotter.scalar_bars
    d.shot("reduce_deviation")

    c.ws.filter_parameters = fast_filter_parameters()
    out = tmp_path / "reduced.stl"
    panel.make_models(str(out))
    d.wait(
        lambda: out.is_file() and (tmp_path / "reduced_mirror.stl").is_file() and not c.busy,
        600,
        "the models",
    )
    assert not d.errors()
    w.go_to("view")
    assert w.step == "view" and "template" not in w.view3d.plotter.actors  # the case's scene is back
