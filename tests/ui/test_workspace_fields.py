"""`WorkspaceFields`: the workspace's fields as typed attributes of the object that holds it."""

from __future__ import annotations

from pathlib import Path

import pytest

from acetadesk.ui.workspace_fields import WorkspaceFields, _Getter
from acetadesk.workspace.state import Workspace


class _Holder(WorkspaceFields):
    def __init__(self) -> None:
        self.ws = Workspace()


def _names() -> list[str]:
    return [n for n, v in vars(WorkspaceFields).items() if isinstance(v, _Getter)]


def test_every_field_is_the_workspaces_own() -> None:
    holder = _Holder()
    assert {"display", "labelmap", "models", "shell_stale", "fragment_filter"} <= set(_names())
    for name in _names():
        assert getattr(holder, name) is getattr(holder.ws, name), name


def test_writes_go_to_the_workspace_and_derived_fields_refuse_them() -> None:
    holder = _Holder()
    holder.ct_path = Path("ct.nrrd")
    holder.tool = "brush"
    assert holder.ws.ct_path == Path("ct.nrrd") and holder.ws.tool == "brush"
    with pytest.raises(AttributeError):
        holder.shell_stale = True  # type: ignore[assignment]  # mypy refuses it too
