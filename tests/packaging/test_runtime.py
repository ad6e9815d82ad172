"""The bundle at run time: the engine it finds, the window's entry, software OpenGL, the quick
self-test's region, the screenshot reader; and, with a built bundle, the program itself."""

from __future__ import annotations

import os
import stat
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.packaging.conftest import load_packaging_module


@pytest.fixture
def fake_bundle(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A `sys._MEIPASS` holding an executable `engine/CuraEngine`."""
    engine = tmp_path / "engine" / "CuraEngine"
    engine.parent.mkdir()
    engine.write_text("#!/bin/sh\necho 'Cura_SteamEngine version 4.13.0'\n")
    engine.chmod(engine.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setattr(sys, "_MEIPASS", str(tmp_path), raising=False)
    monkeypatch.delenv("ACETADESK_CURAENGINE", raising=False)
    return tmp_path


@pytest.mark.skipif(sys.platform == "win32", reason="shell-script stand-in for the engine")
def test_bundled_engine_comes_before_path(fake_bundle: Path) -> None:
    from acetadesk.printing.slicing import engine

    assert engine.bundled_engine() == fake_bundle / "engine" / "CuraEngine"
    assert engine.find_engine() == fake_bundle / "engine" / "CuraEngine"


@pytest.mark.skipif(sys.platform == "win32", reason="shell-script stand-in for the engine")
def test_an_explicit_engine_still_wins(fake_bundle: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from acetadesk.printing.slicing import engine

    other = fake_bundle / "other"
    other.write_text("#!/bin/sh\n")
    other.chmod(0o755)
    monkeypatch.setenv("ACETADESK_CURAENGINE", str(other))
    assert engine.find_engine() == other


def test_no_bundle_no_bundled_engine(monkeypatch: pytest.MonkeyPatch) -> None:
    from acetadesk.printing.slicing import engine

    monkeypatch.delattr(sys, "_MEIPASS", raising=False)
    assert engine.bundled_engine() is None


def test_bundle_cura_resources_are_searched(fake_bundle: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from acetadesk.printing.slicing import cura_resources

    monkeypatch.delenv("ACETADESK_CURA_RESOURCES", raising=False)
    assert fake_bundle / "resources" / "cura" in cura_resources.candidate_dirs()


def test_windowed_executable_opens_the_window() -> None:
    entry = load_packaging_module("entry")
    assert entry.gui_arguments(r"C:\x\AcetaDesk.exe", []) == ["gui"]
    case = r"D:\cases\a.acetacase"
    assert entry.gui_arguments(r"C:\x\AcetaDesk.exe", [case]) == ["gui", case]
    assert entry.gui_arguments(r"C:\x\AcetaDesk.exe", ["gui", "--sample"]) == ["gui", "--sample"]
    assert entry.gui_arguments(r"C:\x\acetadesk-cli.exe", ["--self-test"]) == ["--self-test"]
    assert entry.gui_arguments("/opt/AcetaDesk/acetadesk", ["--version"]) == ["--version"]


@pytest.mark.parametrize(
    ("setting", "remote", "mesa", "expected"),
    [
        (None, False, True, False),
        (None, True, True, True),
        ("software", False, True, True),
        ("hardware", True, True, False),
        ("SOFTWARE", False, False, False),
        ("auto", True, False, False),
    ],
)
def test_software_opengl_choice(setting, remote, mesa, expected) -> None:
    entry = load_packaging_module("entry")
    assert entry.wants_software_opengl(setting, remote, mesa) is expected


def test_quick_self_test_region_holds_its_seed_in_bone() -> None:
    from acetadesk.commands.selftest import QUICK_HALF_SIZE_MM, quick_region
    from acetadesk.sample.phantom import PhantomGeometry

    box, seed = quick_region()
    lo, hi = np.array(box[0::2]), np.array(box[1::2])
    assert np.allclose(hi - lo, 2 * QUICK_HALF_SIZE_MM)
    assert np.all(lo < seed) and np.all(seed < hi)
    g = PhantomGeometry()  # the seed lies in the cup floor's cortex (1-3 mm thick), not in the cup
    depth = np.linalg.norm(np.array(seed) - g.cup_centre) - g.cup_radius
    assert 0.0 < depth < g.cortex_min_mm + 1e-9 + 0.5 * (g.cortex_max_mm - g.cortex_min_mm)


def _xwd(rgb: np.ndarray) -> bytes:
    h, w, _ = rgb.shape
    header = [
        100,
        7,
        2,
        24,
        w,
        h,
        0,
        0,
        32,
        0,
        32,
        32,
        w * 4,
        4,
        0xFF0000,
        0xFF00,
        0xFF,
        8,
        256,
        0,
        w,
        h,
        0,
        0,
        0,
    ]
    head = struct.pack(">25I", *header)
    head += b"\0" * (100 - len(head))
    bgrx = np.zeros((h, w, 4), dtype=np.uint8)
    bgrx[:, :, 0], bgrx[:, :, 1], bgrx[:, :, 2] = rgb[:, :, 2], rgb[:, :, 1], rgb[:, :, 0]
    return head + bgrx.tobytes()


def test_xvfb_framebuffer_reader(tmp_path: Path) -> None:
    screen = load_packaging_module("xvfb_screen")
    rgb = np.random.default_rng(1).integers(0, 255, (7, 5, 3), dtype=np.uint8)
    path = tmp_path / "Xvfb_screen0"
    path.write_bytes(_xwd(rgb))
    assert np.array_equal(screen.read_xwd(path), rgb)


# ---------------------------------------------------------------------------------------------
# The built program (skipped without `make bundle`)


def _clean_env(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "bin").mkdir(exist_ok=True)
    return {
        "HOME": str(tmp_path),
        "ACETADESK_HOME": str(tmp_path / "acetadesk"),
        "PATH": str(tmp_path / "bin"),
        "LANG": "C.UTF-8",
        "QT_QPA_PLATFORM": "offscreen",
    }


def test_built_program_says_its_versions_with_its_own_engine(bundle: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        [str(bundle / "acetadesk"), "--version"],
        env=_clean_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("AcetaDesk", "VTK", "SimpleITK", "Qt (PySide6)", "CuraEngine: 4.13"):
        assert name in proc.stdout


def test_built_program_imports_every_module(bundle: Path, tmp_path: Path) -> None:
    env = {**_clean_env(tmp_path), "ACETADESK_BUNDLE_IMPORT_CHECK": "1"}
    proc = subprocess.run([str(bundle / "acetadesk")], env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0 and "FAILED" not in proc.stdout, proc.stdout[-3000:] + proc.stderr[-2000:]


def test_built_program_decodes_jpeg2000(bundle: Path, tmp_path: Path, shared_data: Path) -> None:
    series = shared_data / "totalseg-example" / "example_ct_dicom"
    if not series.is_dir():
        pytest.skip(f"{series} is absent")
    env = {**_clean_env(tmp_path), "ACETADESK_BUNDLE_LOAD_CHECK": str(series)}
    proc = subprocess.run([str(bundle / "acetadesk")], env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "(512, 512, 20) voxels" in proc.stdout


def test_bundled_engine_runs_on_its_own_libraries(bundle: Path, cfg) -> None:
    engine = bundle / cfg.CONTENTS_DIRNAME / cfg.ENGINE_DIRNAME / "CuraEngine"
    proc = subprocess.run(
        [str(engine), "help"],
        env={"PATH": "/nonexistent", "LD_LIBRARY_PATH": ""},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "4.13" in proc.stdout + proc.stderr
    out = subprocess.run(["ldd", str(engine)], capture_output=True, text=True, env=dict(os.environ)).stdout
    for line in out.splitlines():
        if "=>" in line and not cfg.ENGINE_SYSTEM_LIBS.match(line.strip()):
            assert str(engine.parent / "lib") in line, f"the engine takes {line.strip()} from the system"
