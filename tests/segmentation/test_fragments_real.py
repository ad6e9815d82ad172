"""Fragments of real and phantom fractures against their truth (slow: one analysis per bone).

Definitions the issue's reviewer uses too: IoU on the bone voxels >= 250 HU; seeds at the deepest
point of each truth fragment; 10 random interior points (>= 2 mm inside) per fragment.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.fragments import FragmentSplitter

pytestmark = [pytest.mark.slow]
BONE_HU = 250.0


def fragment_iou(labels: np.ndarray, truth: np.ndarray, bone: np.ndarray, truth_labels) -> list[float]:
    """IoU of fragment k (k-th seed) with truth label truth_labels[k-1], on bone voxels with a truth."""
    scored = bone & (truth > 0)
    out = []
    for k, t in enumerate(truth_labels, start=1):
        p, g = (labels == k) & scored, (truth == t) & scored
        out.append(float((p & g).sum() / (p | g).sum()))
    return out


def seeds_mm(vol: Volume, truth: np.ndarray, truth_labels, rng: np.random.Generator | None, n: int = 1):
    """Deepest points of the truth fragments (rng None), or n random interior points of each."""
    spacing = vol.spacing[::-1]
    per_fragment = []
    for t in truth_labels:
        depth = ndimage.distance_transform_edt(truth == t, sampling=spacing)
        if rng is None:
            picks = [np.unravel_index(int(depth.argmax()), depth.shape)]
        else:
            inner = np.argwhere(depth >= 2.0)
            picks = [tuple(inner[i]) for i in rng.choice(len(inner), n, replace=False)]
        per_fragment.append([tuple(vol.index_to_physical(np.array(p[::-1], float))) for p in picks])
    return [list(s) for s in zip(*per_fragment, strict=True)]


@pytest.fixture(scope="module")
def li(shared_data):
    import SimpleITK as sitk

    from acetadesk.imaging.load import load_ct

    folder = shared_data / "pelvic-fracture-001"
    vol = load_ct(folder / "001_LI.nii.gz")
    truth = sitk.GetArrayFromImage(sitk.ReadImage(str(folder / "001_LI_mask.nii.gz")))
    bone = vol.array >= BONE_HU
    return vol, truth, bone, FragmentSplitter(vol, bone)


def test_001_li_deepest_point_seeds(li):
    vol, truth, bone, splitter = li
    (seeds,) = seeds_mm(vol, truth, (1, 3), None)
    fs = splitter.split(seeds)
    ious = fragment_iou(fs.labels, truth, bone, (1, 3))
    print("001_LI deepest-point seeds: IoU", [round(v, 4) for v in ious])
    assert min(ious) >= 0.95


def test_001_li_random_interior_seeds(li):
    vol, truth, bone, splitter = li
    rng = np.random.default_rng(20)
    worst = [
        min(fragment_iou(splitter.split(seeds).labels, truth, bone, (1, 3)))
        for seeds in seeds_mm(vol, truth, (1, 3), rng, n=10)
    ]
    print(f"001_LI random seeds: min {min(worst):.4f} mean {np.mean(worst):.4f}")
    assert min(worst) >= 0.9


def test_001_li_proposal_finds_both_fragments(li):
    _vol, truth, bone, splitter = li
    fs = splitter.propose()
    assert fs.count >= 2
    best = [max(fragment_iou(fs.labels, truth, bone, [t] * fs.count)) for t in (1, 3)]
    print("001_LI proposal: best IoU per truth fragment", [round(v, 4) for v in best])
    assert min(best) >= 0.9


@pytest.fixture(scope="module")
def phantom():
    from acetadesk.sample.phantom import (
        PhantomGeometry,
        PhantomSpec,
        contact_fractures,
        phantom_with_truth,
    )

    spec = PhantomSpec(
        spacing=(1.0, 1.0, 1.0),
        x_range=(-130.0, -20.0),
        y_range=(-70.0, 75.0),
        z_range=(-40.0, 118.0),
        geometry=PhantomGeometry(contacts=contact_fractures()),
    )
    vol, _, truth = phantom_with_truth(spec)
    bone = (vol.array >= BONE_HU) & ndimage.binary_dilation(truth > 0, iterations=2)
    return vol, truth, bone


def test_phantom_contact_fractures_three_fragments(phantom):
    vol, truth, bone = phantom
    # the contact patches really join the fragments: one piece of the threshold
    pieces, _n = ndimage.label(bone)
    sizes = np.bincount(pieces.ravel())[1:]
    assert sizes.max() > 0.98 * sizes.sum()
    splitter = FragmentSplitter(vol, bone)
    (seeds,) = seeds_mm(vol, truth, (1, 2, 3), None)
    labels = splitter.split(seeds).labels
    ious = fragment_iou(labels, truth, bone, (1, 2, 3))
    wing = fragment_iou(np.where(labels == 3, 2, labels), np.where(truth == 3, 2, truth), bone, (1, 2))
    print("phantom deepest-point seeds: IoU", [round(v, 4) for v in ious], "wing as one:", wing)
    assert min(wing) >= 0.95, "the wing comes off the main fragment at its contact patch"
    # the crack across the thin (2.6 mm) fossa is the method's weak spot: measured 0.71-0.92
    assert min(ious) >= 0.65
    rng = np.random.default_rng(5)
    for seeds in seeds_mm(vol, truth, (1, 2, 3), rng, n=3):
        labels = splitter.split(seeds).labels
        assert fragment_iou(labels, truth, bone, (1,))[0] >= 0.95
