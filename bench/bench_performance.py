"""Issue 13's figures in one run: the filter's stages, big segmentations, peak memory, estimates.

    .venv/bin/python bench/bench_performance.py [--no-estimate]

Runs, one after the other (each in its own processes): `bench_filter.py` (001_RI at 250 HU, the
phantom, the phantom on a 512 x 512 x 600 CT: stage times in wall and CPU time, peak memory),
`bench_scale.py` (a whole pelvis with femurs and a dense ribcage: voxelisation at 1 and 0.5 mm and
what the filter does with them) and `bench_estimate.py` on 001_RI's shell (click to the shell's
estimate, the unfiltered comparison, a cached re-estimate). Long: about half an hour on a quiet
machine, most of it CuraEngine slicing the unfiltered hemipelvis.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _shell_and_segmentation(folder: Path) -> tuple[Path, Path] | None:
    """001_RI's segmented model and shell, made once with the headless pipeline."""
    from bench_filter import REAL

    if not REAL.is_file():
        return None
    code = (
        "import sys; from acetadesk.imaging.files import read_volume_file;"
        "from acetadesk.tasks.headless import SegmentationOptions, run_pipeline;"
        "from acetadesk.surface.pipeline import FilterParameters;"
        "from acetadesk.surface.mesh import write_mesh;"
        f"o = run_pipeline(read_volume_file({str(REAL)!r}), SegmentationOptions(lower_hu=250.0), "
        "FilterParameters());"
        f"write_mesh(o.result.shell, {str(folder / 'shell.stl')!r});"
        f"write_mesh(o.segmented, {str(folder / 'segmentation.stl')!r})"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    return folder / "shell.stl", folder / "segmentation.stl"


def main(argv: list[str]) -> int:
    print("== the filter (bench_filter.py)", flush=True)
    subprocess.run([sys.executable, str(HERE / "bench_filter.py")], check=False)
    print("== big segmentations (bench_scale.py)", flush=True)
    subprocess.run([sys.executable, str(HERE / "bench_scale.py")], check=False)
    if "--no-estimate" in argv:
        return 0
    print("== estimates (bench_estimate.py)", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        models = _shell_and_segmentation(Path(tmp))
        if models is None:
            print("estimates: skipped (001_RI absent)")
            return 0
        subprocess.run([sys.executable, str(HERE / "bench_estimate.py"), *map(str, models)], check=False)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    raise SystemExit(main(sys.argv))
