"""The window's persistent settings (QSettings in an INI file in the user's settings folder).

One INI file under `user_config_dir()` (so `ACETADESK_HOME` isolates tests and portable installs);
typed getters with defaults, so a damaged or old file never breaks the window.
"""

from __future__ import annotations

import json
from typing import Any

from PySide6.QtCore import QByteArray, QSettings

from acetadesk.base.paths import user_config_dir

MAX_RECENT = 8

MAXIMISE_BELOW_PX = (1920, 1150)
"""A screen whose free area is narrower or lower than this starts the window maximised."""
FIRST_SIZE_FRACTION = 0.85
"""On a larger screen the first window takes this fraction of the free area, centred."""


def first_window_size(available_w: int, available_h: int) -> tuple[int, int] | None:
    """The window's size on its first start on a screen with this free area; None: maximised."""
    if available_w < MAXIMISE_BELOW_PX[0] or available_h < MAXIMISE_BELOW_PX[1]:
        return None
    return round(available_w * FIRST_SIZE_FRACTION), round(available_h * FIRST_SIZE_FRACTION)


class Settings:
    """Typed access to the program's QSettings."""

    def __init__(self) -> None:
        self.qs = QSettings(str(user_config_dir() / "acetadesk-ui.ini"), QSettings.Format.IniFormat)

    def get(self, key: str, default: Any) -> Any:
        """A value of the default's type (the default when missing or unreadable)."""
        value: Any = self.qs.value(key, None)  # str from the file, or what was set this session
        if value is None:
            return default
        try:
            if isinstance(default, bool):
                return value if isinstance(value, bool) else str(value).lower() in ("1", "true", "yes")
            if isinstance(default, int):
                return int(value)
            if isinstance(default, float):
                return float(value)
            if isinstance(default, list | dict):
                return json.loads(value) if isinstance(value, str) else default
            return str(value)
        except (TypeError, ValueError):
            return default

    def set(self, key: str, value: Any) -> None:
        """Store a value (lists and dicts as JSON)."""
        if isinstance(value, list | dict):
            value = json.dumps(value)
        self.qs.setValue(key, value)

    def get_bytes(self, key: str) -> QByteArray | None:
        """A saved window geometry or state."""
        value = self.qs.value(key, None)
        return value if isinstance(value, QByteArray) else None

    def recent(self) -> list[str]:
        """Recently opened cases and CTs, newest first."""
        return [str(p) for p in self.get("recent", [])][:MAX_RECENT]

    def add_recent(self, path: str) -> list[str]:
        """Put `path` first in the recent list."""
        items = [p for p in self.recent() if p != path]
        items.insert(0, path)
        self.set("recent", items[:MAX_RECENT])
        return items[:MAX_RECENT]

    def sync(self) -> None:
        """Write to disk now."""
        self.qs.sync()
