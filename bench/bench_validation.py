"""Time of registration and distance computation for an 80,000-vertex planned shell.

The paper's largest model had N = 82k vertices. The printed model here is the same shell, slightly
deformed, with a leftover-support blob, turned 35 degrees and shifted (a surface scan, so the time
is that of validation alone, not of the printed CT's filter). Target: under 5 s on the dev machine.
Run: .venv/bin/python bench/bench_validation.py [--json]
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from acetadesk.validation.closest import SurfaceLocator
from acetadesk.validation.distance import printed_distances
from acetadesk.validation.geometry import TriangleMesh, apply_matrix
from acetadesk.validation.pipeline import validate
from acetadesk.validation.registration import register
from acetadesk.validation.synthetic import (
    _vertex_normals,
    cup_shell,
    icosphere,
    outer_point,
    union,
)

TARGET_S = 5.0


def _pose() -> np.ndarray:
    k = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(35.0)
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx
    m[:3, 3] = (12.5, -7.3, 4.1)
    return m


def main() -> int:
    planned = cup_shell(radius_mm=45.0, rings=100, azimuths=400)
    x = planned.vertices
    delta = 0.12 * np.sin(x[:, 0] / 6.0) * np.cos(x[:, 1] / 8.0 + 0.3)
    printed = TriangleMesh(x + delta[:, None] * _vertex_normals(x, planned.faces), planned.faces)
    p, n = outer_point(planned, [0.6, -0.3, 0.5])
    printed = union(printed, icosphere(p + 1.5 * n, 4.0, subdivisions=4))
    pose = _pose()
    scanned = printed.transformed(pose)

    t0 = time.perf_counter()
    locator = SurfaceLocator(scanned)
    t_locator = time.perf_counter() - t0
    t0 = time.perf_counter()
    reg_auto = register(planned, locator)
    t_auto = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    lm = planned.vertices[rng.choice(planned.n_vertices, 10, replace=False)]
    pairs = (lm, apply_matrix(pose, lm) + rng.normal(0, 1.0, lm.shape))
    t0 = time.perf_counter()
    register(planned, locator, pairs)
    t_lm = time.perf_counter() - t0
    t0 = time.perf_counter()
    signed = scanned.is_closed()
    d = printed_distances(apply_matrix(np.linalg.inv(reg_auto.matrix), planned.vertices), locator, signed)
    t_dist = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = validate(planned, scanned)
    t_total = time.perf_counter() - t0

    err = reg_auto.matrix @ pose
    rot = float(np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1))))
    out = {
        "planned_vertices": planned.n_vertices,
        "printed_vertices": scanned.n_vertices,
        "locator_build_s": t_locator,
        "registration_automatic_s": t_auto,
        "registration_landmarks_icp_s": t_lm,
        "distances_s": t_dist,
        "validate_total_s": t_total,
        "validate_timings_s": res.timings_s,
        "rotation_error_deg": rot,
        "mad_mm": float(np.abs(d).mean()),
        "target_s": TARGET_S,
        "within_target": t_total < TARGET_S,
    }
    if "--json" in sys.argv:
        print(json.dumps(out))
    else:
        print(
            f"planned shell: {out['planned_vertices']} vertices; printed: "
            f"{out['printed_vertices']} vertices (surface scan with a support blob)"
        )
        print(f"locator (AABB) build            {t_locator:6.2f} s")
        print(f"registration, automatic         {t_auto:6.2f} s  (rotation error {rot:.3f} deg)")
        print(f"registration, landmarks + ICP   {t_lm:6.2f} s")
        print(f"distances for every vertex      {t_dist:6.2f} s  (signed: {signed})")
        print(
            f"validate() total, automatic     {t_total:6.2f} s  (target {TARGET_S:g} s: "
            f"{'met' if out['within_target'] else 'MISSED'})"
        )
    return 0 if out["within_target"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
