"""The bundle's entry point: `acetadesk.cli.main`, after what a frozen program must do first.

- `multiprocessing.freeze_support()`: the filter and the slicer's geometry run in spawned child
  processes (`acetadesk.base.processes`); in a bundle a child is the program itself started with
  ``--multiprocessing-fork``, which this call turns into the child's work.
- Qt binding for pyvistaqt (qtpy): PySide6, the only one bundled.
- The windowed Windows executable (``AcetaDesk.exe``, started from the Start menu or by opening a
  case) is ``acetadesk gui [PATH]``; the console one (``acetadesk-cli.exe``) and Linux's
  ``acetadesk`` are the full command line.
- Software OpenGL on Windows machines without a GPU driver (remote desktops, virtual machines):
  Mesa's llvmpipe ``opengl32.dll`` from ``_internal/mesa/`` is loaded before Qt and VTK, so both get
  an OpenGL 4.5 context from it. ``ACETADESK_OPENGL=software|hardware|auto`` (default ``auto``:
  software in a remote-desktop session), or ``--software-opengl`` first on the command line (the
  Start menu's "AcetaDesk (software rendering)"). See packaging/README.md.
"""

import multiprocessing
import os
import sys

GUI_EXECUTABLE = "AcetaDesk"
"""Stem of the windowed executable (Windows); case-sensitive, so Linux's ``acetadesk`` is the CLI."""


def wants_software_opengl(setting: str | None, remote_session: bool, mesa_present: bool) -> bool:
    """Whether to load Mesa's software OpenGL: ``setting`` is ``ACETADESK_OPENGL``."""
    choice = (setting or "auto").strip().lower()
    if not mesa_present or choice == "hardware":
        return False
    return choice == "software" or (choice == "auto" and remote_session)


def _load_software_opengl() -> None:  # pragma: no cover - Windows only
    import ctypes

    mesa = os.path.join(getattr(sys, "_MEIPASS", os.path.dirname(sys.executable)), "mesa")
    dll = os.path.join(mesa, "opengl32.dll")
    remote = bool(ctypes.windll.user32.GetSystemMetrics(0x1000))  # SM_REMOTESESSION
    if wants_software_opengl(os.environ.get("ACETADESK_OPENGL"), remote, os.path.isfile(dll)):
        os.environ.setdefault("GALLIUM_DRIVER", "llvmpipe")
        os.environ.setdefault("QT_OPENGL", "desktop")
        ctypes.WinDLL(dll)  # loaded first, so every later "opengl32.dll" is this one
        os.environ["ACETADESK_OPENGL_IN_USE"] = "software (Mesa llvmpipe)"


def gui_arguments(executable: str, argv: list[str]) -> list[str]:
    """The command line for `acetadesk.cli.main`: the windowed executable always opens the window."""
    stem = os.path.splitext(executable.replace("\\", "/").rsplit("/", 1)[-1])[0]
    if stem == GUI_EXECUTABLE and (not argv or argv[0] != "gui"):
        return ["gui", *argv]
    return argv


SOFTWARE_OPENGL_FLAG = "--software-opengl"

IMPORT_CHECK_ENV = "ACETADESK_BUNDLE_IMPORT_CHECK"
"""Set to 1: import every acetadesk module inside the bundle, print the failures, exit 0 if none
(the smoke test and tests/packaging use it to prove nothing the program imports was left out)."""


def import_check() -> int:
    """Import every module of the `acetadesk` package; print each failure; return the exit status."""
    import importlib
    import pkgutil
    import traceback

    import acetadesk

    names = ["acetadesk"] + [m.name for m in pkgutil.walk_packages(acetadesk.__path__, "acetadesk.")]
    failed = 0
    for name in names:
        if name.endswith(".__main__"):  # running it would start a program
            continue
        try:
            importlib.import_module(name)
        except Exception:  # report every failure, not only the first
            failed += 1
            print(f"import-check: FAILED {name}:\n{traceback.format_exc()}", flush=True)
    import vtk  # the bundle's vtk (packaging/shims/vtk.py) with the VTK modules it carries

    print(
        f"import-check: {len(names) - failed} of {len(names)} acetadesk modules import; "
        f"vtk exposes {len(getattr(vtk, 'MODULES', ()))} VTK modules",
        flush=True,
    )
    return 1 if failed else 0


LOAD_CHECK_ENV = "ACETADESK_BUNDLE_LOAD_CHECK"
"""Set to a DICOM folder or volume file: load it as a CT inside the bundle (decoders: JPEG 2000,
JPEG, JPEG-LS, RLE) and print its size, spacing and HU range; exit 0 when it loads."""


def load_check(path: str) -> int:
    """Load one CT with the bundle's readers and decoders; print what was read."""
    from acetadesk.base.errors import AcetaDeskError
    from acetadesk.imaging.load import load_ct

    try:
        volume = load_ct(path)
    except AcetaDeskError as exc:
        print(f"load-check: FAILED: {exc}", flush=True)
        return 1
    arr = volume.array
    spacing = " x ".join(f"{float(s):.3f}" for s in volume.spacing)
    print(
        f"load-check: {path}: {arr.shape[::-1]} voxels, spacing {spacing} mm, "
        f"HU {float(arr.min()):.0f}..{float(arr.max()):.0f}",
        flush=True,
    )
    return 0 if arr.size and float(arr.max()) > float(arr.min()) else 1


if __name__ == "__main__":
    multiprocessing.freeze_support()
    os.environ.setdefault("QT_API", "pyside6")
    if SOFTWARE_OPENGL_FLAG in sys.argv[1:]:
        sys.argv.remove(SOFTWARE_OPENGL_FLAG)
        os.environ["ACETADESK_OPENGL"] = "software"
    if sys.platform == "win32":
        _load_software_opengl()
    if os.environ.get(IMPORT_CHECK_ENV) == "1":
        sys.exit(import_check())
    if os.environ.get(LOAD_CHECK_ENV):
        sys.exit(load_check(os.environ[LOAD_CHECK_ENV]))
    from acetadesk.cli import main

    sys.exit(main(gui_arguments(sys.executable, sys.argv[1:])))
