"""Landmark transform, robust ICP and automatic alignment on the synthetic cup."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.base.errors import Cancelled, ValidationError
from acetadesk.base.progress import Task
from acetadesk.validation.closest import SurfaceLocator
from acetadesk.validation.geometry import TriangleMesh, apply_matrix
from acetadesk.validation.registration import (
    check_landmarks,
    landmark_transform,
    principal_axes_candidates,
    register,
)

from .conftest import motion, motion_error

RNG = np.random.default_rng(7)
FIXED = RNG.uniform(-40, 40, size=(10, 3))


def test_landmark_transform_recovers_an_exact_motion():
    m = motion((1, 2, 3), 70.0, (5.0, -3.0, 12.0))
    fit = landmark_transform(apply_matrix(m, FIXED), FIXED)  # printed = m(planned)
    np.testing.assert_allclose(fit.matrix @ m, np.eye(4), atol=1e-9)
    assert fit.rms_mm < 1e-9 and fit.scale == 1.0


def test_landmark_rms_is_the_rms_of_the_residuals_under_noise():
    m = motion((0, 0, 1), 20.0, (1.0, 2.0, 3.0))
    moving = apply_matrix(m, FIXED) + RNG.normal(0, 0.5, FIXED.shape)
    fit = landmark_transform(moving, FIXED)
    res = np.linalg.norm(apply_matrix(fit.matrix, moving) - FIXED, axis=1)
    assert fit.rms_mm == pytest.approx(np.sqrt(np.mean(res**2)))
    assert 0.2 < fit.rms_mm < 0.8


def test_scaling_only_when_asked():
    m = motion((1, 0, 0), 10.0, (0.0, 0.0, 0.0))
    moving = apply_matrix(m, FIXED) * 1.05
    rigid = landmark_transform(moving, FIXED)
    similar = landmark_transform(moving, FIXED, allow_scaling=True)
    assert rigid.scale == 1.0
    np.testing.assert_allclose(np.linalg.det(rigid.matrix[:3, :3]), 1.0)
    assert similar.scale == pytest.approx(1 / 1.05)
    assert similar.rms_mm < 1e-9 < rigid.rms_mm


def test_a_mirror_is_never_returned():
    mirrored = FIXED * [-1, 1, 1]
    fit = landmark_transform(mirrored, FIXED)
    assert np.linalg.det(fit.matrix[:3, :3]) > 0


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (FIXED[:2], "at least 3"),
        (np.outer(np.arange(6), [1.0, 2.0, 0.5]), "one line"),
        (np.outer(np.arange(6), [1.0, 2.0, 0.5]) + RNG.normal(0, 0.05, (6, 3)), "one line"),
        (np.zeros((4, 3)) + RNG.normal(0, 0.01, (4, 3)), "within 1 mm"),
    ],
)
def test_degenerate_landmarks_are_refused(points, match):
    with pytest.raises(ValidationError, match=match):
        check_landmarks(points, "planned")
    with pytest.raises(ValidationError, match=match):
        landmark_transform(points, points)


def _locator(mesh: TriangleMesh) -> SurfaceLocator:
    return SurfaceLocator(mesh)


@pytest.mark.parametrize("noise_mm", [1.0, 3.0])  # 3 mm: about the paper's worst landmark RMS
def test_icp_refines_noisy_landmarks_despite_the_blob(truth, scanner_pose, noise_mm):
    scanned = truth.scanned(scanner_pose)
    rng = np.random.default_rng(int(noise_mm))
    idx = rng.choice(truth.planned.n_vertices, 10, replace=False)
    lm_plan = truth.planned.vertices[idx]
    lm_print = apply_matrix(scanner_pose, lm_plan) + rng.normal(0, noise_mm, (10, 3))
    centre = truth.planned.area_centroid()
    coarse = register(truth.planned, _locator(scanned), (lm_plan, lm_print), refine=False)
    fine = register(truth.planned, _locator(scanned), (lm_plan, lm_print))
    assert coarse.method == "landmarks" and fine.method == "landmarks+icp"
    assert coarse.rms_mm == coarse.landmark_rms_mm > 0.5
    rot_c, tr_c = motion_error(coarse.matrix, scanner_pose, centre)
    rot_f, tr_f = motion_error(fine.matrix, scanner_pose, centre)
    assert rot_f < 0.5 and tr_f < 0.3
    assert rot_f < rot_c and tr_f < tr_c
    assert fine.icp_converged and fine.icp_rms_mm < 0.2
    assert fine.landmark_rms_final_mm is not None


def test_icp_ignores_a_missing_part_of_the_print(truth, scanner_pose):
    # cut away everything beyond x > 8 mm of the printed shell (a broken-off part)
    v = truth.printed.vertices
    keep = (v[truth.printed.faces][:, :, 0] < 8.0).all(axis=1)
    partial = TriangleMesh(v, truth.printed.faces[keep]).transformed(scanner_pose)
    start = motion((0, 1, 0), 4.0, (1.5, -1.0, 0.5)) @ np.linalg.inv(scanner_pose)
    lm_plan = truth.planned.vertices[:: truth.planned.n_vertices // 6][:6]
    lm_print = apply_matrix(np.linalg.inv(start), lm_plan)
    res = register(truth.planned, _locator(partial), (lm_plan, lm_print))
    rot, tr = motion_error(res.matrix, scanner_pose, truth.planned.area_centroid())
    assert rot < 0.5 and tr < 0.3
    assert res.icp_inlier_fraction < 0.9  # the planned samples over the missing part were dropped


@pytest.mark.parametrize(
    "pose", [((0.3, -0.5, 0.8), 35.0), ((1.0, 1.0, 0.0), 150.0), ((0.0, 0.0, 1.0), 180.0)]
)
def test_automatic_alignment_finds_large_motions(truth, pose):
    m = motion(pose[0], pose[1], (30.0, -12.0, 55.0))
    res = register(truth.planned, _locator(truth.scanned(m)))
    rot, tr = motion_error(res.matrix, m, truth.planned.area_centroid())
    # A cup is nearly symmetric about its axis: from "no motion" the coarse ICP can reach the same
    # 180-degree answer as a principal-axes start (scores equal to 1e-6 mm), so either may win.
    assert res.method in {"principal-axes+icp", "identity+icp"}
    assert rot < 0.5 and tr < 0.3
    assert len(res.candidates) >= 5


def test_automatic_alignment_of_an_unmoved_print_says_so(truth):
    res = register(truth.planned, _locator(truth.printed))
    assert res.method in ("identity+icp", "principal-axes+icp")
    rot, tr = motion_error(res.matrix, np.eye(4), truth.planned.area_centroid())
    assert rot < 0.5 and tr < 0.3


def test_principal_axes_candidates_are_rotations():
    cands = principal_axes_candidates(FIXED, FIXED[:, ::-1])
    assert len(cands) >= 4
    for _, m in cands:
        np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.linalg.det(m[:3, :3]) == pytest.approx(1.0)


def test_auto_alignment_needs_refinement(truth):
    with pytest.raises(ValidationError, match="landmark files"):
        register(truth.planned, _locator(truth.printed), refine=False)


def test_registration_can_be_cancelled(truth):
    task = Task()
    task.cancel.cancel()
    with pytest.raises(Cancelled):
        register(truth.planned, _locator(truth.printed), task=task)
