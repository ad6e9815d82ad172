"""Versions of AcetaDesk and of the libraries and engine it runs on."""

from __future__ import annotations

from importlib import metadata

from acetadesk import __version__


def _dist_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def versions() -> dict[str, str]:
    """Name -> version for the program, its main libraries and the slicing engine."""
    out = {"AcetaDesk": __version__}
    try:
        import vtk

        out["VTK"] = vtk.vtkVersion.GetVTKVersion()
    except ImportError:
        out["VTK"] = "not installed"
    try:
        import SimpleITK as sitk

        out["SimpleITK"] = sitk.Version_VersionString()
    except ImportError:
        out["SimpleITK"] = "not installed"
    out["Qt (PySide6)"] = _dist_version("PySide6-Essentials")
    for name in ("numpy", "pyvista", "pydicom", "pynetdicom", "trimesh"):
        out[name] = _dist_version(name)
    try:
        from acetadesk.printing.slicing.engine import engine_version

        out["CuraEngine"] = engine_version()
    except Exception as exc:  # the engine is optional for the report
        out["CuraEngine"] = f"not found ({exc})"
    return out


def version_report() -> str:
    """A multi-line, human-readable version report."""
    return "\n".join(f"{k}: {v}" for k, v in versions().items())
