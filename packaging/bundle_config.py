"""What goes into the AcetaDesk bundle, in one place: read by `acetadesk.spec`, `build_linux.sh` and
`tests/packaging/`. Plain Python with no PyInstaller import, so the tests can check it without a build.

Layout of the one-folder bundle (PyInstaller 6; `_internal/` is `sys._MEIPASS`):

    AcetaDesk/
      acetadesk                  the program (Windows: AcetaDesk.exe windowed, acetadesk-cli.exe console)
      NOTICE.md                  licences of everything bundled (also in _internal/)
      _internal/
        resources/printers/      AcetaDesk's printer profiles
        resources/cura/          Cura 4.13 definitions, extruders, variants, qualities, materials
        engine/CuraEngine        the slicer (a separate process; RPATH $ORIGIN/lib)
        engine/lib/              its shared libraries (libArcus, libprotobuf, libpolyclipping, ...)
        mesa/                    Windows only: Mesa's software opengl32.dll (llvmpipe)
        licenses/                licence texts (per Python distribution, CuraEngine and its libraries)
        bundle-manifest.json     version, distributions, VTK modules, engine libraries (written by the build)
        ...                      Python, Qt, VTK and the other libraries
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGING = Path(__file__).resolve().parent
ROOT = PACKAGING.parent

APP_NAME = "AcetaDesk"
EXE_NAME = "acetadesk"
"""The program on Linux: the command line, and the window when started without arguments."""
WINDOWS_GUI_EXE = "AcetaDesk"
"""Windows: the windowed executable (no console): Start menu, opening a case; ``acetadesk gui [PATH]``."""
WINDOWS_CLI_EXE = "acetadesk-cli"
"""Windows: the console executable, the full command line (``acetadesk-cli --self-test``)."""
MESA_DIRNAME = "mesa"
"""Windows: `_internal/mesa/opengl32.dll` (Mesa llvmpipe), the software OpenGL (packaging/entry.py)."""

BUNDLE_DIRNAME = APP_NAME
CONTENTS_DIRNAME = "_internal"
ENGINE_DIRNAME = "engine"
"""`<bundle>/_internal/engine/CuraEngine`: where `acetadesk.printing.slicing.engine.bundled_engine` looks."""
CURA_RESOURCES_REL = "resources/cura"
"""Below `_internal/`: where `acetadesk.printing.slicing.cura_resources.candidate_dirs` looks in a bundle."""


def read_version(init: Path | None = None) -> str:
    """`acetadesk.__version__`, read from `acetadesk/__init__.py` without importing the package."""
    init = init or ROOT / "acetadesk" / "__init__.py"
    tree = ast.parse(init.read_text(encoding="utf-8"))
    for node in tree.body:
        names = [getattr(t, "id", None) for t in node.targets] if isinstance(node, ast.Assign) else []
        if "__version__" in names:
            value = ast.literal_eval(node.value)
            if not re.fullmatch(r"\d+(\.\d+){1,3}([.-]?\w+)?", value):
                raise ValueError(f"__version__ {value!r} is not a release number")
            return value
    raise ValueError(f"no __version__ in {init}")


def windows_version_tuple(version: str) -> tuple[int, int, int, int]:
    """`0.1.0` -> (0, 1, 0, 0) for the Windows version resource and the installer's VersionInfoVersion."""
    numbers = [int(n) for n in re.findall(r"\d+", version)[:4]]
    return tuple([*numbers, 0, 0, 0, 0][:4])  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------------
# Python side

