"""Separate pieces in a sliced job: per layer, the islands of plastic CuraEngine's paths lay down.

Two extrusion paths closer than a line width fuse into one island; a model of fragments printed in
place must come off the bed as separate pieces, so every layer must hold one island per body
(at least). Skirt, brim and support lines are left out (they are meant to touch).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

SKIPPED_TYPES = ("SKIRT", "SUPPORT", "SUPPORT-INTERFACE", "PRIME-TOWER")
STEP_MM = 0.05
_WORD = re.compile(r"([XYZE])(-?[\d.]+)")


def layer_paths(gcode: str | os.PathLike[str]) -> dict[int, np.ndarray]:
    """Points (x, y mm, every STEP_MM along each extrusion move) of the model's plastic per layer."""
    x = y = e = 0.0
    layer: int | None = None
    kind = None
    pieces: dict[int, list[np.ndarray]] = {}
    with open(Path(gcode), encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith(";LAYER:"):
                layer = int(line[7:].strip())
                pieces.setdefault(layer, [])
                continue
            if line.startswith(";TYPE:"):
                kind = line[6:].strip()
                continue
            if line.startswith("G92"):  # an extruder reset: E counts from the new value
                e = float(dict(_WORD.findall(line)).get("E", e))
                continue
            if not line.startswith(("G0 ", "G1 ")):
                continue
            words = {k: float(v) for k, v in _WORD.findall(line.split(";", 1)[0])}
            nx, ny, ne = words.get("X", x), words.get("Y", y), words.get("E", e)
            if line.startswith("G1") and ne > e and layer is not None and kind not in SKIPPED_TYPES:
                n = max(2, int(np.hypot(nx - x, ny - y) / STEP_MM) + 1)
                pieces[layer].append(np.stack([np.linspace(x, nx, n), np.linspace(y, ny, n)], axis=1))
            x, y, e = nx, ny, ne
    return {k: np.concatenate(v) for k, v in pieces.items() if v}


def layer_islands(gcode: str | os.PathLike[str], line_width_mm: float = 0.4) -> dict[int, int]:
    """Number of separate islands of plastic in every layer: paths closer than a line width join."""
    out = {}
    for layer, pts in layer_paths(gcode).items():
        tree = cKDTree(pts)
        pairs = tree.query_pairs(line_width_mm * 1.02, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
        out[layer] = int(connected_components(graph, directed=False)[0])
    return out
