"""validate() on the cases a user meets besides the ground truth: open scans, scaled prints,
progress reporting."""

from __future__ import annotations

import numpy as np
import pytest

from acetadesk.base.progress import Task
from acetadesk.validation.geometry import TriangleMesh, apply_matrix
from acetadesk.validation.pipeline import ValidationSettings, validate

from .conftest import motion


def test_an_open_scan_gives_unsigned_distances(truth, scanner_pose):
    # a scan that missed the lowest part of the rim: the mesh is open, no inside/outside exists
    v, f = truth.printed.vertices, truth.printed.faces
    low = v[f].mean(axis=1)[:, 2] < v[:, 2].min() + 1.5
    open_scan = TriangleMesh(v, f[~low]).transformed(scanner_pose)
    assert not open_scan.is_closed()
    res = validate(truth.planned, open_scan)
    assert not res.statistics.signed and res.statistics.mean_signed_mm is None
    assert (res.distances_mm >= 0).all()
    assert res.statistics.mad_mm < float(np.abs(truth.distances).mean()) + 0.2


def test_scaling_is_used_only_when_asked(truth):
    # a print that came out 2% large (e.g. a wrong slicer scale)
    c = truth.planned.area_centroid()
    grow = np.eye(4)
    grow[:3, :3] *= 1.02
    grow[:3, 3] = c - 1.02 * c
    pose = motion((0, 0, 1), 20.0, (5.0, 0.0, 0.0)) @ grow
    lm = truth.planned.vertices[:: truth.planned.n_vertices // 10][:10]
    pairs = (lm, apply_matrix(pose, lm))
    scan = truth.printed.transformed(pose)
    rigid = validate(truth.planned, scan, landmarks=pairs, settings=ValidationSettings(refine=False))
    scaled = validate(
        truth.planned, scan, landmarks=pairs, settings=ValidationSettings(refine=False, allow_scaling=True)
    )
    assert rigid.registration.scale == 1.0
    assert scaled.registration.scale == pytest.approx(1 / 1.02, rel=1e-6)
    assert scaled.statistics.mad_mm == pytest.approx(float(np.abs(truth.distances).mean()), abs=0.01)
    assert rigid.statistics.mad_mm > scaled.statistics.mad_mm + 0.1


def test_progress_is_reported_in_stages(truth, scanner_pose):
    seen: list[str] = []
    task = Task(progress=lambda stage, f: seen.append(stage))
    validate(truth.planned, truth.scanned(scanner_pose), task=task)
    stages = list(dict.fromkeys(seen))
    assert stages == ["Aligning automatically", "Refining the registration", "Measuring distances"]