HIDDEN_IMPORTS = [
    # subcommand modules are imported by name in acetadesk.cli: not visible to the import scan
    "acetadesk.commands.series_cmd",
    "acetadesk.commands.pipeline_cmds",
    "acetadesk.commands.printing_cmds",
    "acetadesk.commands.validation_cmds",
    "acetadesk.commands.pacs_cmds",
    "acetadesk.commands.app_cmds",
    "acetadesk.ui.app",
    # pydicom's decoders find the pylibjpeg plugin (JPEG 2000) through entry points, and GDCM
    # (JPEG, JPEG lossless, JPEG-LS) by import
    "openjpeg",
    "gdcm",
    "pydicom.pixels.decoders.pylibjpeg",
    "pydicom.pixels.decoders.gdcm",
    "pydicom.pixels.decoders.pillow",
    "pydicom.pixels.decoders.rle",
    # Cython modules that import each other from C (invisible to the import scan)
    "embreex.rtcore",
    "embreex.rtcore_scene",
    "embreex.mesh_construction",
    # pyvistaqt picks its Qt binding at run time
    "qtpy",
    "PySide6.QtOpenGL",
    "PySide6.QtOpenGLWidgets",
]
"""Imported by name at run time; `acetadesk.*` strings named in the source are added by the spec."""

METADATA_DISTRIBUTIONS = [
    # importlib.metadata is asked at run time: entry points (pylibjpeg's plugins) or versions,
    # which the about box, qtpy, pyvista, trimesh, scooby and pynetdicom (at its import) read
    "acetadesk",
    "pylibjpeg",
    "pylibjpeg-openjpeg",
    "python-gdcm",
    "pydicom",
    "pynetdicom",  # its __init__ asks importlib.metadata for its own version
    "numpy",
    "pyvista",
    "trimesh",
    "PySide6-Essentials",
    "shiboken6",
    "vtk",
    "SimpleITK",
    "QtPy",
    "scooby",
    "matplotlib",
    "scipy",
]

QT_MODULES = ["QtCore", "QtGui", "QtWidgets", "QtOpenGL", "QtOpenGLWidgets", "QtSvg"]
"""PySide6 modules the program uses (QtSvg: pyqtgraph's icons and exporters)."""

# `vtk` itself is not excluded: the spec puts packaging/shims/ first on the search path, so the
# analysis takes packaging/shims/vtk.py (the stock names from the bundled VTK modules only) for it.

EXCLUDED_MODULES = [
    # Qt we do not use (PySide6-Essentials still ships QML/Quick, designer, help, test, ...)
    "PySide6.QtQml",
    "PySide6.QtQuick",
    "PySide6.QtQuickWidgets",
    "PySide6.QtQuickControls2",
    "PySide6.QtQuickTest",
    "PySide6.QtNetwork",
    "PySide6.QtTest",
    "PySide6.QtSql",
    "PySide6.QtDBus",
    "PySide6.QtDesigner",
    "PySide6.QtHelp",
    "PySide6.QtUiTools",
    "PySide6.QtXml",
    "PySide6.QtConcurrent",
    "PySide6.QtPrintSupport",
    "PySide6.QtSvgWidgets",
    "PySide6.QtWebEngineCore",
    "PySide6.QtWebEngineWidgets",
    "PySide6.Qt3DCore",
    "PySide6.QtMultimedia",
    "PySide6.QtCharts",
    "PySide6.QtDataVisualization",
    "PyQt5",
    "PyQt6",
    "PySide2",
    "shiboken2",
    # development tools of the venv: pyvista imports its mypy plugin whenever mypy can be found,
    # and a half-collected mypy (its compiled mypyc module missing) stops the program at start-up
    "mypy",
    "mypyc",
    "mypy_extensions",
    "importlinter",
    "grimp",
    "pytest",
    "_pytest",
    "yaml",  # PyYAML: the tests of the Windows workflow read it; optional in trimesh
    "_yaml",
    # optional imports of our dependencies that the program never reaches
    "tkinter",
    "_tkinter",
    "matplotlib.backends._backend_tk",
    "matplotlib.backends.backend_tkagg",
    "matplotlib.backends.backend_qtagg",
    "matplotlib.backends.backend_qt",
    "IPython",
    "jupyter_client",
    "ipywidgets",
    "trame",
    "trame_vtk",
    "pyvista.trame",
    "pyvista.demos",
    "pyvista.examples",
    "imageio",
    "imageio_ffmpeg",
    "meshio",
    "skimage",
    "sklearn",
    "pandas",
    "sympy",
    "numba",
    "cupy",
    "torch",
    "dask",
    "h5py",
    "netCDF4",
    "pyglet",
    "shapely",
    "mapbox_earcut",
    "xxhash",
    "jsonschema",
    "svg.path",
    "pycollada",
    "cascadio",
    "vhacdx",
    "openctm",
    "requests",
    "httpx",
    "cyclopts",
    "rich",
    "pygments",
    "docutils",
    "pytest",
    "_pytest",
    "yaml",  # PyYAML: the tests of the Windows workflow read it; optional in trimesh
    "_yaml",
    "setuptools",
    "pip",
    "wheel",
    "distutils",
    "lib2to3",
    "pydoc_data",
    "test",
    "idlelib",
    "ensurepip",
    "venv",
    # libigl's optional parts: AcetaDesk calls only igl.AABB, igl.signed_distance and
    # igl.fast_winding_number (pyigl_core). igl.copyleft carries CGAL (GPL) and TetGen (AGPL),
    # igl.triangle Shewchuk's Triangle (no commercial use): they must never ride along
    "igl.copyleft",
    "igl.triangle",
    "igl.embree",
    "igl.cycodebase",
    "igl.spectra",
    # GPL-licensed parts of the standard library a GUI program does not use
    "readline",
    "dbm.gnu",
    "_gdbm",
]
"""Never bundled. Each is either replaced, an alternative binding, or unreachable from AcetaDesk's
code paths (the packaging tests keep the list honest: no acetadesk module imports any of them)."""

