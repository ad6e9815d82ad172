"""Fixtures for the packaging tests: the packaging helpers, and the built bundle when there is one."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGING = ROOT / "packaging"


def load_packaging_module(name: str):
    """Import `packaging/<name>.py` (not a package: the spec imports these by path)."""
    if str(PACKAGING) not in sys.path:
        sys.path.insert(0, str(PACKAGING))
    spec = importlib.util.spec_from_file_location(f"_packaging_{name}", PACKAGING / f"{name}.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def cfg():
    """packaging/bundle_config.py."""
    return load_packaging_module("bundle_config")


@pytest.fixture(scope="session")
def bundle(cfg) -> Path:
    """dist/AcetaDesk when `make bundle` has built it here, else skip."""
    path = ROOT / "dist" / cfg.BUNDLE_DIRNAME
    if not (path / cfg.CONTENTS_DIRNAME / "bundle-manifest.json").is_file():
        pytest.skip("no built bundle in dist/AcetaDesk (make bundle builds one; CI's smoke step tests it)")
    return path


@pytest.fixture(scope="session")
def manifest(bundle: Path, cfg) -> dict:
    """The built bundle's bundle-manifest.json."""
    return json.loads((bundle / cfg.CONTENTS_DIRNAME / "bundle-manifest.json").read_text(encoding="utf-8"))
