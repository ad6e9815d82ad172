"""The reduced model: fragments moved onto one grid, joined or kept apart by the clearance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from acetadesk.base.errors import ReductionError
from acetadesk.reduction import rigid
from acetadesk.reduction.model import clear_of_others, joined_mask, reduced_labels, reduced_model
from acetadesk.reduction.synthetic import cut_by_planes
from acetadesk.surface.pipeline import FilterParameters
from tests.reduction.shapes import toy_bone


@pytest.fixture(scope="module")
def pieces():
    mask, vol = toy_bone()
    return cut_by_planes(mask, vol, [np.array([0.0, 1.0, 0.2])]), vol


def _centre(labels, grid, k):
    return grid.index_to_physical(np.argwhere(labels == k)[:, ::-1].astype(float)).mean(axis=0)


def test_reduced_labels_move_each_fragment_by_its_matrix(pieces):
    labels, vol = pieces
    c1, c2 = _centre(labels, vol, 1), _centre(labels, vol, 2)
    away = 12.0 * (c2 - c1) / np.linalg.norm(c2 - c1)  # moved off the other piece: no overlap
    shift = rigid.motion(rigid.rotation(np.radians([0.0, 0.0, 6.0])), away, c2)
    red = reduced_labels(labels, vol, {1: np.eye(4), 2: shift}, [1, 2])
    for k, m in ((1, np.eye(4)), (2, shift)):
        want = rigid.apply(m, _centre(labels, vol, k)[None])[0]
        assert _centre(red.labels, red.grid, k) == pytest.approx(want, abs=0.3)
        assert np.count_nonzero(red.labels == k) == pytest.approx(np.count_nonzero(labels == k), rel=0.03)


def test_joined_is_one_piece_and_a_shell_is_reused_only_when_clear(pieces):
    labels, vol = pieces
    red = reduced_labels(labels, vol, {1: np.eye(4), 2: np.eye(4)}, [1, 2])
    assert ndimage.label(joined_mask(red))[1] == 1
    from acetadesk.surface.mesh import extract_surface

    own = extract_surface(red.labels == 2, red.grid)
    assert not clear_of_others(own, red.labels, 2, red.grid, 0.4)  # it touches fragment 1
    c1, c2 = _centre(labels, vol, 1), _centre(labels, vol, 2)
    away = rigid.motion(np.eye(3), 25.0 * (c2 - c1) / np.linalg.norm(c2 - c1))
    far = reduced_labels(labels, vol, {1: np.eye(4), 2: away}, [1, 2])
    moved = own.copy()
    moved.points = rigid.apply(away, np.asarray(own.points))
    assert clear_of_others(moved, far.labels, 2, far.grid, 0.4)


@pytest.mark.slow
def test_apart_model_is_separate_printable_bodies(pieces, tmp_path):
    labels, vol = pieces
    red = reduced_labels(labels, vol, {1: np.eye(4), 2: np.eye(4)}, [1, 2])
    params = FilterParameters(resolution_mm=1.0, shell_voxel_mm=0.5)
    model = reduced_model(red, "apart", 0.4, params)
    assert model.bodies == 2 and model.shells is not None and model.reused == []
    assert model.min_gap_mm is not None and model.min_gap_mm >= 0.4
    assert model.report()["printable"] and model.report()["gaps_mm"]["1-2"] == pytest.approx(
        model.min_gap_mm, abs=1e-3
    )
    # written as its bodies: one 3MF object per fragment (what the CLI's reduce --out x.3mf writes)
    from acetadesk.surface.fragment_shells import read_3mf_objects
    from acetadesk.tasks.reduce_task import write_reduced

    objects = read_3mf_objects(write_reduced(model, tmp_path / "apart.3mf")[0])
    assert [o["triangles"] for o in objects] == [b.shell.n_cells for b in model.shells.bodies]
    assert len(write_reduced(model, tmp_path / "apart.stl")) == 3  # all in place, then each
    # shells made before but within a voxel of the other fragment are made again, not reused
    made = {b.label: b.shell for b in model.shells.bodies}
    again = reduced_model(red, "apart", 0.4, params, made=made)
    assert again.reused == [] and again.min_gap_mm == pytest.approx(model.min_gap_mm, abs=1e-6)
    with pytest.raises(ReductionError, match=r"between 0\.05 mm"):
        reduced_model(red, "apart", 0.01, params)
    with pytest.raises(ReductionError, match="joined' or 'apart"):
        reduced_model(red, "glued", 0.6, params)
