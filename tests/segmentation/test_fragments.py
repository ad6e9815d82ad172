"""Fragments on small synthetic bones: two blocks pressed together over a patch, a loose chip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from acetadesk.base.errors import SegmentationError
from acetadesk.imaging.volume import Volume
from acetadesk.segmentation.fragment_files import read_fragments, table_path, write_fragments
from acetadesk.segmentation.fragments import (
    MAX_FRAGMENTS,
    FragmentSplitter,
    merge_fragments,
    propose_fragments,
    split_fragments,
)


def blocks(chip: bool = False) -> tuple[Volume, np.ndarray]:
    """Two bone blocks (1 mm voxels) along x, a 1 mm fracture gap between them at x = 30 except a
    4 x 4 mm contact patch; cortex 1200 HU, marrow 300 HU; optionally a loose chip beside them."""
    hu = np.full((30, 40, 64), -50, dtype=np.int16)  # [k, j, i]
    hu[5:25, 5:35, 4:60] = 1200
    hu[7:23, 7:33, 6:58] = 300
    hu[5:25, 5:35, 30] = 40  # the gap
    hu[13:17, 18:22, 30] = 1200  # the contact patch
    if chip:
        hu[10:13, 37:40, 10:13] = 1200
    vol = Volume(hu, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), np.eye(3))
    truth = np.zeros(hu.shape, dtype=np.uint8)
    truth[5:25, 5:35, 4:30] = 1
    truth[5:25, 5:35, 31:60] = 2
    return vol, truth


LEFT, RIGHT = (15.0, 20.0, 12.0), (45.0, 12.0, 20.0)  # x, y, z mm: inside each block


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def test_two_blocks_split_along_the_gap_whatever_the_seeds():
    vol, truth = blocks()
    bone = vol.array >= 250
    splitter = FragmentSplitter(vol, bone)
    corners = [(6.0, 8.0, 8.0), (58.0, 31.0, 21.0)]
    beside_the_gap = [(28.0, 20.0, 15.0), (33.0, 20.0, 15.0)]
    for seeds in ([LEFT, RIGHT], corners, beside_the_gap):
        fs = splitter.split(seeds)
        assert fs.count == 2
        for k in (1, 2):
            assert iou(fs.mask(k) & bone, (truth == k) & bone) > 0.97, (seeds, k)
        assert not (fs.labels.astype(bool) & ~bone).any(), "only segmented voxels are labelled"
        assert (fs.labels.astype(bool) == bone).all(), "every bone voxel is in a fragment"
    reversed_ = splitter.split([RIGHT, LEFT])
    assert iou(reversed_.mask(1), truth == 2) > 0.9, "label k is the k-th seed's fragment"
    assert [f.name for f in fs.fragments] == ["main fragment", "fragment 2"]
    assert fs.fragments[0].colour != fs.fragments[1].colour
    assert fs.fragments[0].volume_cm3 == pytest.approx(fs.fragments[0].voxels / 1000.0)


def test_proposal_finds_both_blocks():
    vol, truth = blocks()
    bone = vol.array >= 250
    fs = propose_fragments(vol, bone)
    assert fs.count == 2 and fs.method == "proposal"
    assert fs.fragments[0].voxels >= fs.fragments[1].voxels, "numbered by volume"
    best = [max(iou(fs.mask(k), (truth == t) & bone) for k in (1, 2)) for t in (1, 2)]
    assert min(best) > 0.95


def test_a_loose_chip_goes_to_the_nearest_fragment():
    vol, _ = blocks(chip=True)
    bone = vol.array >= 250
    fs = split_fragments(vol, bone, [LEFT, RIGHT])
    assert (fs.labels[10:13, 37:40, 10:13] == 1).all()


def test_bad_input_is_refused_with_one_sentence():
    vol, _ = blocks()
    bone = vol.array >= 250
    with pytest.raises(SegmentationError, match=r"seed 2 .* is not on the bone"):
        split_fragments(vol, bone, [LEFT, (45.0, 0.5, 20.0)])  # 4.5 mm off the block's side
    with pytest.raises(SegmentationError, match="seeds 1 and 2 lie in one piece of bone"):
        split_fragments(vol, bone, [LEFT, (16.0, 21.0, 13.0)])
    with pytest.raises(SegmentationError, match=f"at most {MAX_FRAGMENTS} fragments"):
        split_fragments(vol, bone, [LEFT] * 21)
    with pytest.raises(SegmentationError, match="the segmentation is empty"):
        split_fragments(vol, np.zeros_like(bone), [LEFT, RIGHT])
    with pytest.raises(SegmentationError, match="outside the CT"):
        split_fragments(vol, bone, [LEFT, (500.0, 0.0, 0.0)])
    with pytest.raises(SegmentationError, match="one seed per fragment"):
        split_fragments(vol, bone, [])


def test_a_seed_just_off_the_bone_snaps_onto_it():
    vol, truth = blocks()
    bone = vol.array >= 250
    fs = split_fragments(vol, bone, [LEFT, (45.0, 3.5, 20.0)])  # 1.5 mm outside the block
    assert iou(fs.mask(2), (truth == 2) & bone) > 0.97


def test_merge_renumbers_and_keeps_the_table():
    vol, _ = blocks(chip=False)
    bone = vol.array >= 250
    splitter = FragmentSplitter(vol, bone)
    fs = splitter.split([LEFT, RIGHT])
    merged = merge_fragments(fs, 1, 2)
    assert merged.count == 1
    assert (merged.labels.astype(bool) == bone).all()
    assert merged.fragments[0].voxels == int(bone.sum())
    with pytest.raises(SegmentationError, match="two different fragments"):
        merge_fragments(fs, 1, 1)


def test_fragment_files_round_trip(tmp_path):
    vol, _ = blocks()
    bone = vol.array >= 250
    fs = split_fragments(vol, bone, [LEFT, RIGHT]).renamed(2, "posterior column")
    path = write_fragments(fs, vol, tmp_path / "frag.nii.gz")
    table = json.loads(table_path(path).read_text())
    assert table["fragments"][1]["name"] == "posterior column"
    assert table["fragments"][0]["seed_mm"] == list(LEFT)
    back = read_fragments(path, vol)
    assert (back.labels == fs.labels).all()
    assert [f.name for f in back.fragments] == ["main fragment", "posterior column"]
    assert back.fragments[0].seed_mm == LEFT
    other = Volume(vol.array[:, :, :40], vol.spacing, vol.origin, vol.direction)
    with pytest.raises(SegmentationError, match=r"grid .* differs from the CT"):
        read_fragments(path, other)


def test_cli_fragments_writes_labels_and_refuses_bad_input(tmp_path, capsys):
    from acetadesk.cli import main
    from acetadesk.imaging.files import read_volume_file, write_volume_file

    vol, truth = blocks()
    ct = write_volume_file(vol, tmp_path / "ct.nii.gz")
    out, report = tmp_path / "frag.nii.gz", tmp_path / "frag.json"
    seeds = ["--seed", "15,20,12", "--seed", "45,12,20"]
    assert main(["fragments", str(ct), *seeds, "--out", str(out), "--report", str(report), "-q"]) == 0
    labels = read_volume_file(out).array
    bone = vol.array >= 250
    assert iou((labels == 2) & bone, (truth == 2) & bone) > 0.97
    assert json.loads(report.read_text())["fragments"][1]["seed_mm"] == [45.0, 12.0, 20.0]
    assert main(["fragments", str(ct), "--propose", "--out", str(tmp_path / "p.nii.gz"), "-q"]) == 0
    assert read_volume_file(tmp_path / "p.nii.gz").array.max() == 2
    capsys.readouterr()
    before = out.stat().st_mtime_ns
    cases = [
        (["--seed", "15,20,12", "--seed", "45,0.5,20"], "seed 2 (45.0, 0.5, 20.0 mm) is not on the bone"),
        (["--seed", "15,20,12", "--seed", "16,21,13"], "seeds 1 and 2 lie in one piece of bone"),
        ([x for i in range(21) for x in ("--seed", f"15,20,{i}")], "21 seeds given: at most 20"),
        (["--seed", "15,20,12", "--lower", "5000"], "nothing in the CT lies above 5000 HU"),
        ([], "give one --seed X,Y,Z per fragment"),
        (["--seed", "a,b"], "give three numbers in mm"),
    ]
    for extra, message in cases:
        assert main(["fragments", str(ct), *extra, "--out", str(out)]) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert out.stat().st_mtime_ns == before, "nothing changed"
