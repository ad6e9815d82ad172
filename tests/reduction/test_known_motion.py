"""Known motion (issue 22's judgement): 001_RI broken by planes into 2 or 3 pieces, each moved by
2-10 mm and 2-10 degrees, the unbroken bone as the template: the motion between the pieces comes
back within 1 mm (mean over each piece's bone) and 1 degree."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from acetadesk.imaging.files import read_volume_file
from acetadesk.reduction import rigid
from acetadesk.reduction.reduce import reduce_fragments
from acetadesk.reduction.synthetic import broken_bone, motion_errors
from acetadesk.segmentation.threshold import threshold_mask

CUTS = {2: [np.array([0.0, 0.3, 1.0])], 3: [np.array([0.0, 0.3, 1.0]), np.array([0.0, 1.0, 0.2])]}


@pytest.fixture(scope="module")
def healthy(shared_data: Path):
    ct = read_volume_file(shared_data / "pelvic-fracture-001" / "001_RI.nii.gz", hu=True)
    return ct, threshold_mask(ct, 250.0)


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.parametrize(("pieces", "seed"), [(2, 1), (3, 2)])
def test_known_motion_between_pieces_comes_back(healthy, pieces, seed):
    ct, mask = healthy
    broken = broken_bone(mask, ct, CUTS[pieces], seed)
    assert sorted(broken.motions) == list(range(1, pieces + 1))
    for k, m in broken.motions.items():  # each piece moved as the judgement says
        shift = rigid.apply(m, broken.pieces[k].mean(axis=0)[None])[0] - broken.pieces[k].mean(axis=0)
        assert 2.0 - 0.1 <= np.linalg.norm(shift) <= 10.0 + 0.1  # the sample's mean, not the centre
        assert 2.0 <= rigid.angle_deg(m) <= 10.0 + 1e-6
    result = reduce_fragments(broken.labels, ct, mask)
    errors = motion_errors(result.matrices(), broken)
    assert set(errors) == set(broken.motions)
    for k, (mm, deg) in errors.items():
        assert mm < 1.0, f"piece {k}: {mm:.2f} mm"
        assert deg < 1.0, f"piece {k}: {deg:.2f} deg"
    for f in result.fragments[1:]:
        assert f.residual_mm < 0.5 < f.residual_before_mm
