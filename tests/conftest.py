"""Shared fixtures: an isolated user folder per test session, and the shared test data location."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from acetadesk.base.paths import shared_data_dir

ARTIFACTS = Path(__file__).resolve().parent / "_artifacts"


@pytest.fixture(autouse=True, scope="session")
def _isolated_home(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Keep tests out of the real user's folders (job record, settings)."""
    home = tmp_path_factory.mktemp("acetadesk_home")
    os.environ["ACETADESK_HOME"] = str(home)
    # Cura definitions installed by setup live in the real user's data folder: point at them.
    real = Path(os.environ.get("XDG_DATA_HOME", Path.home() / ".local/share")) / "acetadesk" / "cura"
    if real.is_dir() and "ACETADESK_CURA_RESOURCES" not in os.environ:
        os.environ["ACETADESK_CURA_RESOURCES"] = str(real)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """`../shared/data`, or skip when this clone has none."""
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip("../shared/data is absent (a user's clone); CI has it")
    return path


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    """A folder for screenshots and reports that tests write for people to look at."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def sample_case(_isolated_home: None) -> Path:
    """The bundled sample case (phantom DICOM series), generated once per test session."""
    from acetadesk.sample.phantom import sample_case_dir

    return sample_case_dir()


@pytest.fixture(scope="session")
def demo_output(sample_case: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`acetadesk demo` run once on the sample case; its output folder."""
    from acetadesk.cli import main

    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out)]) == 0
    return out
