"""Where AcetaDesk keeps its files: bundled resources, the user's data and settings folders."""

from __future__ import annotations

import os
import sys
from pathlib import Path

_REPOSITORY = Path(__file__).resolve().parents[2]
"""The source checkout this package lies in (acetadesk/base/paths.py -> the repository root)."""


def resources_dir() -> Path:
    """The read-only `resources/` folder (next to the package, or inside a PyInstaller bundle)."""
    bundle = getattr(sys, "_MEIPASS", None)
    if bundle:
        return Path(bundle) / "resources"
    return _REPOSITORY / "resources"


def _home_override() -> Path | None:
    value = os.environ.get("ACETADESK_HOME")
    return Path(value) if value else None


def _user_dir(kind: str, windows_env: str, windows_default: str, xdg_env: str, xdg_default: str) -> Path:
    override = _home_override()
    if override:
        path = override / kind
    elif sys.platform == "win32":
        path = Path(os.environ.get(windows_env, Path.home() / windows_default)) / "AcetaDesk"
    else:
        path = Path(os.environ.get(xdg_env, Path.home() / xdg_default)) / "acetadesk"
    path.mkdir(parents=True, exist_ok=True)
    return path


def user_data_dir() -> Path:
    """The user's data folder (job record, Cura definitions, recent cases); `ACETADESK_HOME` overrides."""
    return _user_dir("data", "LOCALAPPDATA", "AppData/Local", "XDG_DATA_HOME", ".local/share")


def user_config_dir() -> Path:
    """The user's settings folder (editable printer profiles); `ACETADESK_HOME` overrides."""
    return _user_dir("config", "APPDATA", "AppData/Roaming", "XDG_CONFIG_HOME", ".config")


def shared_data_dir() -> Path:
    """`../shared/data` beside the repository (test data; absent in a user's clone)."""
    return _REPOSITORY.parent / "shared" / "data"
