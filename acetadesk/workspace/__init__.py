"""The open case without Qt: its state and rules (`state`), edit tools (`tools`), validation state."""

from acetadesk.workspace.state import Display, PlannedEdit, SavePayload, Workspace
from acetadesk.workspace.tools import TOOLS, EditResult, Gesture, GestureInput, Setting, Tool
from acetadesk.workspace.validation import ValidationState

__all__ = [
    "TOOLS",
    "Display",
    "EditResult",
    "Gesture",
    "GestureInput",
    "PlannedEdit",
    "SavePayload",
    "Setting",
    "Tool",
    "ValidationState",
    "Workspace",
]