STRIP_SYMBOLS = ["vtkmodules/*.so", "libpython3*.so*", "python3*/lib-dynload/*.so"]
"""Libraries whose symbol tables (.symtab, not the dynamic symbols) are stripped on Linux: VTK's and the
Python build's own, which are not stripped upstream (-90 MB). Wheel libraries repaired by auditwheel
(numpy.libs, scipy.libs, ...) are left alone: stripping a patchelf-ed library breaks its loading."""

# Directories and files dropped from the collected data (tests, examples, type stubs, headers).
DATA_EXCLUDE_PATTERNS = [
    "**/tests/**",
    "**/test/**",
    "**/testing/**",
    "**/examples/**",
    "**/*.pyi",
    "**/include/**",
    "**/*.h",
    "**/*.hpp",
    "**/*.pxd",
    "**/*.a",
    "**/*.cmake",
]

# --------------------------------------------------------------------------------------------------
# VTK: the stock `vtk` module imports all ~150 VTK modules (565 MB here). The bundle carries the
# modules PyVista maps its classes to, the modules pyvistaqt and PyVista import for their side
# effects (object factories), and the modules defining every `vtk.<name>` AcetaDesk uses; the shim
# `vtk` loads exactly those, in the stock order.

VTK_SIDE_EFFECT_MODULES = [
    "vtkRenderingOpenGL2",
    "vtkRenderingContextOpenGL2",
    "vtkRenderingVolumeOpenGL2",
    "vtkRenderingFreeType",
    "vtkRenderingMatplotlib",
    "vtkInteractionStyle",
    "vtkRenderingUI",
    "vtkPythonContext2D",
]

VTK_ACETADESK_MODULES = [
    # every `vtk.<name>` in acetadesk/ is defined in one of these (tests/packaging checks it) ...
    "vtkCommonCore",
    "vtkCommonDataModel",
    "vtkFiltersCore",
    "vtkFiltersModeling",
    "vtkImagingStencil",
    "vtkInteractionStyle",
    "vtkRenderingCore",
    # ... and pv.read/save of the mesh formats AcetaDesk opens (STL, OBJ, PLY, VTP, VTK)
    "vtkIOGeometry",
    "vtkIOPLY",
    "vtkIOXML",
    "vtkIOLegacy",
]

