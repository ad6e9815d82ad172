"""`vtk` inside the AcetaDesk bundle: the stock module's names, from the VTK modules the bundle carries.

The stock `vtk` module (``from vtkmodules.all import *``) imports every one of VTK's ~150 modules, so
a bundle would have to carry all of them (565 MB) for ``import vtk`` to work. This module imports
every VTK module that is present next to `vtkmodules` (the bundle carries the ones listed in
`packaging/bundle_config.py`), in the stock order, and exposes their names the same way; outside a
bundle, where every module is present, it is the stock module. Like the stock module it loads them
eagerly, so every object factory (OpenGL2 mappers, FreeType text, ...) is registered as before.
"""

import importlib
import importlib.machinery
import os

import vtkmodules as _vtk_package

# The stock import order (vtkmodules/all.py); modules that are not here come after, sorted.
_STOCK_ORDER = [
    "CommonCore",
    "WebCore",
    "CommonMath",
    "CommonTransforms",
    "CommonDataModel",
    "CommonExecutionModel",
    "IOCore",
    "ImagingCore",
    "IOImage",
    "IOXMLParser",
    "IOXML",
    "CommonMisc",
    "FiltersCore",
    "RenderingCore",
    "RenderingContext2D",
    "RenderingFreeType",
    "RenderingSceneGraph",
    "RenderingVtkJS",
    "IOExport",
    "WebGLExporter",
    "FiltersGeneral",
    "ChartsCore",
    "InteractionStyle",
    "FiltersSources",
    "InteractionWidgets",
    "ViewsCore",
    "ViewsInfovis",
    "CommonComputationalGeometry",
    "CommonSystem",
    "FiltersCellGrid",
    "IOCellGrid",
    "IOLegacy",
    "DomainsChemistry",
    "RenderingHyperTreeGrid",
    "RenderingLabel",
    "RenderingUI",
    "RenderingOpenGL2",
    "RenderingContextOpenGL2",
    "RenderingVolume",
    "ImagingMath",
    "RenderingVolumeOpenGL2",
    "ViewsContext2D",
]


def _present(path) -> list[str]:
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    found = set()
    for folder in path:
        for name in os.listdir(folder):
            if name.startswith("vtk") and name.endswith(suffixes):
                found.add(name.split(".", 1)[0])
    order = {f"vtk{m}": i for i, m in enumerate(_STOCK_ORDER)}
    return sorted(found, key=lambda m: (order.get(m, len(order)), m))


MODULES = tuple(_present(_vtk_package.__path__))
"""The VTK modules this `vtk` exposes, in import order."""

for _name in MODULES:
    _module = importlib.import_module(f"vtkmodules.{_name}")
    _public = getattr(_module, "__all__", None) or [k for k in vars(_module) if not k.startswith("_")]
    globals().update({k: getattr(_module, k) for k in _public})

from vtkmodules.util.misc import calldata_type  # noqa: E402, F401
from vtkmodules.util.vtkConstants import vtkImageScalarTypeNameMacro  # noqa: E402, F401
from vtkmodules.util.vtkVariant import *  # noqa: E402, F403

# clone parts of vtkmodules to make this look like a package (vtk.util.numpy_support, ...)
__path__ = _vtk_package.__path__
__version__ = _vtk_package.__version__
del _vtk_package, _name, _module, _public
