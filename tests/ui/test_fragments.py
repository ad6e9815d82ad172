"""The Fragments box of the Segment step: three seeds colour three fragments at once, merge, undo."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QListWidget, QPushButton

pytestmark = [pytest.mark.slow, pytest.mark.gui]

SPEC_KW = {
    "spacing": (1.0, 1.0, 1.0),
    "x_range": (-130.0, -20.0),
    "y_range": (-70.0, 75.0),
    "z_range": (-40.0, 118.0),
}


@pytest.fixture(scope="module")
def fractured(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    """The phantom with its two contact fractures (three fragments), and a seed deep in each."""
    from scipy import ndimage

    from acetadesk.sample.phantom import (
        PhantomGeometry,
        PhantomSpec,
        contact_fractures,
        phantom_fragments,
        write_phantom_case,
    )

    spec = PhantomSpec(**SPEC_KW, geometry=PhantomGeometry(contacts=contact_fractures()))
    folder = write_phantom_case(tmp_path_factory.mktemp("fractured"), spec)
    truth = phantom_fragments(spec)
    origin = np.array([spec.x_range[0], spec.y_range[0], spec.z_range[0]])
    seeds = []
    for k in (1, 2, 3):
        depth = ndimage.distance_transform_edt(truth == k)
        kji = np.unravel_index(int(depth.argmax()), depth.shape)
        seeds.append(origin + np.array(kji[::-1], dtype=float))
    return folder, seeds


def _shown(c, n: int) -> bool:
    fs = c.ws.fragments.fragments
    return not c.busy and fs is not None and fs.count == n and len(c.fragment_surfaces) == n


@pytest.mark.timeout(400)
def test_three_seeds_colour_three_fragments_merge_and_undo(window, fractured, monkeypatch):
    import acetadesk.sample.phantom as phantom
    from acetadesk.segmentation.threshold import BONE_UPPER_HU
    from acetadesk.workspace.tools import GestureInput

    folder, seeds = fractured
    monkeypatch.setattr(phantom, "sample_case_dir", lambda task=None: folder)
    d, w, c = window, window.w, window.c
    c.open_sample()
    d.wait(lambda: c.volume is not None and not c.busy, 120, "the fractured phantom")
    c.edit("threshold", lower_hu=phantom.SAMPLE_LOWER_HU, upper_hu=BONE_UPPER_HU)
    d.wait(lambda: not c.busy and c.labelmap.voxel_count > 0, 60, "the threshold")
    c.edit("keep_island", point_mm=seeds[0])
    d.wait(lambda: not c.busy, 60, "keep the hemipelvis")
    w.go_to("segment")
    panel = w.panels["segment"]
    seed_tool = panel.findChild(QPushButton, "tool_fragment_seed")
    d.qtbot.mouseClick(seed_tool, Qt.MouseButton.LeftButton)
    assert c.tool == "fragment_seed"
    revision = c.labelmap.revision
    for n, p in enumerate(seeds, start=1):
        c.gesture("fragment_seed", GestureInput([p]))
        d.wait(lambda n=n: _shown(c, n), 240, f"seed {n}")
    assert c.labelmap.revision == revision
    items = panel.findChild(QListWidget, "fragments_list")
    assert items.count() == 3 and items.item(0).text().startswith("1  main fragment")
    assert {f"fragment_{k}" for k in (1, 2, 3)} <= set(w.view3d.plotter.actors)
    c.set_cursor(seeds[1])
    d.wait_3d()
    path = d.shot("segment_fragments")
    assert path.is_file()
    panel.fragments.first.setValue(2)
    panel.fragments.second.setValue(3)
    d.qtbot.mouseClick(panel.fragments.merge, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and c.ws.fragments.fragments.count == 2, 60, "the merge")
    d.qtbot.mouseClick(panel.fragments.undo, Qt.MouseButton.LeftButton)
    d.wait(lambda: not c.busy and c.ws.fragments.fragments.count == 3, 60, "the undo")
    assert not d.errors()
