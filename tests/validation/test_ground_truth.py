"""The issue's synthetic ground truth: a print with a known pose, print error and a leftover
support; validation must recover the pose (0.5 deg, 0.3 mm), the MAD (0.2 mm) and put the MAX on
the blob, from a surface scan and from a CT of the print."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from acetadesk.validation.geometry import TriangleMesh, apply_matrix
from acetadesk.validation.pipeline import PLA_PRINT_BAND, ValidationSettings, validate
from acetadesk.validation.synthetic import (
    AIR_HU,
    bone_phantom,
    icosphere,
    outer_point,
    printed_ct,
    union,
    voxel_occupancy,
)

from .conftest import BLOB_RADIUS_MM, Truth, motion_error, vtk_distances

CT_SPACING_MM = 0.4


def _check(result, truth, pose) -> None:
    rot, tr = motion_error(result.registration.matrix, pose, truth.planned.area_centroid())
    assert rot < 0.5, f"rotation off by {rot:.3f} deg"
    assert tr < 0.3, f"translation off by {tr:.3f} mm"
    true_mad = float(np.abs(truth.distances).mean())
    assert abs(result.statistics.mad_mm - true_mad) < 0.2
    worst = truth.planned.vertices[int(np.argmax(np.abs(result.distances_mm)))]
    assert np.linalg.norm(worst - truth.blob_centre) <= BLOB_RADIUS_MM + 0.5, "MAX not on the blob"
    assert result.statistics.n == truth.planned.n_vertices


@pytest.fixture(scope="module")
def ct(truth, scanner_pose):
    return printed_ct(truth.scanned(scanner_pose), spacing_mm=CT_SPACING_MM, seed=11)


def _marching_cubes(mask: np.ndarray, volume) -> TriangleMesh:
    """A plain marching-cubes stand-in for the project's extraction (axis-aligned grid only)."""
    k, j, i = mask.shape
    grid = pv.ImageData(dimensions=(i, j, k), spacing=volume.spacing, origin=volume.origin)
    grid.point_data["m"] = mask.astype(np.float32).ravel()
    return TriangleMesh.from_polydata(grid.contour([0.5], scalars="m"))


@pytest.mark.parametrize("with_landmarks", [True, False], ids=["landmarks", "automatic"])
def test_surface_scan(truth, scanner_pose, with_landmarks):
    landmarks = None
    if with_landmarks:
        rng = np.random.default_rng(5)
        idx = rng.choice(truth.planned.n_vertices, 10, replace=False)
        lm = truth.planned.vertices[idx]
        landmarks = (lm, apply_matrix(scanner_pose, lm) + rng.normal(0, 1.0, lm.shape))
    res = validate(truth.planned, truth.scanned(scanner_pose), landmarks=landmarks)
    assert res.registration.method == ("landmarks+icp" if with_landmarks else "principal-axes+icp")
    assert res.statistics.signed and res.printed_source == "mesh"
    _check(res, truth, scanner_pose)
    # the signed distances agree with the truth vertex by vertex, not only on average
    assert np.percentile(np.abs(res.distances_mm - truth.distances), 99) < 0.05


def test_phantom_ct_matches_the_pla_preset(truth, scanner_pose, ct):
    occ, _ = voxel_occupancy(truth.scanned(scanner_pose), CT_SPACING_MM)
    hu = ct.array
    solid, air = hu[occ == 1.0], hu[occ == 0.0]
    lo, hi = PLA_PRINT_BAND.lower_hu, PLA_PRINT_BAND.upper_hu
    assert solid.size > 1000
    assert np.mean((solid >= lo) & (solid <= hi)) > 0.999
    assert np.mean(air < lo) > 0.999 and abs(np.median(air) - AIR_HU) < 5


def test_ct_of_the_print_through_threshold_and_marching_cubes(truth, scanner_pose, ct):
    mask = (ct.array >= PLA_PRINT_BAND.lower_hu) & (ct.array <= PLA_PRINT_BAND.upper_hu)
    res = validate(truth.planned, _marching_cubes(mask, ct))
    _check(res, truth, scanner_pose)


def test_ct_path_without_refiltering(truth, scanner_pose, ct):
    res = validate(truth.planned, ct, settings=ValidationSettings(refilter_ct=False))
    assert res.printed_source == "ct" and res.filter_parameters is None
    _check(res, truth, scanner_pose)


@pytest.fixture(scope="module")
def filtered_truth():
    """The paper's chain: planned shell = filter(bone); print = shell + blob; its CT re-filtered."""
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter

    shell = TriangleMesh.from_polydata(
        SurfaceFilter(FilterParameters()).run(bone_phantom().to_polydata()).shell
    )
    p, n = outer_point(shell, [0.5, -0.6, -0.4])
    blob_centre = p + 1.5 * n
    printed = union(shell, icosphere(blob_centre, BLOB_RADIUS_MM))
    return Truth(shell.oriented_outward(), printed, blob_centre, vtk_distances(shell.vertices, printed))


@pytest.mark.slow
def test_ct_path_through_the_same_filter(filtered_truth, scanner_pose):
    ct = printed_ct(filtered_truth.scanned(scanner_pose), spacing_mm=CT_SPACING_MM, seed=3)
    res = validate(filtered_truth.planned, ct)
    assert res.printed_source == "ct" and res.filter_parameters["thickness_mm"] == 0.8
    assert res.registration.method in ("principal-axes+icp", "identity+icp")  # no landmarks
    _check(res, filtered_truth, scanner_pose)
