"""A user with no Cura definitions: the first estimate installs them for that user, from what the
machine has (here: the two pinned Debian packages where apt keeps them), and then estimates.
Issue 19: "Estimate" on a fresh account failed with "Cura's printer definitions are not installed"."""

from __future__ import annotations

import hashlib
import io
import tarfile
import threading
from pathlib import Path

import pytest

from acetadesk.base.paths import user_data_dir
from acetadesk.base.progress import Task
from acetadesk.printing.slicing import cura_resources as cr

pytestmark = pytest.mark.slow


def _ar(members: list[tuple[str, bytes]]) -> bytes:
    """A Unix ar archive (the container of a .deb)."""
    out = bytearray(b"!<arch>\n")
    for name, data in members:
        header = f"{name + '/':<16}{0:<12}{0:<6}{0:<6}{'100644':<8}{len(data):<10}`\n".encode()
        out += header + data + (b"\n" if len(data) % 2 else b"")
    return bytes(out)


def _deb_of(resources: Path, folders: tuple[str, ...]) -> bytes:
    """A .deb whose data holds ``folders`` of a Cura resources tree where Debian puts them."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for folder in folders:
            tar.add(resources / folder, arcname=f"./usr/share/cura/resources/{folder}")
    return _ar([("debian-binary", b"2.0\n"), ("data.tar", buf.getvalue())])


@pytest.fixture(scope="module")
def debs() -> dict[str, bytes]:
    """The two packages, made from this machine's installed copy (packed once for the module)."""
    installed = cr.find_cura_resources()
    return {
        "cura": _deb_of(installed, ("definitions", "extruders", "variants", "quality")),
        "fdm-materials": _deb_of(installed, ("materials",)),
    }


@pytest.fixture
def fresh_user(tmp_path, monkeypatch, debs):
    """A new user's data folder, no installed Cura, and the packages in an apt-like cache."""
    cache = tmp_path / "apt-archives"
    cache.mkdir()
    packages = []
    for pkg in cr.PACKAGES:
        (cache / pkg.file_name).write_bytes(debs[pkg.name])
        digest = hashlib.sha256(debs[pkg.name]).hexdigest()
        packages.append(cr.DebianPackage(pkg.name, pkg.version, pkg.pool_path, digest))
    monkeypatch.setattr(cr, "PACKAGES", tuple(packages))  # the test's packages stand in for the pinned
    monkeypatch.setattr(cr, "PACKAGE_CACHES", (cache,), raising=False)
    monkeypatch.setattr(cr, "SYSTEM_LOCATIONS", ())
    monkeypatch.setattr(cr, "resources_dir", lambda: tmp_path / "no-bundle")
    monkeypatch.delenv(cr.ENV_VAR, raising=False)
    monkeypatch.setenv("ACETADESK_HOME", str(tmp_path / "home"))

    def no_download(*_a, **_k):
        raise AssertionError("nothing is downloaded when the packages are on the machine")

    monkeypatch.setattr(cr, "_download_with_apt", no_download)
    monkeypatch.setattr(cr, "_download_direct", no_download)
    with pytest.raises(cr.CuraResourcesMissing):
        cr.find_cura_resources()
    return tmp_path


def test_the_first_estimate_of_a_new_user_installs_the_definitions(fresh_user, tmp_path):
    import trimesh

    from acetadesk.tasks.print_tasks import estimate_case

    cube = tmp_path / "cube.stl"
    trimesh.creation.box(extents=(12.0, 12.0, 6.0)).export(cube)
    stages: list[str] = []
    task = Task(progress=lambda stage, _f: stages.append(stage))
    result = estimate_case(task, {"shell": str(cube)}, None, str(tmp_path / "estimate"))
    assert result["estimates"]["shell"]["print_time_s"] > 0
    assert stages[0] == "installing Cura's printer definitions (once for this user)"
    target = user_data_dir() / "cura"
    assert target.is_relative_to(tmp_path / "home") and cr.is_resources_dir(target)
    assert cr.find_cura_resources() == target
    # the second estimate finds them: nothing is installed again
    stages.clear()
    estimate_case(task, {"shell": str(cube)}, None, str(tmp_path / "again"))
    assert not any("installing" in s for s in stages)


def test_two_first_uses_at_once_install_once(fresh_user, monkeypatch):
    calls = []
    real = cr._install_from
    monkeypatch.setattr(cr, "_install_from", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    found: list[Path] = []
    threads = [threading.Thread(target=lambda: found.append(cr.ensure_cura_resources())) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(found) == 2 and found[0] == found[1] and len(calls) == 1


def test_without_anything_to_install_from_it_says_what_to_do(fresh_user, monkeypatch):
    from acetadesk.base.errors import PrintingError

    monkeypatch.setattr(cr, "PACKAGE_CACHES", ())

    def offline(_folder):
        raise PrintingError("could not download Cura's definitions (no network)")

    monkeypatch.setattr(cr, "_download_with_apt", lambda _folder: [])
    monkeypatch.setattr(cr, "_download_direct", offline)
    with pytest.raises(cr.CuraResourcesMissing, match="could not be installed now: could not download"):
        cr.ensure_cura_resources()
