"""Print time of the filtered shell against the unfiltered segmentation of a real hemipelvis.

    .venv/bin/python bench/bench_print_estimate.py [--ct ../shared/data/pelvic-fracture-001/001_RI.nii.gz]
        [--lower-hu 250] [--out out/bench_print] [--support everywhere,buildplate] [--orient auto,asis]

CT at 250 HU -> segmented model M (unfiltered) -> SurfaceFilter -> shell; both sliced with the
paper's settings (Ultimaker 2+, layer 0.2 mm, infill 100%, 60/150 mm/s, support lines 5% at 70
degrees). The paper: shell 8:40 h, unfiltered 25:26 h (65% less); the shell must take at most 35%
of the unfiltered time. Placement and where support may stand are varied and all figures printed.
The meshes are cached in ``--out`` so that a rerun only slices.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acetadesk.paths import shared_data_dir
from acetadesk.printing.estimate import estimate_model, format_duration
from acetadesk.printing.profiles import get_profile

SHELL_LIMIT = 0.35


def build_meshes(ct: Path, lower_hu: float, out: Path) -> tuple[Path, Path, dict]:
    """The unfiltered segmented model and the filtered shell as STL files (cached)."""
    segmented_path, shell_path = out / "segmented.stl", out / "shell.stl"
    info: dict = {}
    if segmented_path.is_file() and shell_path.is_file():
        return segmented_path, shell_path, {"cached": True}
    from acetadesk.imaging.files import read_volume_file
    from acetadesk.segmentation.threshold import threshold_mask
    from acetadesk.surface.mesh import extract_surface
    from acetadesk.surface.pipeline import FilterParameters, SurfaceFilter

    t0 = time.monotonic()
    volume = read_volume_file(ct, hu=True)
    mask = threshold_mask(volume, lower_hu)
    segmented = extract_surface(mask, volume)
    info["segmentation_s"] = round(time.monotonic() - t0, 1)
    t0 = time.monotonic()
    result = SurfaceFilter(FilterParameters()).run(segmented)
    info["filter_s"] = round(time.monotonic() - t0, 1)
    out.mkdir(parents=True, exist_ok=True)
    segmented.save(segmented_path)
    result.shell.save(shell_path)
    return segmented_path, shell_path, info


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ct", type=Path,
                        default=shared_data_dir() / "pelvic-fracture-001" / "001_RI.nii.gz")
    parser.add_argument("--lower-hu", type=float, default=250.0)
    parser.add_argument("--out", type=Path, default=Path("out/bench_print"))
    parser.add_argument("--support", default="everywhere,buildplate")
    parser.add_argument("--orient", default="auto,asis")
    parser.add_argument("--top-k", type=int, default=2, help="orientations sliced per model in auto")
    args = parser.parse_args()
    segmented, shell, info = build_meshes(args.ct, args.lower_hu, args.out)
    print("meshes:", json.dumps(info), flush=True)
    profile = get_profile("ultimaker2_plus_paper")
    rows = []
    for orient in args.orient.split(","):
        for support in args.support.split(","):
            pair = {}
            for name, path in (("unfiltered", segmented), ("shell", shell)):
                t0 = time.monotonic()
                est = estimate_model(path, profile, {"support_type": support}, orientation=orient,
                                     top_k=args.top_k, model_name=name)
                pair[name] = est
                row = {"model": name, "orient": orient, "support_type": support,
                       "print_time_h": round(est.print_time_s / 3600, 2),
                       "print_time": format_duration(est.print_time_s),
                       "filament_g": round(est.filament_g, 1), "cost_eur": round(est.cost, 2),
                       "support_m": round((est.support_filament_mm or 0) / 1000, 2),
                       "orientation": est.orientation, "size_mm": [round(v, 1) for v in est.size_mm],
                       "bench_s": round(time.monotonic() - t0, 1)}
                rows.append(row)
                print(json.dumps(row), flush=True)
            ratio = pair["shell"].print_time_s / pair["unfiltered"].print_time_s
            verdict = "PASS" if ratio <= SHELL_LIMIT else "FAIL"
            print(f"{orient}/{support}: shell {format_duration(pair['shell'].print_time_s)} vs unfiltered "
                  f"{format_duration(pair['unfiltered'].print_time_s)}: {ratio:.0%} of the time "
                  f"({(1 - ratio):.0%} less) [{verdict}, limit {SHELL_LIMIT:.0%}]", flush=True)
    (args.out / "estimates.json").write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
