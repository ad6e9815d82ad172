# -*- mode: python -*-
# PyInstaller spec for the AcetaDesk one-folder bundle (Linux and Windows).
#
#   .venv/bin/pyinstaller --noconfirm --distpath dist --workpath build/pyinstaller packaging/acetadesk.spec
#
# (packaging/build_linux.sh does this and more). What is bundled and what is left out is decided in
# packaging/bundle_config.py; this file only turns it into PyInstaller's Analysis/EXE/COLLECT and then
# adds what PyInstaller does not handle: CuraEngine with its own libraries, Cura's definitions, the
# licences and a manifest of the bundle.
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from PyInstaller.utils.hooks import collect_data_files, copy_metadata

PACKAGING = Path(SPECPATH).resolve()  # noqa: F821 (PyInstaller defines SPECPATH)
ROOT = PACKAGING.parent
sys.path.insert(0, str(PACKAGING))
import bundle_config as cfg  # noqa: E402
import bundle_extras  # noqa: E402

VERSION = cfg.read_version()
IS_WIN = sys.platform == "win32"

# ---- what Python needs -----------------------------------------------------------------------
acetadesk_modules = sorted(
    ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
    for p in (ROOT / "acetadesk").rglob("*.py")
)
vtk_modules = cfg.vtk_modules()
hiddenimports = cfg.HIDDEN_IMPORTS + acetadesk_modules + [f"vtkmodules.{m}" for m in vtk_modules] + [
    "vtkmodules.util.numpy_support", "vtkmodules.util.vtkConstants", "vtkmodules.util.misc",
    "vtkmodules.util.vtkVariant", "vtkmodules.numpy_interface.dataset_adapter",
    "vtkmodules.numpy_interface.vtk_aos_array", "vtkmodules.numpy_interface.vtk_implicit_array",
    "vtkmodules.util.pickle_support", "vtkmodules.util.vtkAlgorithm", "vtkmodules.util.data_model",
    "vtkmodules.util.execution_model",
]

datas = [(str(ROOT / "resources" / "printers"), "resources/printers")]
for dist in cfg.METADATA_DISTRIBUTIONS:
    datas += copy_metadata(dist)
datas += collect_data_files("trimesh", includes=["resources/**/*.json", "resources/**/*.txt"])
datas += collect_data_files("pyvista", includes=["plotting/themes/*", "**/*.json"])

a = Analysis(  # noqa: F821
    [str(PACKAGING / "entry.py")],
    pathex=[str(PACKAGING / "shims"), str(ROOT)],
    binaries=[],
    datas=datas,
    hiddenimports=hiddenimports,
    hookspath=[],
    hooksconfig={"matplotlib": {"backends": ["Agg"]}},
    runtime_hooks=[],
    excludes=cfg.EXCLUDED_MODULES,
    noarchive=False,
    optimize=0,
)

# Qt: only the modules in QT_MODULES, their plugins; no translations beyond English, no QML.
a.binaries, a.datas = bundle_extras.prune_toc(a.binaries, a.datas)
bundle_extras.remember(a.pure, a.binaries)

pyz = PYZ(a.pure)  # noqa: F821


def executable(name, console):
    return EXE(  # noqa: F821
        pyz,
        a.scripts,
        [],
        exclude_binaries=True,
        name=name,
        debug=False,
        bootloader_ignore_signals=False,
        strip=False,  # PyInstaller would strip every library, and that breaks patchelf-ed wheel libraries
        upx=False,
        console=console,
        icon=None,
        version=bundle_extras.windows_version_file(VERSION, PACKAGING / "windows") if IS_WIN else None,
        contents_directory=cfg.CONTENTS_DIRNAME,
    )


if IS_WIN:  # a windowed program for the Start menu and the case folders, a console one for the CLI
    executables = [executable(cfg.WINDOWS_GUI_EXE, False), executable(cfg.WINDOWS_CLI_EXE, True)]
else:  # one program: the command line, and the window when started without arguments
    executables = [executable(cfg.EXE_NAME, True)]

coll = COLLECT(  # noqa: F821
    *executables,
    a.binaries,
    a.datas,
    strip=False,
    upx=False,
    name=cfg.BUNDLE_DIRNAME,
)

# ---- what PyInstaller does not handle --------------------------------------------------------
bundle = Path(DISTPATH) / cfg.BUNDLE_DIRNAME  # noqa: F821
contents = bundle / cfg.CONTENTS_DIRNAME
if not IS_WIN:
    bundle_extras.strip_symbols(contents)
bundle_extras.add_cura_resources(contents / cfg.CURA_RESOURCES_REL)
engine_libs = bundle_extras.add_engine(contents / cfg.ENGINE_DIRNAME)
if IS_WIN:
    engine_libs += bundle_extras.add_mesa(contents / cfg.MESA_DIRNAME)
bundle_extras.write_licenses(contents, engine_libs)
bundle_extras.write_manifest(contents, VERSION, vtk_modules, engine_libs)
