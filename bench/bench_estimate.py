"""Benchmark the window's estimate: click to the shell's estimate, its other poses, the comparison, the cache.

    .venv/bin/python bench/bench_estimate.py SHELL.stl SEGMENTATION.stl

Runs what the "Estimate" button runs, in the same order and the same way: the window writes both
models as STL (`PrintController._model_files`, on the UI thread), runs `tasks.print_tasks.estimate_case`
on the shell alone in a child process (`processes.run_in_process`: its best-ranked pose, on the
estimate copy, and its placement) and reads the placed mesh for the bed view: that is "click to
the shell's estimate on screen". Then what the background jobs run, each in its child process:
`tasks.print_tasks.refine_pose` (the shell's next poses, the first one not sliced again) and
`estimate_case` on the unfiltered segmentation. Prints the wall time of each, the CPU time of
the processes (children's user + sys: the engine, decimation, placement), the load average and
the triangles sliced. A last run of both shell phases shows what a re-estimate costs (the cache).
Issue 13's goal: the shell's estimate within 60 s of the click. Uses a fresh cache folder
(ACETADESK_ESTIMATE_CACHE in a temporary folder) so the first runs slice.
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _line(label: str, name: str, est: dict[str, Any], wall: float, cpu: float) -> str:
    from acetadesk.printing.slicing.estimate import format_duration
    from acetadesk.printing.slicing.estimate_copy import copy_note

    sliced = [c for c in est.get("orientation_candidates") or [] if c.get("print_time_s") is not None]
    note = copy_note(est.get("sliced_copy")) or f"{est.get('triangles')} triangles (the model itself)"
    return (
        f"{label}: {name} {format_duration(est['print_time_s'])} ({est['print_time_s']:.0f} s) print, "
        f"{len(sliced)} pose(s) known, chosen: {est['orientation']}; {wall:.1f} s wall, "
        f"{cpu:.1f} s CPU of the processes, load {os.getloadavg()[0]:.1f}; {note}"
    )


def timed(label: str, run: Callable[[], dict]) -> tuple[dict, float]:
    """Run one phase; print its line(s); return its result and wall time."""
    w, c = time.perf_counter(), _children_cpu()
    res = run()
    wall, cpu = time.perf_counter() - w, _children_cpu() - c
    if "estimate" in res:  # refine_pose
        print(_line(label, "shell", res["estimate"], wall, cpu), flush=True)
        print(f"{label}: the pose {'changed' if res['changed'] else 'stayed'}", flush=True)
    for name, est in res.get("estimates", {}).items():
        print(_line(label, name, est, wall, cpu), flush=True)
    for name, why in res.get("refusals", {}).items():
        print(f"{label}: {name} refused: {why}", flush=True)
    return res, wall


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__)
        return 2
    import pyvista as pv

    from acetadesk.base.processes import run_in_process
    from acetadesk.surface.mesh import read_mesh, write_mesh
    from acetadesk.tasks import print_tasks

    in_memory = {"shell": read_mesh(argv[1]), "segmentation": read_mesh(argv[2])}  # as in the window
    print(f"load average at the start: {' '.join(f'{v:.1f}' for v in os.getloadavg())}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["ACETADESK_ESTIMATE_CACHE"] = str(Path(tmp) / "cache")
        out = str(Path(tmp) / "out")
        files = {name: str(Path(tmp) / f"{name}.stl") for name in in_memory}

        def first() -> dict:
            for name, mesh in in_memory.items():  # the UI thread writes both before the job starts
                write_mesh(mesh, files[name])
            res = run_in_process(
                print_tasks.estimate_case,
                models={"shell": files["shell"]},
                profile_id=None,
                out_dir=out,
            )
            pv.read(res["placement"]["placed"])  # the bed view's mesh
            return res

        def refine(known: dict) -> Callable[[], dict]:
            return lambda: run_in_process(
                print_tasks.refine_pose,
                model=files["shell"],
                name="shell",
                profile_id=None,
                out_dir=out,
                known=known,
            )

        res, t_first = timed("click to the shell's estimate on screen", first)
        known = res["estimates"]["shell"]
        _, t_refine = timed("background 1: the shell's other poses", refine(known))
        _, t_compare = timed(
            "background 2: unfiltered comparison",
            lambda: run_in_process(
                print_tasks.estimate_case,
                models={"segmentation": files["segmentation"]},
                profile_id=None,
                out_dir=out,
                place=False,
            ),
        )
        print(
            f"click to the shell's estimate {t_first:.1f} s; other poses {t_refine:.1f} s more; "
            f"comparison {t_compare:.1f} s more; everything {t_first + t_refine + t_compare:.1f} s",
            flush=True,
        )
        res, _ = timed("re-estimate of the shell (cached)", first)
        timed("re-estimate, other poses (cached)", refine(res["estimates"]["shell"]))
    print(f"load average at the end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
