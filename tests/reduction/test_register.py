"""What the reduction refuses, on a small synthetic bone (fast); the known-motion checks on the real
bone are in test_known_motion.py (a toy with a round rim lets pieces slide along it: it says nothing
about a pelvis)."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.base.errors import ReductionError
from acetadesk.reduction.reduce import reduce_fragments
from tests.reduction.shapes import toy_bone


@pytest.fixture(scope="module")
def toy():
    return toy_bone()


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
