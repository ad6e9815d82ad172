"""Time to retrieve a 300-image CT series (512 x 512, 16 bit, 150 MB) from a local Orthanc.

Starts Debian's Orthanc on loopback ports with its own storage (tests/pacs/peers.py), uploads a
series made from the phantom (resampled to 512 x 512 x 300; cached in out/bench_pacs), then times
`acetadesk.pacs.retrieve.retrieve_series` by C-GET and by C-MOVE into empty folders, and the load
of the retrieved series. Target: <= 15 s for the retrieve. Prints the machine's load too.
Run: .venv/bin/python bench/bench_pacs_retrieve.py [--images 300] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from acetadesk.pacs.nodes import PacsNode  # noqa: E402
from acetadesk.pacs.retrieve import retrieve_series  # noqa: E402
from tests.pacs.peers import Orthanc, free_port, orthanc_binary  # noqa: E402

TARGET_S = 15.0
SIZE = 512


def make_series(folder: Path, images: int) -> list[Path]:
    """The phantom resampled to SIZE x SIZE x `images`, written once as a DICOM series."""
    files = sorted(folder.glob("CT*.dcm"))
    if len(files) == images:
        return files
    import numpy as np
    from scipy import ndimage

    from acetadesk.imaging.dicom_write import write_dicom_series
    from acetadesk.imaging.volume import Volume
    from acetadesk.sample.phantom import PhantomSpec, make_phantom

    small = make_phantom(PhantomSpec(spacing=(1.5, 1.5, 1.5)))
    k, j, i = small.array.shape
    big = ndimage.zoom(small.array, (images / k, SIZE / j, SIZE / i), order=1).astype(np.int16)
    spacing = tuple(s * n / m for s, n, m in zip(small.spacing, (i, j, k), (SIZE, SIZE, images), strict=True))
    vol = Volume(big[:images], spacing, small.origin, small.direction)
    folder.mkdir(parents=True, exist_ok=True)
    return write_dicom_series(vol, folder, series_description="Bench CT 512", overwrite=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if orthanc_binary() is None:
        print("bench_pacs_retrieve: Orthanc is not installed (apt-get install orthanc)", file=sys.stderr)
        return 1
    files = make_series(ROOT / "out" / "bench_pacs" / f"series{args.images}", args.images)
    size_mb = sum(p.stat().st_size for p in files) / 1e6
    import pydicom

    series_uid = str(pydicom.dcmread(files[0], stop_before_pixels=True).SeriesInstanceUID)
    results: dict[str, float | int | str] = {"images": len(files), "megabytes": round(size_mb, 1)}
    with tempfile.TemporaryDirectory(prefix="bench-pacs-") as tmp:
        our_port = free_port()
        with Orthanc(Path(tmp) / "orthanc", {"ACETADESK": ("127.0.0.1", our_port)}) as orthanc:
            t0 = time.perf_counter()
            orthanc.upload(files)
            results["upload_s"] = round(time.perf_counter() - t0, 2)
            node = PacsNode("bench", orthanc.aet, "127.0.0.1", orthanc.dicom_port)
            for method in ("get", "move"):
                dest = Path(tmp) / f"retrieved-{method}"
                t0 = time.perf_counter()
                cpu0 = time.process_time()
                r = retrieve_series(
                    node,
                    "ACETADESK",
                    series_uid,
                    dest,
                    method=method,
                    our_port=our_port,
                    our_host="127.0.0.1",
                )
                took = time.perf_counter() - t0
                assert r.complete and r.received == len(files), r.summary()
                results[f"{method}_s"] = round(took, 2)
                results[f"{method}_cpu_s"] = round(time.process_time() - cpu0, 2)
                results[f"{method}_MB_per_s"] = round(size_mb / took, 1)
            from acetadesk.imaging.load import load_ct

            t0 = time.perf_counter()
            vol = load_ct(Path(tmp) / "retrieved-get")
            results["load_s"] = round(time.perf_counter() - t0, 2)
            results["shape"] = "x".join(map(str, vol.shape_ijk))
    results["load_average"] = " ".join(f"{v:.2f}" for v in os.getloadavg())
    results["target_s"] = TARGET_S
    if args.json:
        print(json.dumps(results))
    else:
        print(
            f"{results['images']} images ({results['megabytes']} MB) from a local Orthanc: "
            f"C-GET {results['get_s']} s ({results['get_MB_per_s']} MB/s, {results['get_cpu_s']} s CPU), "
            f"C-MOVE {results['move_s']} s ({results['move_MB_per_s']} MB/s); "
            f"loading it {results['load_s']} s "
            f"({results['shape']}); target <= {TARGET_S:g} s; upload {results['upload_s']} s; "
            f"load average {results['load_average']}"
        )
    worst = max(float(results["get_s"]), float(results["move_s"]))
    return 0 if worst <= TARGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
