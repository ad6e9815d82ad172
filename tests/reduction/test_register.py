"""Registration of fragments onto a template, on a small synthetic bone (fast)."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.base.errors import ReductionError
from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import reduce_fragments
from acetadesk.reduction.synthetic import broken_bone, motion_errors
from tests.reduction.shapes import toy_bone


@pytest.fixture(scope="module")
def toy():
    return toy_bone()


@pytest.mark.parametrize(("normals", "seed"), [([np.array([0.2, 1.0, 0.3])], 3), ([[0, 1, 0.2], [0.3, 0, 1]], 4)])
def test_known_motion_on_a_toy_bone(toy, normals, seed):
    mask, vol = toy
    broken = broken_bone(mask, vol, [np.asarray(n, float) for n in normals], seed)
    before = {k: rigid.angle_deg(rigid.relative(broken.motions[1], m)) for k, m in broken.motions.items()}
    assert all(a > 1.0 for k, a in before.items() if k != 1)  # the pieces did move against each other
    result = reduce_fragments(broken.labels, vol, mask)
    errors = motion_errors(result.matrices(), broken)
    for k, (mm, deg) in errors.items():
        assert mm < 0.6, (k, mm, deg)
        assert deg < 1.0, (k, mm, deg)
    main = result.fragment(1)
    assert main.matrix == pytest.approx(np.eye(4))
    for f in result.fragments[1:]:
        assert f.residual_mm < f.residual_before_mm
        assert f.residual_mm < 0.5


def test_reduction_refuses_what_it_cannot_use(toy):
    mask, vol = toy
    labels = mask.astype(np.int16)
    with pytest.raises(ReductionError, match="no fragment"):
        reduce_fragments(np.zeros_like(labels), vol, mask)
    with pytest.raises(ReductionError, match="grid"):
        reduce_fragments(labels[:-1], vol, mask)
    tiny = labels.copy()
    tiny[tuple(np.argwhere(mask)[0])] = 2
    with pytest.raises(ReductionError, match="fragment 2 holds less than"):
        reduce_fragments(tiny, vol, mask)
    with pytest.raises(ReductionError, match="template holds no hemipelvis"):
        reduce_fragments(labels, vol, np.zeros_like(mask))
    with pytest.raises(ReductionError, match="fractional"):
        reduce_fragments(labels.astype(np.float32) * 0.5, vol, mask)
