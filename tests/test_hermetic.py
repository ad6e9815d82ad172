"""Every test runs in a temporary home of its own (tests/conftest.py): none reads the real user's files."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from acetadesk.base.paths import user_config_dir, user_data_dir
from acetadesk.printing.slicing import cura_resources as cr

_HOMES: list[Path] = []


@pytest.mark.parametrize("run", [1, 2])
def test_each_test_has_its_own_empty_home(run: int, tmp_path_factory: pytest.TempPathFactory) -> None:
    base = tmp_path_factory.getbasetemp()
    home = Path.home()
    assert home.is_relative_to(base) and home not in _HOMES
    _HOMES.append(home)
    for folder in (user_data_dir(), user_config_dir()):
        assert folder.is_relative_to(home)
    assert not (user_config_dir() / "acetadesk-ui.ini").exists()
    (user_config_dir() / "acetadesk-ui.ini").write_text("[paths]\n")  # the second run must not see it
    for name in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME"):
        assert Path(os.environ[name]).is_relative_to(base), name


def test_cura_definitions_come_from_the_session_copy(tmp_path_factory: pytest.TempPathFactory) -> None:
    if not os.environ.get(cr.ENV_VAR):
        pytest.skip("no Cura definitions on this machine to copy")
    found = cr.find_cura_resources()
    assert found.is_relative_to(tmp_path_factory.getbasetemp()) and cr.is_resources_dir(found)
