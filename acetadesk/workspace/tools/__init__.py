"""The segmentation tools: one module per tool in this package, each declaring `TOOL` (`base.Tool`).

`TOOLS` maps each tool's name to it, found by listing this package: adding a tool is adding a
module here (the window builds its button, shortcut and setting widgets from the declaration).
`Workspace.edit(name, **params)` looks a tool up, fills in the settings the user set before and
what the workspace knows, applies it as one undo step and records it in the case; undo and redo
are workspace methods (`Workspace.undo`, `Workspace.redo`).
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any

from acetadesk.workspace.edit_result import EditResult
from acetadesk.workspace.tools.base import Gesture, GestureInput, Setting, Tool

_NOT_TOOLS = {"base"}


def _discover() -> dict[str, Tool]:
    found: list[Tool] = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name in _NOT_TOOLS or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        declared = getattr(module, "TOOL", None)
        if not isinstance(declared, Tool):
            raise TypeError(f"{module.__name__} declares no TOOL")
        found.append(declared)
    return {t.name: t for t in found}


TOOLS: dict[str, Tool] = _discover()
"""Every segmentation tool by name."""


def tool(name: str) -> Tool:
    """The tool called `name` (a ValueError names the known ones otherwise)."""
    try:
        return TOOLS[name]
    except KeyError:
        raise ValueError(f"no segmentation tool {name!r}; known: {', '.join(TOOLS)}") from None


def default_parameters() -> dict[str, dict[str, Any]]:
    """Every tool's settings at their defaults (a new workspace starts with these)."""
    out: dict[str, dict[str, Any]] = {}
    for t in TOOLS.values():
        if t.settings:
            out.setdefault(t.key, {}).update(t.parameters)
    return out


def tool_title(name: str) -> str:
    """A tool's title for a message about it (the name itself if there is no such tool)."""
    t = TOOLS.get(name)
    return t.title if t is not None else name


def mouse_tools() -> list[Tool]:
    """The tools applied by a gesture on the views (the rest have a button)."""
    return [t for t in TOOLS.values() if t.gesture is not Gesture.BUTTON]


__all__ = [
    "TOOLS",
    "EditResult",
    "Gesture",
    "GestureInput",
    "Setting",
    "Tool",
    "default_parameters",
    "mouse_tools",
    "tool",
    "tool_title",
]
