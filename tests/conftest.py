"""Shared fixtures: a temporary home for every test (and one per session), the shared test data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from acetadesk.base.paths import shared_data_dir

ARTIFACTS = Path(__file__).resolve().parent / "_artifacts"


def _real_cura_resources() -> Path | None:
    """The Cura resources the real environment would slice with (before any test changes it)."""
    from acetadesk.printing.slicing.cura_resources import CuraResourcesMissing, find_cura_resources

    try:
        return find_cura_resources()
    except CuraResourcesMissing:
        return None


@pytest.fixture(autouse=True, scope="session")
def _isolated_home(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's user folder (session fixtures: sample case, demo), its caches and its Cura.

    Cura's definitions are copied once from the real environment's (`ACETADESK_CURA_RESOURCES`, the
    user's installed copy or a system Cura) into a session folder that `ENV_VAR` names, so that no
    test reads the real user's folder and none installs them again.
    """
    from acetadesk.printing.slicing import cura_resources as cr

    real = _real_cura_resources()
    home = tmp_path_factory.mktemp("acetadesk_home")
    os.environ["ACETADESK_HOME"] = str(home)
    (home / "data" / "sample-case").mkdir(parents=True)  # made on first use; every test home links it
    # One cache folder for the session (fontconfig, Mesa shaders): per test would rebuild them.
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    if real is not None:
        os.environ[cr.ENV_VAR] = str(cr.install(tmp_path_factory.mktemp("cura") / "resources", [real]))
    else:  # none on this machine: the first test that slices installs them into its own home
        os.environ.pop(cr.ENV_VAR, None)
    return home


@pytest.fixture(autouse=True)
def _test_home(
    _isolated_home: Path, tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> Path:
    """A fresh, empty home for every test (HOME, the XDG folders, ACETADESK_HOME).

    The session's sample case is linked in, so that the tests that open it do not generate it again.
    """
    home = tmp_path_factory.mktemp("home")
    for name, folder in (
        ("HOME", home),
        ("XDG_CONFIG_HOME", home / ".config"),
        ("XDG_DATA_HOME", home / ".local/share"),
        ("XDG_STATE_HOME", home / ".local/state"),
        ("ACETADESK_HOME", home / "acetadesk"),
    ):
        monkeypatch.setenv(name, str(folder))
    data = home / "acetadesk" / "data"
    data.mkdir(parents=True)
    (data / "sample-case").symlink_to(_isolated_home / "data" / "sample-case", target_is_directory=True)
    return home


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
def sample_case(_isolated_home: Path) -> Path:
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
