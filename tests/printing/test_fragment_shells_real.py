"""Per-fragment shells of the real fracture 001_LI (0.86 mm, at its own resolution): split by seeds at
the deepest point of each truth fragment, then one shell per fragment. As many watertight bodies as
fragments, each >= 95% of its area over its own fragment, the bodies at least the clearance apart,
and CuraEngine's G-code never joins them: in every layer analysed, no island of plastic reaches into two
bodies, and each layer has an island per body it cuts. Slow: the analysis and two filter runs."""

from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from acetadesk.surface.fragment_shells import DEFAULT_CLEARANCE_MM, filter_fragments
from tests.segmentation.test_fragments_real import BONE_HU, seeds_mm

pytestmark = [pytest.mark.slow]

SLICED_FACES = 150_000
LAYER_STEP = 24
"""Every 24th of the ~680 layers is analysed (island by island, 0.2 mm path points): 9 min for all
of them at load 50; the phantom's bodies (tests/printing/test_fragment_shells.py) are checked in
every layer."""


@pytest.fixture(scope="module")
def li_shells(shared_data):
    import SimpleITK as sitk

    from acetadesk.imaging.load import load_ct
    from acetadesk.segmentation.fragments import FragmentSplitter

    folder = shared_data / "pelvic-fracture-001"
    vol = load_ct(folder / "001_LI.nii.gz")
    truth = sitk.GetArrayFromImage(sitk.ReadImage(str(folder / "001_LI_mask.nii.gz")))
    (seeds,) = seeds_mm(vol, truth, (1, 3), None)
    fragments = FragmentSplitter(vol, vol.array >= BONE_HU).split(seeds)
    return fragments, filter_fragments(fragments, vol)


@pytest.mark.timeout(900)
def test_001_li_one_watertight_body_per_fragment_the_clearance_apart(li_shells):
    fragments, shells = li_shells
    print("001_LI fragment shells:", shells.report())
    assert len(shells.bodies) == fragments.count == 2
    for body in shells.bodies:
        checks = body.result.checks
        assert checks is not None and checks.watertight and checks.manifold and checks.positive_volume
        # the cut that keeps the bodies apart (manifold3d) is retried a little further in while it
        # leaves an edge through a neighbouring triangle (1 per body on this bone at the first try)
        assert checks.self_intersections == 0 and checks.printable, checks.as_dict()
        assert body.own_area_share >= 0.95
    assert "1-2" in shells.gaps_mm, "the fragments touch: their bodies lie within 5 mm"
    assert shells.min_gap_mm >= DEFAULT_CLEARANCE_MM


def _layers_with_z(gcode) -> dict[int, float]:
    out, layer = {}, None
    with open(gcode, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith(";LAYER:"):
                layer = int(line[7:])
            elif layer is not None and layer not in out and line.startswith(("G0 ", "G1 ")):
                m = re.search(r"Z(-?[\d.]+)", line)
                if m:
                    out[layer] = float(m.group(1))
    return out


@pytest.mark.timeout(900)
def test_001_li_curaengine_never_joins_the_bodies(li_shells, engine, tmp_path, monkeypatch):
    from acetadesk.printing.slicing import gcode_islands
    from acetadesk.printing.slicing.estimate_copy import decimated
    from acetadesk.printing.slicing.gcode_islands import layer_paths
    from acetadesk.printing.slicing.slicer import slice_model

    _fragments, shells = li_shells
    # each body sliced as the estimate slices a shell: a copy of SLICED_FACES triangles (within a few
    # hundredths of a mm of the full body, against a 0.8 mm gap), so that slicing and the per-layer
    # analysis take a minute or two, not nine
    meshes = [
        decimated(
            trimesh.Trimesh(np.asarray(b.shell.points), b.shell.faces.reshape(-1, 4)[:, 1:]), SLICED_FACES
        )
        for b in shells.bodies
    ]
    lie_down = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])  # 205 mm tall as scanned
    for m in meshes:
        m.apply_transform(lie_down)
    lo = trimesh.util.concatenate(meshes).bounds[0]
    for m in meshes:  # on the plate as given (the slicer centres the footprint)
        m.apply_translation(-lo)
    stl = tmp_path / "li.stl"
    trimesh.util.concatenate(meshes).export(stl)
    slice_model(str(stl), tmp_path / "li.gcode", orientation="asis")
    # a point every 0.2 mm along the paths (not 0.05): still closer than the line width, so one
    # path stays one island, and 16 times fewer pairs
    monkeypatch.setattr(gcode_islands, "STEP_MM", 0.2)
    paths, zs = layer_paths(tmp_path / "li.gcode"), _layers_with_z(tmp_path / "li.gcode")
    everything = np.concatenate(list(paths.values()))
    both = np.concatenate([m.vertices for m in meshes])
    shift = (everything.min(axis=0) + everything.max(axis=0)) / 2 - (
        both[:, :2].min(0) + both[:, :2].max(0)
    ) / 2
    trees = [cKDTree(m.vertices) for m in meshes]
    joined_layers, missing = [], []
    for layer, pts in paths.items():
        if layer % LAYER_STEP:
            continue
        z = zs.get(layer)
        if z is None:
            continue
        xyz = np.column_stack([pts - shift, np.full(len(pts), z - 0.05)])
        d = np.column_stack([t.query(xyz)[0] for t in trees])
        pairs = cKDTree(pts).query_pairs(0.4 * 1.02, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
        n, island = connected_components(graph, directed=False)
        owners = set()
        for k in range(n):
            dk = d[island == k]
            clearly = [
                bool((dk[:, b] < np.delete(dk, b, axis=1).min(axis=1) - 1.0).any()) for b in range(len(trees))
            ]
            if sum(clearly) > 1:
                joined_layers.append(layer)
            owners.update(b for b in range(len(trees)) if clearly[b])
        cut = [b for b, m in enumerate(meshes) if m.bounds[0][2] + 0.5 < z < m.bounds[1][2] - 0.5]
        if not set(cut) <= owners:
            missing.append(layer)
    print(
        f"001_LI sliced: {len(paths)} layers, joined in {len(joined_layers)}, "
        f"a body without island in {len(missing)}"
    )
    analysed = len([k for k in paths if not k % LAYER_STEP])
    assert len(paths) > 100 and analysed > 20
    assert not joined_layers, joined_layers[:20]
    assert len(missing) <= 0.02 * analysed, missing[:20]
