"""What a segmentation tool is: one declaration holding its button, gesture, shortcut and settings.

Slicer's Segment Editor has one file per effect; so do we (`acetadesk/workspace/tools/*.py`, each
defining `TOOL`). A tool says how the user invokes it (`gesture`: a button, a click on the bone, a
stroke, a closed outline, a rectangle), its button text, tooltip and shortcut, its settings (kept
per case in `Workspace.tool_parameters`, with the label and range a generic widget needs), what it
reads from the workspace (`context`, `prepare`), and `run(labelmap, **params)`, which changes the
label map as one undo step. The window has one handler per gesture kind and builds buttons and
setting widgets from these declarations, so a new tool is one file here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from acetadesk.base.progress import Task
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.edit_result import EditResult

Workspace = Any
"""`acetadesk.workspace.state.Workspace` (it imports the tools, so a tool names it only here)."""


class Gesture(StrEnum):
    """How the user applies a tool."""

    BUTTON = "button"  # its button applies it with its settings
    CLICK = "click"  # a click on a slice (or on the bone in 3D) gives `point_mm`
    STROKE = "stroke"  # a drag on a slice gives the dabs `centres_mm`
    OUTLINE = "outline"  # a closed outline on a slice (or in 3D) gives `polygon_mm`, `view_direction`
    RECTANGLE = "rectangle"  # a rectangle on a slice gives its two corners


@dataclass(frozen=True)
class Setting:
    """One setting of a tool: its default, and what a generic widget needs to show it."""

    default: Any
    label: str
    minimum: float | None = None
    maximum: float | None = None
    suffix: str = ""
    tip: str = ""
    decimals: int = 1


@dataclass(frozen=True)
class GestureInput:
    """What a gesture gave, in patient mm (LPS): the views make it, the tool turns it into parameters."""

    points_mm: Sequence[Sequence[float]]  # click: one point; stroke: the dabs; outline: its corners
    view_direction: Sequence[float] | None = None  # the view's line of sight (into the screen)
    eye_mm: Sequence[float] | None = None  # an outline drawn in a perspective 3D view: the camera
    normal_axis: int | None = None  # a rectangle: the patient axis normal to the slice


def click_params(g: GestureInput) -> dict[str, Any]:
    """A click: the point under it."""
    return {"point_mm": np.asarray(g.points_mm[0], dtype=float)}


def stroke_params(g: GestureInput) -> dict[str, Any]:
    """A stroke: its dabs."""
    return {"centres_mm": [tuple(float(v) for v in p) for p in g.points_mm]}


def outline_params(g: GestureInput) -> dict[str, Any]:
    """A closed outline: its corners and the direction it is swept along."""
    return {
        "polygon_mm": [tuple(float(v) for v in p) for p in g.points_mm],
        "view_direction": tuple(float(v) for v in (g.view_direction or (0.0, 0.0, 1.0))),
        "eye_mm": None if g.eye_mm is None else tuple(float(v) for v in g.eye_mm),
    }


GESTURE_PARAMS: dict[Gesture, Callable[[GestureInput], dict[str, Any]]] = {
    Gesture.CLICK: click_params,
    Gesture.STROKE: stroke_params,
    Gesture.OUTLINE: outline_params,
}
"""The parameters each gesture kind gives a tool (a rectangle has no default: its tool says)."""


@dataclass(frozen=True)
class Tool:
    """One segmentation tool (one file in this package declares one, as `TOOL`)."""

    name: str  # the one name: the tool table's key, the mouse tool, the button's object name
    title: str  # what the case history and the status bar call it
    description: str  # one sentence for the user (tooltips, the docs)
    run: Callable[..., Any]  # run(labelmap, **params) -> a figure, or an EditResult
    message: Callable[[dict[str, Any], Any], str]
    gesture: Gesture = Gesture.BUTTON
    button: str | None = None  # the button's text (None: the tool has no button of its own)
    shortcut: str | None = None  # a key that picks the tool (mouse tools) or applies it (buttons)
    settings: Mapping[str, Setting] = field(default_factory=dict)
    settings_key: str | None = None  # tools that share settings name the same key (paint, erase)
    group: str = "More tools"  # the Segment step's box the button goes in
    in_3d: bool = False  # a click tool that also picks on the bone in the 3D view
    removes: bool = False  # takes voxels out (the views draw its feedback in red)
    context: Callable[[Workspace], dict[str, Any]] | None = None  # values read from the workspace
    prepare: Callable[[Workspace, dict[str, Any]], dict[str, Any]] | None = None  # resolve, check
    on_gesture: Callable[[Workspace, GestureInput], dict[str, Any] | None] | None = None
    summary: Callable[[dict[str, Any]], dict[str, Any]] | None = None  # what the case history keeps
    label: Callable[[dict[str, Any]], str] | None = None  # a title that depends on the parameters
    long: bool = False  # True: run(labelmap, task=..., **params) reports progress and honours cancel
    record: bool = True  # False: not a step of the case history

    @property
    def key(self) -> str:
        """Where the tool's settings live in `Workspace.tool_parameters`."""
        return self.settings_key or self.name

    @property
    def parameters(self) -> dict[str, Any]:
        """The settings' defaults."""
        return {k: s.default for k, s in self.settings.items()}

    @property
    def tooltip(self) -> str:
        """The button's tooltip: the description and the shortcut."""
        return self.description + (f" ({self.shortcut})" if self.shortcut else "")

    def title_for(self, params: dict[str, Any]) -> str:
        """The title of one use ("Separate the left hemipelvis")."""
        return self.label(params) if self.label is not None else self.title

    def gesture_params(self, ws: Workspace, g: GestureInput) -> dict[str, Any] | None:
        """The parameters a gesture gives this tool, or None when the gesture changed the workspace only."""
        if self.on_gesture is not None:
            return self.on_gesture(ws, g)
        make = GESTURE_PARAMS.get(self.gesture)
        if make is None:
            raise ValueError(f"the tool {self.name!r} is not applied by a {self.gesture} gesture")
        return make(g)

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


def plural(n: int, word: str) -> str:
    """'1 piece', '3 pieces'."""
    return f"{n} {word}{'' if n == 1 else 's'}"
