"""Benchmark the filter's work on big, complex segmentations: voxelisation and the cost check.

    .venv/bin/python bench/bench_scale.py            # whole pelvis + femurs, dense ribcage
    .venv/bin/python bench/bench_scale.py ribcage    # one case (pelvis | ribcage)

For each case: the segmented mesh (faces, extent), the time and peak memory of one voxelisation
(`surface.remesh.voxelize`) at 1 mm and at 0.5 mm, then what the filter does with it: its cost
estimate and either the refusal (before any work) or the run's time. Issue 13's bound: any
segmentation of a CT up to 512 x 512 x 600 finishes in <= 2 min or is refused before the work.
Each case runs in its own process so that peaks do not mix; times are wall and CPU (user + sys
of all threads), with the machine's load average beside them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PELVIS = HERE.parent.parent / "shared" / "data" / "pelvic-fracture-001" / "001_pelvis_bone_only.nii.gz"


def ribcage():
    """A dense synthetic chest: 24 curved ribs (5 mm thick tubes), a spine column and sternum."""
    import numpy as np
    import pyvista as pv

    parts = []
    for side in (-1.0, 1.0):
        for k in range(12):
            z = -130.0 + 22.0 * k
            t = np.linspace(0.15, 0.95, 60) * np.pi
            a, b = 150.0 - 4.0 * abs(k - 6), 100.0 - 3.0 * abs(k - 6)
            pts = np.c_[side * a * np.sin(t), -b * np.cos(t) + 20.0, z + 6.0 * np.sin(2 * t)]
            parts.append(pv.Spline(pts, 120).tube(radius=2.5, n_sides=12, capping=True))
    parts.extend(  # vertebral bodies, apart from each other like discs leave them
        pv.Cylinder(center=(0, 95.0, -150.0 + 17.0 * k), direction=(0, 0, 1), radius=18, height=13)
        for k in range(17)
    )
    parts.append(pv.Box(bounds=(-12, 12, -90, -80, -60, 80)))
    mesh = pv.merge([p.triangulate() for p in parts]).clean()
    return mesh.triangulate()


def pelvis_with_femurs():
    """The real whole pelvis (bone only, 250 HU) with two synthetic femurs below the acetabula."""
    import numpy as np
    import pyvista as pv

    from acetadesk.imaging.files import read_volume_file
    from acetadesk.segmentation.threshold import threshold_mask
    from acetadesk.surface.mesh import extract_surface

    volume = read_volume_file(PELVIS)
    pelvis = extract_surface(threshold_mask(volume, 250.0, None), volume)
    b = np.asarray(pelvis.bounds).reshape(3, 2)
    centre = b.mean(axis=1)
    femurs = []
    for side in (-1.0, 1.0):
        top = np.array([centre[0] + side * 0.33 * (b[0, 1] - b[0, 0]), centre[1], b[2, 0] - 8.0])
        femurs.append(pv.Sphere(radius=24, center=top, theta_resolution=40, phi_resolution=40))
        shaft = pv.Cylinder(
            center=top - [0, 0, 110], direction=(0, 0, 1), radius=14, height=170, resolution=60
        )
        femurs.append(shaft.triangulate().subdivide(3, "linear"))
    return pv.merge([pelvis, *[f.triangulate() for f in femurs]]).triangulate()


def _cpu() -> float:
    return time.process_time()


def run_case(name: str) -> dict:
    """Measure one case in this process."""
    import numpy as np

    from acetadesk.base.errors import FilterError
    from acetadesk.surface.budget import filter_cost
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter, peak_memory_mb
    from acetadesk.surface.remesh import voxelize

    mesh = pelvis_with_femurs() if name == "pelvis" else ribcage()
    out: dict = {"case": name, "faces": int(mesh.n_cells)}
    b = np.asarray(mesh.bounds).reshape(3, 2)
    out["size_mm"] = [round(float(v), 1) for v in b[:, 1] - b[:, 0]]
    for h in (1.0, 0.5):
        w, c = time.perf_counter(), _cpu()
        mask, _ = voxelize(mesh, h)
        out[f"voxelize_{h}mm"] = {
            "wall_s": round(time.perf_counter() - w, 2),
            "cpu_s": round(_cpu() - c, 2),
            "voxels_M": round(mask.size / 1e6, 1),
            "inside_M": round(int(mask.sum()) / 1e6, 2),
            "peak_mb": round(peak_memory_mb()),
        }
        del mask
    for resolution in (0.5, 1.0):  # the default, and `--resolution 1.0` as a user tried the chest CT
        p = FilterParameters(resolution_mm=resolution, gap_mm=max(1.0, resolution))
        cost = filter_cost(np.asarray(mesh.bounds), mesh.n_cells, p, float(mesh.area))
        run = {"estimate_s": round(cost.seconds, 1), "estimate_mb": round(cost.memory_mb)}
        w, c = time.perf_counter(), _cpu()
        try:
            r = SurfaceFilter(p, keep_intermediates=False).run(mesh)
            run["outcome"] = f"finished, printable={r.checks.printable}"
        except FilterError as exc:
            run["outcome"] = f"stopped: {exc}"  # the cost check (before any stage) or a later check
        run["wall_s"] = round(time.perf_counter() - w, 2)
        run["cpu_s"] = round(_cpu() - c, 2)
        out[f"filter_{resolution}mm"] = run
    out["peak_mb"] = round(peak_memory_mb())
    out["load_avg"] = [round(v, 1) for v in os.getloadavg()]
    return out


def main(argv: list[str]) -> int:
    if len(argv) > 2 and argv[1] == "--one":
        print(json.dumps(run_case(argv[2])))
        return 0
    for name in argv[1:] or ["pelvis", "ribcage"]:
        if name == "pelvis" and not PELVIS.is_file():
            print(f"{name}: skipped ({PELVIS} absent)")
            continue
        proc = subprocess.run([sys.executable, __file__, "--one", name], capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"{name}: FAILED\n{proc.stderr[-2000:]}")
            continue
        m = json.loads(proc.stdout.strip().splitlines()[-1])
        vox = "; ".join(
            f"voxelize at {h} mm {v['wall_s']} s wall / {v['cpu_s']} s CPU "
            f"({v['voxels_M']} M voxels, peak {v['peak_mb']} MB)"
            for h, v in ((h, m[f"voxelize_{h}mm"]) for h in ("1.0", "0.5"))
        )
        print(f"{name}: {m['faces']:,} faces, {m['size_mm']} mm; {vox}")
        for res in ("0.5", "1.0"):
            f = m[f"filter_{res}mm"]
            print(
                f"   filter at {res} mm: estimated {f['estimate_s']} s, {f['estimate_mb']} MB; "
                f"{f['outcome']} after {f['wall_s']} s wall / {f['cpu_s']} s CPU"
            )
        print(f"   peak {m['peak_mb']} MB; load {m['load_avg']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
