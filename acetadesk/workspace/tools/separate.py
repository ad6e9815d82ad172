"""Separate hemipelvis (one click): one hemipelvis with all its fragments stays; the rest is listed."""

from __future__ import annotations

from typing import Any

from acetadesk.base.progress import Task
from acetadesk.segmentation.labelmap import LabelMap
from acetadesk.workspace.edit_result import EditResult
from acetadesk.workspace.tools.base import Setting, Tool


def _run(labelmap: LabelMap, side: str, task: Task | None = None) -> EditResult:
    from acetadesk.workspace.separation import run_separate

    return run_separate(labelmap, side, task)


def _prepare(ws: Any, params: dict[str, Any]) -> dict[str, Any]:
    if params.get("side") is None:  # not chosen yet: the workspace offers a preset
        params["side"] = ws.separation_side()
    return params


TOOL = Tool(
    "separate",
    "Separate hemipelvis",
    "Keep one hemipelvis with all its fragments; the femoral head, sacrum and other side go.",
    _run,
    lambda p, n: f"Kept the {p['side']} hemipelvis ({n:,} voxels)",
    group="Separate (one click)",
    settings={"side": Setting(None, "Side")},
    prepare=_prepare,
    label=lambda p: f"Separate the {p.get('side') or ''} hemipelvis",
    long=True,
)
