"""Running part of a test as the unprivileged user `nobody` (root reads and writes anywhere)."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def as_nobody(tmp_path: Path, monkeypatch):
    """Run as the unprivileged user `nobody` (root reads every file, whatever its mode)."""
    if os.geteuid() != 0:
        yield
        return
    from acetadesk.cli import _route_library_logs, build_parser

    build_parser()
    _route_library_logs()

    for parent in (tmp_path, *tmp_path.parents):  # pytest's own folders are root's alone
        if str(parent) in ("/", "/tmp"):
            break
        parent.chmod(parent.stat().st_mode | 0o755)
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    home.chmod(0o777)
    monkeypatch.setenv("ACETADESK_HOME", str(home))
    os.setegid(65534)
    os.seteuid(65534)
    try:
        yield
    finally:
        os.seteuid(0)
        os.setegid(0)
