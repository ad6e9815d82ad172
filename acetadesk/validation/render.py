"""Headless pictures for the report: the planned shell coloured by distance, and a histogram.

Matplotlib's Agg canvas is used directly (no pyplot, no backend switch, no display), so this works
on a server and inside the desktop app alike. The shell is drawn as projected, shaded triangles,
far ones first (painter's algorithm), back faces culled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from acetadesk.validation.geometry import TriangleMesh

# name: (viewing direction, screen up) in LPS (+x left, +y posterior, +z superior)
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "from anterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "from the right": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "from the left": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
}


def colour_limits(distances: np.ndarray, tolerance_mm: float, signed: bool) -> tuple[float, float]:
    """Colour range: at least twice the tolerance, else the 99th percentile; symmetric if signed."""
    top = max(2.0 * tolerance_mm, float(np.percentile(np.abs(distances), 99)))
    return (-top, top) if signed else (0.0, top)


def _draw_view(
    ax,
    mesh: TriangleMesh,
    face_values: np.ndarray,
    norm: Normalize,
    cmap,
    forward: np.ndarray,
    up: np.ndarray,
) -> None:
    right = np.cross(forward, up)
    tri = mesh.vertices[mesh.faces]
    normals = mesh.face_normals()
    facing = normals @ forward
    keep = facing < 0  # towards the viewer
    depth = tri[keep].mean(axis=1) @ forward
    order = np.argsort(depth)[::-1]
    t = tri[keep][order]
    uv = np.stack([t @ right, t @ up], axis=-1)
    rgba = cmap(norm(face_values[keep][order]))
    shade = 0.35 + 0.65 * np.abs(facing[keep][order])
    rgba[:, :3] *= shade[:, None]
    ax.add_collection(PolyCollection(list(uv), facecolors=rgba, edgecolors="none", antialiased=False))
    allv = mesh.vertices
    u, v = allv @ right, allv @ up
    pad = 0.03 * max(np.ptp(u), np.ptp(v))
    ax.set_xlim(u.min() - pad, u.max() + pad)
    ax.set_ylim(v.min() - pad, v.max() + pad)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def distance_views_png(
    mesh: TriangleMesh,
    distances: np.ndarray,
    path: str | Path,
    tolerance_mm: float,
    signed: bool,
    title: str = "",
) -> Path:
    """Three views of the planned shell coloured by distance, with a colour bar, as a PNG."""
    lo, hi = colour_limits(distances, tolerance_mm, signed)
    norm = Normalize(lo, hi)
    cmap = colormaps["RdBu_r" if signed else "viridis"]
    face_values = distances[mesh.faces].mean(axis=1)
    fig = Figure(figsize=(13, 4.8), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(VIEWS))
    for ax, (name, (fwd, up)) in zip(axes, VIEWS.items(), strict=True):
        _draw_view(ax, mesh, face_values, norm, cmap, np.array(fwd), np.array(up))
        ax.set_title(name)
    label = (
        "signed distance to the printed surface (mm)\n< 0: print beyond the plan, > 0: print inside the plan"
        if signed
        else "distance to the printed surface (mm)"
    )
    bar = fig.colorbar(ScalarMappable(norm, cmap), ax=list(axes), shrink=0.85, pad=0.02)
    bar.set_label(label)
    for t in (-tolerance_mm, tolerance_mm) if signed else (tolerance_mm,):
        bar.ax.axhline(t, color="k", lw=1.0, ls="--")
    if title:
        fig.suptitle(title)
    path = Path(path)
    fig.savefig(path)
    return path


def histogram_png(distances: np.ndarray, path: str | Path, tolerance_mm: float, signed: bool) -> Path:
    """Histogram of the per-vertex distances with the tolerance marked, as a PNG."""
    fig = Figure(figsize=(7, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    lo, hi = colour_limits(distances, tolerance_mm, signed)
    values = np.clip(distances, lo, hi)
    ax.hist(values, bins=80, range=(lo, hi), color="#4a7ab5")
    for t in (-tolerance_mm, tolerance_mm) if signed else (tolerance_mm,):
        ax.axvline(t, color="#c0392b", ls="--", lw=1.2)
    ax.set_xlabel("signed distance (mm)" if signed else "distance (mm)")
    ax.set_ylabel("planned vertices")
    ax.set_title(f"{len(distances)} vertices (beyond {hi:.2f} mm: in the outer bins)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    return path
