"""Fragment bodies laid apart on the bed: on a flat side, apart by the gap, inside the bed."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from acetadesk.base.errors import PrintingError
from acetadesk.printing.slicing.lay_apart import lay_apart, lay_apart_on


def _tilted_box(size, angle_deg, at):
    box = trimesh.creation.box(size)
    box.apply_transform(trimesh.transformations.rotation_matrix(np.radians(angle_deg), [1, 1, 0]))
    box.apply_translation(at)
    return box


def test_bodies_rest_on_a_flat_side_apart_by_the_gap_inside_the_area():
    bodies = [_tilted_box((60, 30, 5), 35, (0, 0, 0)), _tilted_box((40, 20, 4), 70, (5, 5, 5))]
    laid = lay_apart(bodies, 223, 205, 205, gap_mm=10)
    for before, after, thin in zip(bodies, laid.meshes, (5, 4), strict=True):
        assert after.bounds[0][2] == pytest.approx(0, abs=1e-6)
        assert before.extents[2] > thin + 5  # tilted as given
        assert after.extents[2] == pytest.approx(thin, abs=1e-6)  # on its largest face
        assert np.all(after.bounds[0][:2] >= -1e-6)
        assert after.bounds[1][0] <= 223 and after.bounds[1][1] <= 205
        # a rigid move: same volume, same shape
        assert after.volume == pytest.approx(before.volume, rel=1e-6)
    a, b = (m.bounds for m in laid.meshes)
    apart = max(b[0][0] - a[1][0], a[0][0] - b[1][0], b[0][1] - a[1][1], a[0][1] - b[1][1])
    assert apart >= 10 - 1e-6
    for mesh, before, m in zip(laid.meshes, bodies, laid.transforms, strict=True):
        moved = trimesh.transformations.transform_points(before.vertices, m)
        assert np.allclose(moved, mesh.vertices, atol=1e-6)


def test_rows_wrap_and_a_bed_too_small_is_refused_in_one_sentence():
    bodies = [trimesh.creation.box((80, 40, 5)) for _ in range(5)]
    laid = lay_apart(bodies, 223, 205, 205, gap_mm=10)
    ys = sorted({round(m.bounds[0][1], 3) for m in laid.meshes})
    assert len(ys) == 3  # two a row: 80 + 10 + 80 + 10 + 80 = 260 > 223
    with pytest.raises(PrintingError, match="do not fit side by side"):
        lay_apart([trimesh.creation.box((100, 90, 5)) for _ in range(6)], 223, 205, 205)
    with pytest.raises(PrintingError, match="does not fit"):
        lay_apart([trimesh.creation.box((300, 10, 5))], 223, 205, 205)


def test_the_um2_area_comes_from_its_cura_definition_less_the_adhesion():
    laid = lay_apart_on([trimesh.creation.box((30, 30, 3))])
    w, d = laid.area_mm
    assert w <= 223 and d <= 205 and w > 180 and d > 160


@pytest.mark.slow
def test_the_print_task_lays_the_bodies_apart_and_estimates_them_as_laid(engine, tmp_path):
    from acetadesk.base.progress import Task
    from acetadesk.printing.slicing.gcode_islands import layer_islands
    from acetadesk.printing.slicing.slicer import slice_model
    from acetadesk.tasks.print_tasks import LAID_APART, estimate_laid_apart

    files = []
    for i, size in enumerate([(30, 20, 4), (20, 12, 3)]):
        box = _tilted_box(size, 40, (0, 0, 0))  # overlapping where they are: apart only once laid out
        files.append(str(tmp_path / f"body_{i}.stl"))
        box.export(files[-1])
    res = estimate_laid_apart(Task(), files, None, str(tmp_path / "out"))
    est = res["estimates"][LAID_APART]
    assert est["print_time_s"] > 0 and est["bodies"] == 2 and res["placement"]["fits"]
    laid = trimesh.load(res["model"])
    assert laid.extents[2] == pytest.approx(4, abs=1e-3)  # both flat on the plate
    slice_model(res["model"], tmp_path / "laid.gcode", orientation="asis")
    islands = layer_islands(tmp_path / "laid.gcode")
    assert min(islands.values()) >= 1 and max(islands.values()) == 2
    refused = estimate_laid_apart(Task(), [files[0]] * 1, None, str(tmp_path / "x"), gap_mm=-1)
    assert refused["model"] is None and "gap" in refused["refusals"][LAID_APART]
