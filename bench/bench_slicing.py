"""Slicing time of a shell with the paper's settings (CuraEngine through AcetaDesk's settings).

    .venv/bin/python bench/bench_slicing.py [SHELL.stl] [--orient asis|auto|paper] [--threads N]

``asis`` times one slice; ``auto`` what the app does by default (rank the poses, slice the best
two with CuraEngine, keep the winner's G-code).

Default model: out/demo/shell.stl if present, else out/bench_print/shell.stl (made by
bench_print_estimate.py), else a generated 0.8 mm open box shell.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acetadesk.base.progress import Task
from acetadesk.printing.slicing.profiles import get_profile
from acetadesk.printing.slicing.slicer import load_mesh, slice_model


def default_model(folder: Path) -> Path:
    """The demo shell, the bench shell, or a generated 0.8 mm shell."""
    for candidate in (Path("out/demo/shell.stl"), Path("out/bench_print/shell.stl")):
        if candidate.is_file():
            return candidate
    import manifold3d
    import trimesh

    outer = manifold3d.Manifold.cube((120, 90, 80), True)
    inner = manifold3d.Manifold.cube((118.4, 88.4, 80), True).translate((0, 0, 0.8))
    mesh = (outer - inner).to_mesh()
    path = folder / "generated_shell.stl"
    trimesh.Trimesh(mesh.vert_properties[:, :3], mesh.tri_verts).export(path)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", type=Path)
    parser.add_argument("--orient", default="asis", choices=("asis", "auto", "paper"))
    parser.add_argument("--top-k", type=int, default=2)
    parser.add_argument("--threads", type=int)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        model = args.model or default_model(Path(tmp))
        mesh = load_mesh(model)
        stages: dict[str, float] = {}
        t0 = time.monotonic()

        def progress(stage: str, fraction: float) -> None:
            stages.setdefault(stage, round(time.monotonic() - t0, 2))

        result = slice_model(
            mesh,
            Path(tmp) / "out.gcode",
            get_profile("ultimaker2_plus_paper"),
            orientation=args.orient,
            threads=args.threads,
            task=Task(progress=progress),
            model_name=model.name,
            top_k=args.top_k,
        )
        wall = time.monotonic() - t0
        print(
            json.dumps(
                {
                    "model": str(model),
                    "triangles": len(mesh.faces),
                    "wall_s": round(wall, 1),
                    "engine_s": round(result.engine_seconds, 1),
                    "print_time_h": round(result.print_time_s / 3600, 2),
                    "layers": result.layer_count,
                    "gcode_mb": round(result.gcode_path.stat().st_size / 1e6, 1),
                    "orientation": result.orientation,
                    "support_m": round((result.support_filament_mm or 0) / 1000, 2),
                    "poses_sliced": sum(1 for c in result.orientation_candidates if c.get("print_time_s"))
                    or 1,
                    "load_average_1min": round(os.getloadavg()[0], 1),
                    "stage_started_at_s": stages,
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