VTK_DROPPED_MODULES = [
    # in PyVista's class map, but only for readers/writers of formats AcetaDesk never opens (it reads
    # and writes STL, OBJ, PLY, VTP, VTK, 3MF: acetadesk.surface.mesh.MESH_SUFFIXES) and for
    # chemistry, parallel and exporter features it never calls
    "vtkIOCGNSReader",
    "vtkIOEnSight",
    "vtkIOExodus",
    "vtkIOParallelExodus",
    "vtkIOFLUENTCFF",
    "vtkIOHDF",
    "vtkIOXdmf2",
    "vtkIOMINC",
    "vtkIOSegY",
    "vtkIOChemistry",
    "vtkDomainsChemistry",
    "vtkIOInfovis",
    "vtkIOExportGL2PS",
    "vtkIOImport",
    "vtkIOExport",
    "vtkIOParallel",
    "vtkIOParallelXML",
    "vtkFiltersParallelDIY2",
    "vtkParallelCore",
    "vtkFiltersParallel",
]


def pyvista_vtk_modules() -> list[str]:
    """The VTK modules PyVista's lazy class map (`pyvista._vtk`) points to, read from its source."""
    import importlib.util

    spec = importlib.util.find_spec("pyvista")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("pyvista is not installed")
    source = Path(next(iter(spec.submodule_search_locations))) / "_vtk.py"
    tree = ast.parse(source.read_text(encoding="utf-8"))
    modules: list[str] = []
    for node in tree.body:
        if isinstance(node, ast.AnnAssign):
            target = node.target
        elif isinstance(node, ast.Assign):
            target = node.targets[0]
        else:
            continue
        is_map = isinstance(target, ast.Name) and target.id.endswith("_MODULES")
        if is_map and isinstance(node.value, ast.Dict):
            modules += [
                k.value for k in node.value.keys if isinstance(k, ast.Constant) and k.value.startswith("vtk")
            ]
    for call in ast.walk(tree):  # _import_from('vtkPythonContext2D', ...) in the special loaders
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "_import_from" and call.args:
            first = call.args[0]
            if isinstance(first, ast.Constant) and str(first.value).startswith("vtk"):
                modules.append(first.value)
    return list(dict.fromkeys(modules))


def stock_vtk_order() -> list[str]:
    """The VTK modules in the order the stock `vtk` module imports them."""
    import importlib.util

    spec = importlib.util.find_spec("vtkmodules")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("vtk is not installed")
    all_py = Path(next(iter(spec.submodule_search_locations))) / "all.py"
    return re.findall(r"^from \.(vtk\w+) import \*", all_py.read_text(encoding="utf-8"), re.MULTILINE)


def vtk_modules() -> list[str]:
    """The VTK modules the bundle carries, in the stock import order."""
    wanted = set(pyvista_vtk_modules()) | set(VTK_SIDE_EFFECT_MODULES) | set(VTK_ACETADESK_MODULES)
    wanted -= set(VTK_DROPPED_MODULES)
    order = stock_vtk_order()
    missing = wanted - set(order)
    # a module of PyVista's map that this VTK build does not have is skipped, as PyVista does
    return [m for m in order if m in wanted] + sorted(m for m in missing if m in VTK_ACETADESK_MODULES)


# --------------------------------------------------------------------------------------------------
# CuraEngine (Linux): Debian's /usr/bin/CuraEngine 4.13 and the libraries `ldd` finds for it that
# are not part of the C library (which every Linux has and which must match the kernel's loader).

ENGINE_SOURCE = "/usr/bin/CuraEngine"
ENGINE_SYSTEM_LIBS = re.compile(
    r"^(linux-vdso|ld-linux|libc\.so|libm\.so|libdl\.so|libpthread\.so|"
    r"librt\.so|libresolv\.so)"
)
"""Libraries left to the system (glibc). Everything else `ldd` lists is copied into engine/lib."""

ENGINE_DEBIAN_PACKAGES = [
    "cura-engine",
    "libarcus3",
    "libprotobuf32",
    "libpolyclipping22",
    "libgomp1",
    "libstdc++6",
    "libgcc-s1",
    "zlib1g",
]
"""The Debian packages the engine and its libraries come from (their copyright files go to licenses/)."""
