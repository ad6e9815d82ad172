"""The segmentation tools as one table: each has a name, a description and one `apply(labelmap, **params)`.

`Workspace.edit(name, **params)` looks a tool up here, fills in the parameters the user set before
(kept in the workspace and saved with the case) and those the workspace knows (the threshold
sliders, the crop box, the crosshair), applies it as one undo step and records it in the case.
A tool returns an `EditResult`: its figure (voxels changed, pieces removed...), the sentence the
status bar shows, and optional named extra parts (what a separation removed, say) for the caller.
Adding a tool is one entry in `TOOLS`; the segmentation functions stay in `acetadesk.segmentation`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from acetadesk.base.progress import Task
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.edit_result import EditResult


@dataclass(frozen=True)
class EditTool:
    """One segmentation tool: `apply(labelmap, **params)` changes the label map as one undo step."""

    name: str
    title: str  # what the case history and the status bar call it
    description: str  # one sentence for the user (tooltips, the docs)
    run: Callable[..., Any]  # run(labelmap, **params) -> a figure, or an EditResult
    message: Callable[[dict[str, Any], Any], str]
    parameters: Mapping[str, Any] = field(default_factory=dict)  # the user's settings and defaults
    context: Callable[[Any], dict[str, Any]] | None = None  # values read from the workspace
    summary: Callable[[dict[str, Any]], dict[str, Any]] | None = None  # what the case history keeps
    record: bool = True  # False: not a step of the case history (undo, redo)
    label: Callable[[dict[str, Any]], str] | None = None  # a title that depends on the parameters
    long: bool = False  # True: run(labelmap, task=..., **params) reports progress and honours cancel

    def title_for(self, params: dict[str, Any]) -> str:
        """The title of one use ("Erase" for the brush with paint=False)."""
        return self.label(params) if self.label is not None else self.title

    def apply(self, labelmap: LabelMap, task: Task | None = None, **params: Any) -> EditResult:
        """Apply the tool to `labelmap` with `params` (a long tool reports to `task`); what it did."""
        out = self.run(labelmap, task=task, **params) if self.long else self.run(labelmap, **params)
        if isinstance(out, EditResult):
            return out
        return EditResult(self.name, out, self.message(params, out))

    def history_entry(self, params: dict[str, Any]) -> dict[str, Any]:
        """The JSON-safe parameters the case history keeps of one use."""
        if self.summary is not None:
            return self.summary(params)
        return {k: _plain(v) for k, v in params.items()}


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return list(v)
    return v


def _threshold(labelmap: LabelMap, lower_hu: float, upper_hu: float) -> int:
    from acetadesk.segmentation.threshold import apply_threshold

    return apply_threshold(labelmap, float(lower_hu), float(upper_hu))


def _keep_island(labelmap: LabelMap, point_mm) -> int:
    from acetadesk.segmentation.islands import keep_island_at

    return keep_island_at(labelmap, np.asarray(point_mm, dtype=float))


def _remove_island(labelmap: LabelMap, point_mm) -> int:
    from acetadesk.segmentation.islands import remove_island_at

    return remove_island_at(labelmap, np.asarray(point_mm, dtype=float))


def _small_islands(labelmap: LabelMap, min_mm3: float) -> int:
    from acetadesk.segmentation.islands import remove_small_islands

    return remove_small_islands(labelmap, float(min_mm3))


def _largest(labelmap: LabelMap, count: int) -> int:
    from acetadesk.segmentation.islands import keep_largest_islands

    return keep_largest_islands(labelmap, int(count))


def _scissors(labelmap: LabelMap, polygon_mm, view_direction, erase_inside: bool, eye_mm=None) -> int:
    from acetadesk.segmentation.scissors import scissors_cut

    return scissors_cut(labelmap, polygon_mm, view_direction, bool(erase_inside), eye_mm)


def _brush(labelmap: LabelMap, centres_mm, paint: bool, radius_mm: float) -> int:
    from acetadesk.segmentation.brush import brush_stroke

    return brush_stroke(labelmap, centres_mm, float(radius_mm), bool(paint))


def _crop(labelmap: LabelMap, box_mm) -> int:
    from acetadesk.segmentation.crop import crop_to_box

    return crop_to_box(labelmap, tuple(float(v) for v in box_mm))  # type: ignore[arg-type]


def _side(labelmap: LabelMap, side: str, at_cursor: bool, cursor_mm) -> float:
    from acetadesk.segmentation.sides import keep_side

    return keep_side(labelmap, side, float(cursor_mm[0]) if at_cursor else None)


def _separate(labelmap: LabelMap, side: str, task: Task | None = None) -> EditResult:
    from acetadesk.workspace.separation import run_separate

    return run_separate(labelmap, side, task)


def _take_back(labelmap: LabelMap, part: str, separation) -> int:
    from acetadesk.workspace.separation import run_take_back

    return run_take_back(labelmap, part, separation)


def _undo(labelmap: LabelMap) -> str | None:
    return labelmap.undo()


def _redo(labelmap: LabelMap) -> str | None:
    return labelmap.redo()


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


TOOLS: dict[str, EditTool] = {
    t.name: t
    for t in (
        EditTool(
            "threshold",
            "Threshold",
            "Segment every voxel between the lower and upper HU (replaces the segmentation).",
            _threshold,
            lambda p, n: f"Threshold {p['lower_hu']:g}..{p['upper_hu']:g} HU: {n:,} voxels",
            context=lambda ws: {"lower_hu": ws.display.lower_hu, "upper_hu": ws.display.upper_hu},
        ),
        EditTool(
            "keep_island",
            "Keep island",
            "Keep only the connected piece under the click.",
            _keep_island,
            lambda p, n: f"Kept the piece under the click ({n:,} voxels)",
        ),
        EditTool(
            "remove_island",
            "Remove island",
            "Remove the connected piece under the click.",
            _remove_island,
            lambda p, n: f"Removed a piece of {n:,} voxels",
        ),
        EditTool(
            "small_islands",
            "Remove small islands",
            "Remove every piece smaller than the given volume.",
            _small_islands,
            lambda p, n: f"Removed {_plural(n, 'piece')} under {p['min_mm3']:g} mm³",
            parameters={"min_mm3": 1000.0},
        ),
        EditTool(
            "largest",
            "Keep largest islands",
            "Keep only the largest connected pieces.",
            _largest,
            lambda p, n: "Kept the largest piece" if n == 1 else f"Kept the {n} largest pieces",
            parameters={"count": 1},
        ),
        EditTool(
            "scissors",
            "Scissors",
            "Cut what the drawn outline encloses (or keep only that) through the whole volume.",
            _scissors,
            lambda p, n: f"Scissors removed {n:,} voxels",
            parameters={"erase_inside": True},
            summary=lambda p: {"corners": len(p["polygon_mm"]), "erase_inside": bool(p["erase_inside"])},
        ),
        EditTool(
            "brush",
            "Paint",
            "Paint (or erase) spheres of the brush radius along the stroke.",
            _brush,
            lambda p, n: f"{'Painted' if p['paint'] else 'Erased'} {n:,} voxels",
            parameters={"radius_mm": 3.0},
            summary=lambda p: {"radius_mm": float(p["radius_mm"]), "dabs": len(p["centres_mm"])},
            label=lambda p: "Paint" if p.get("paint", True) else "Erase",
        ),
        EditTool(
            "crop",
            "Crop",
            "Clear everything outside the crop box.",
            _crop,
            lambda p, n: f"Crop removed {n:,} voxels",
            context=lambda ws: {"box_mm": ws.crop_box},
        ),
        EditTool(
            "side",
            "Keep side",
            "Keep the patient's left or right half, at the midline or at the crosshair.",
            _side,
            lambda p, x0: f"Kept the patient's {p['side']} side of x = {x0:.1f} mm",
            parameters={"at_cursor": False},
            context=lambda ws: {"cursor_mm": ws.cursor_mm},
            summary=lambda p: {
                "side": p["side"],
                "plane_x_mm": float(p["cursor_mm"][0]) if p["at_cursor"] else None,
            },
            label=lambda p: f"Keep {p.get('side', '')} side",
        ),
        EditTool(
            "separate",
            "Separate hemipelvis",
            "Keep one hemipelvis with all its fragments; the femoral head, sacrum and other side go.",
            _separate,
            lambda p, n: f"Kept the {p['side']} hemipelvis ({n:,} voxels)",
            parameters={"side": None},  # None: not chosen yet (the workspace offers a preset)
            label=lambda p: f"Separate the {p.get('side') or ''} hemipelvis",
            long=True,
        ),
        EditTool(
            "take_back",
            "Take back",
            "Add a part the separation removed back to the segmentation.",
            _take_back,
            lambda p, n: f"Took back the {p['part']} ({n:,} voxels)",
            context=lambda ws: {"separation": ws.separation},
            summary=lambda p: {"part": p["part"]},
            label=lambda p: f"Take back the {p.get('part', '')}",
        ),
        EditTool("undo", "Undo", "Undo the last edit.", _undo, lambda p, d: f"Undid: {d}", record=False),
        EditTool(
            "redo", "Redo", "Redo the last undone edit.", _redo, lambda p, d: f"Redid: {d}", record=False
        ),
    )
}


def tool(name: str) -> EditTool:
    """The tool called `name` (a ValueError names the known ones otherwise)."""
    try:
        return TOOLS[name]
    except KeyError:
        raise ValueError(f"no segmentation tool {name!r}; known: {', '.join(TOOLS)}") from None


def default_parameters() -> dict[str, dict[str, Any]]:
    """Every tool's settings at their defaults (a new workspace starts with these)."""
    return {name: dict(t.parameters) for name, t in TOOLS.items() if t.parameters}


def tool_title(name: str) -> str:
    """A tool's title for a message about it (the name itself if there is no such tool)."""
    t = TOOLS.get(name)
    return t.title if t is not None else name
