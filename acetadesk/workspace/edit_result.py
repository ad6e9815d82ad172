"""What one edit of the segmentation did (shared by the tool table and the tools that live apart)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class EditResult:
    """What one edit did: its figure, a sentence for the user, and named parts it took out."""

    tool: str
    value: Any = None
    message: str = ""
    removed: dict[str, Any] = field(default_factory=dict)  # e.g. {"femoral head": RemovedPart}
    kept_state: Any = None  # what the workspace keeps of this edit (a `Separation`), or None
