"""Watch an Xvfb screen through its framebuffer file (``Xvfb -fbdir DIR``): wait for a window to paint,
wait for the picture to settle, save it as PNG. Needs only numpy and Pillow, no X client tools.

    python packaging/xvfb_screen.py DIR/Xvfb_screen0 --out shot.png [--timeout 60] [--settle 2]
        [--ready-file F] [--since-file G]

Touches ``--ready-file`` once it holds the empty screen, so the program can be started then; reads the
program's start time (``date +%s.%N``) from ``--since-file`` at the end. Prints one JSON line: seconds
from that start until the screen first changed (a window painted) and until it last changed before
settling for ``--settle`` seconds (the window with its content), and the PNG written.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time
from pathlib import Path

import numpy as np

_FIELDS = (
    "header_size",
    "file_version",
    "pixmap_format",
    "pixmap_depth",
    "width",
    "height",
    "xoffset",
    "byte_order",
    "bitmap_unit",
    "bitmap_bit_order",
    "bitmap_pad",
    "bits_per_pixel",
    "bytes_per_line",
    "visual_class",
    "red_mask",
    "green_mask",
    "blue_mask",
    "bits_per_rgb",
    "colormap_entries",
    "ncolors",
)


def read_xwd(path: Path) -> np.ndarray:
    """The screen as an (H, W, 3) uint8 RGB array, from an XWD file (ZPixmap, 24/32 bits per pixel)."""
    data = path.read_bytes()
    header = dict(zip(_FIELDS, struct.unpack(">20I", data[:80]), strict=True))
    if header["pixmap_format"] != 2 or header["bits_per_pixel"] not in (24, 32):
        raise ValueError(f"unsupported XWD layout: {header}")
    offset = header["header_size"] + 12 * header["ncolors"]
    h, w, bpl = header["height"], header["width"], header["bytes_per_line"]
    bpp = header["bits_per_pixel"] // 8
    rows = np.frombuffer(data, dtype=np.uint8, count=h * bpl, offset=offset).reshape(h, bpl)
    px = rows[:, : w * bpp].reshape(h, w, bpp)
    if header["byte_order"] == 0:  # LSBFirst: B, G, R, (X)
        return px[:, :, 2::-1][:, :, :3].copy()
    return px[:, :, 1:4].copy() if bpp == 4 else px[:, :, :3].copy()


def watch(
    fb: Path, timeout_s: float, settle_s: float, ready: Path | None = None, poll_s: float = 0.05
) -> dict:
    """Wait for the first change of the screen, then for `settle_s` without change (times: epoch s)."""
    start = time.monotonic()
    while not fb.exists():
        if time.monotonic() - start > timeout_s:
            raise TimeoutError(f"{fb} did not appear")
        time.sleep(poll_s)
    first = read_xwd(fb)
    if ready is not None:
        ready.touch()
    previous, first_change, last_change = first, None, None
    while time.monotonic() - start < timeout_s:
        time.sleep(poll_s)
        frame = read_xwd(fb)
        now = time.time()
        if not np.array_equal(frame, previous):
            first_change = first_change if first_change is not None else now
            last_change = now
            previous = frame
        elif last_change is not None and now - last_change >= settle_s:
            break
    return {
        "first_paint": first_change,
        "settled": last_change,
        "frame": previous,
        "blank": bool(np.array_equal(previous, first)),
    }


def main(argv: list[str] | None = None) -> int:
    """Command line; exit 1 when nothing was ever painted."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("framebuffer", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--settle", type=float, default=2.0)
    parser.add_argument("--ready-file", type=Path)
    parser.add_argument("--since-file", type=Path)
    args = parser.parse_args(argv)
    from PIL import Image

    result = watch(args.framebuffer, args.timeout, args.settle, args.ready_file)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(result.pop("frame")).save(args.out)
    since = float(args.since_file.read_text()) if args.since_file and args.since_file.is_file() else None
    out = {"blank": result["blank"], "png": str(args.out)}
    for key in ("first_paint", "settled"):
        value = result[key]
        out[f"{key}_s"] = round(value - since, 2) if value is not None and since else None
    print(json.dumps(out))
    result = out
    return 1 if result["blank"] else 0


if __name__ == "__main__":
    sys.exit(main())
