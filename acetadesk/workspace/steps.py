"""The workflow's steps and what may be done now, without Qt: the window only shows these answers.

`step_gate(ws, key)` says whether a step can be entered and, when not, what to do first (the step
list's tooltip and the status bar say it when the user tries anyway). `action_gates(ws, working)`
does the same for the menu actions that need something the case may not have yet (a shell to
export, a segmentation to filter, an edit to undo).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from acetadesk.workspace.reduction import FRAGMENTS_FIRST, REDUCE_FIRST

STEPS: tuple[tuple[str, str], ...] = (
    ("load", "Load"),
    ("view", "View"),
    ("segment", "Segment"),
    ("filter", "Filter"),
    ("reduce", "Reduce"),
    ("print", "Print"),
    ("room", "Print room"),
    ("validate", "Validate"),
)
"""The steps in their order: key and title."""

NEXT = {
    "load": "view",
    "view": "segment",
    "segment": "filter",
    "filter": "print",
    "reduce": "print",
    "print": "room",
}
"""The usual path: the step the Next button goes to (`next_step`: Filter goes to Reduce when the
case has fragments)."""


def next_step(ws: Any, key: str) -> str | None:
    """The step the Next button goes to from `key` now."""
    if key == "filter" and ws.fragments.fragments is not None:
        return "reduce"
    return NEXT.get(key)


LOAD_FIRST = "Load a CT first: Open DICOM folder (Ctrl+O), a CT file, a case or the sample case."
SEGMENT_FIRST = "Threshold the bone first: in step 3 Segment, Apply threshold (Ctrl+T)."
SHELL_FIRST = "Make the shell first: in step 4 Filter, Make the shell (Ctrl+R)."


@dataclass(frozen=True)
class Gate:
    """Whether something may be done now, and if not, the sentence that says what to do first."""

    open: bool
    why: str = ""


OPEN = Gate(True)


def step_gate(ws: Any, key: str) -> Gate:
    """Whether the step `key` can be entered now (`ws`: the `Workspace`)."""
    if key in ("view", "segment"):
        return OPEN if ws.volume is not None else Gate(False, LOAD_FIRST)
    if key == "reduce":
        return _reduce_gate(ws)
    if key == "filter":
        return _segmentation_gate(ws)
    if key == "print":
        return OPEN if ws.printable_models() else Gate(False, SHELL_FIRST)
    if key == "validate":
        return OPEN if "shell" in ws.models else Gate(False, SHELL_FIRST)
    if key in ("load", "room"):
        return OPEN
    raise ValueError(f"no step {key!r}; known: {', '.join(k for k, _ in STEPS)}")


def _segmentation_gate(ws: Any) -> Gate:
    if ws.labelmap is None:
        return Gate(False, LOAD_FIRST)
    if ws.labelmap.voxel_count == 0:
        return Gate(False, SEGMENT_FIRST)
    return OPEN


def _reduce_gate(ws: Any) -> Gate:
    if ws.volume is None:
        return Gate(False, LOAD_FIRST)
    if ws.fragments.fragments is None:
        return Gate(False, FRAGMENTS_FIRST)
    return OPEN


def action_gates(ws: Any, working: bool) -> dict[str, Gate]:
    """The menu actions that depend on the case, each with its gate (`working`: a job runs)."""
    busy = Gate(False, "Wait for the running task to finish (or cancel it with Esc).")
    lm = ws.labelmap
    gates = {
        "save": OPEN if ws.case is not None else Gate(False, LOAD_FIRST),
        "save_as": OPEN if ws.case is not None else Gate(False, LOAD_FIRST),
        "export_shell": OPEN if "shell" in ws.models else Gate(False, SHELL_FIRST),
        "export_fragments": (
            OPEN
            if any(k.startswith("fragment_") for k in ws.models)
            else Gate(False, "Split the bone into fragments (Segment step), then make the shell.")
        ),
        "threshold": OPEN if ws.volume is not None else Gate(False, LOAD_FIRST),
        "filter": _segmentation_gate(ws),
        "estimate": OPEN if "shell" in ws.models else Gate(False, SHELL_FIRST),
        "undo": OPEN if lm is not None and lm.can_undo else Gate(False, "Nothing to undo."),
        "reduce": _reduce_gate(ws),
        "reduced_model": OPEN if ws.reducing.result is not None else Gate(False, REDUCE_FIRST),
        "open_fragment_file": OPEN if ws.volume is not None else Gate(False, LOAD_FIRST),
        "redo": OPEN if lm is not None and lm.can_redo else Gate(False, "Nothing to redo."),
    }
    if working:
        for key in (
            "threshold",
            "filter",
            "estimate",
            "undo",
            "redo",
            "reduce",
            "reduced_model",
            "open_fragment_file",
        ):
            if gates[key].open:
                gates[key] = busy
    return gates
