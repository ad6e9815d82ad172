"""The workspace's fields as typed attributes of the object that holds it (the session controller).

The controller keeps the state of the open case in ``self.ws`` (the Qt-free `Workspace`), and the
panels read and write ``controller.display`` for ``controller.ws.display``. `WorkspaceFields`
declares those names with the workspace's own types, so that mypy checks every use; a class that
mixes it in needs only a ``ws`` attribute.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, NoReturn, TypeVar, overload

if TYPE_CHECKING:
    import numpy as np

    from acetadesk import case as case_mod
    from acetadesk.imaging.slices import SliceGeometry
    from acetadesk.imaging.volume import Volume
    from acetadesk.segmentation.labelmap import LabelMap
    from acetadesk.surface.pipeline import FilterParameters
    from acetadesk.workspace.state import Box, Display, Workspace
    from acetadesk.workspace.validation import ValidationState

T = TypeVar("T")


class _Getter(Generic[T]):
    """A workspace attribute read through its holder's ``ws``."""

    name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, holder: None, owner: type | None = None) -> _Getter[T]: ...

    @overload
    def __get__(self, holder: object, owner: type | None = None) -> T: ...

    def __get__(self, holder: Any, owner: type | None = None) -> Any:
        if holder is None:
            return self
        return getattr(holder.ws, self.name)


class _ReadOnly(_Getter[T]):
    """A workspace attribute that follows from its state: read only."""

    def __set__(self, holder: Any, value: NoReturn) -> None:
        raise AttributeError(f"`{self.name}` follows from the workspace's state: it cannot be set")


class _Field(_Getter[T]):
    """A workspace attribute read and written through its holder's ``ws``."""

    def __set__(self, holder: Any, value: T) -> None:
        setattr(holder.ws, self.name, value)


class WorkspaceFields:
    """The `Workspace` fields the panels use, as attributes of their holder (typed like the workspace)."""

    ws: Workspace
    display: _Field[Display] = _Field()
    filter_parameters: _Field[FilterParameters] = _Field()
    tool_parameters: _Field[dict[str, dict[str, Any]]] = _Field()
    validation: _Field[ValidationState] = _Field()
    tool: _Field[str] = _Field()
    volume: _Field[Volume | None] = _Field()
    ct_path: _Field[Path | None] = _Field()
    series_uid: _Field[str | None] = _Field()
    labelmap: _Field[LabelMap | None] = _Field()
    case: _Field[case_mod.Case | None] = _Field()
    case_folder: _Field[Path | None] = _Field()
    geometries: _Field[dict[str, SliceGeometry]] = _Field()
    cursor_mm: _Field[np.ndarray] = _Field()
    crop_box: _Field[Box | None] = _Field()
    models: _Field[dict[str, Any]] = _Field()
    sections: _Field[Any] = _Field()
    filter_revision: _Field[int | None] = _Field()
    surface_preview: _Field[Any] = _Field()
    ct_preview: _Field[Any] = _Field()
    ct_preview_hu: _Field[float | None] = _Field()
    shell_stale: _ReadOnly[bool] = _ReadOnly()
    body_sections: _Field[dict[int, Any]] = _Field()
    fragment_filter: _Field[Any] = _Field()
