"""Size of a built bundle by component, as a Markdown table (docs/packaging.md holds the last one).

.venv/bin/python packaging/size_report.py [dist/AcetaDesk]
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

# (component, pattern on the path below _internal/); the first match wins
COMPONENTS = [
    ("VTK (58 of 154 modules, symbols stripped)", r"^vtkmodules/"),
    ("SimpleITK (ITK, GDCM)", r"^SimpleITK/"),
    ("Qt 6 + PySide6 (Core, Gui, Widgets, OpenGL, Svg; ICU)", r"^(PySide6|shiboken6)/"),
    ("NumPy + OpenBLAS", r"^numpy(\.libs)?/"),
    ("SciPy + OpenBLAS", r"^scipy(\.libs)?/"),
    ("Embree 4 + TBB (embreex)", r"^embreex(\.libs)?/"),
    ("matplotlib (Agg, fonts)", r"^(matplotlib|mpl_toolkits)(\.libs)?/|^contourpy|^kiwisolver|^fontTools"),
    ("Pillow", r"^(PIL|pillow\.libs)/"),
    ("DICOM decoders (OpenJPEG, GDCM)", r"^(_openjpeg|_gdcm)|^(openjpeg|pylibjpeg|gdcm)/|^gdcm"),
    (
        "libigl, manifold3d, rtree, lxml, fast_simplification",
        r"^(igl|manifold3d|rtree|rtree\.libs|lxml|fast_simplification)",
    ),
    ("CuraEngine 4.13 + its libraries", r"^engine/"),
    ("Cura 4.13 definitions and materials", r"^resources/cura/"),
    ("AcetaDesk resources (printer profile)", r"^resources/"),
    ("Licence texts", r"^licenses/|NOTICE"),
    (
        "Python 3.11 (libpython, extension modules, base library)",
        r"^(libpython|python3\.\d+/|base_library\.zip)",
    ),
]


def report(bundle: Path) -> str:
    """The table: component, MB, share."""
    contents = bundle / "_internal"
    manifest = json.loads((contents / "bundle-manifest.json").read_text(encoding="utf-8"))
    system = {Path(e["file"]).name for e in manifest.get("system_libraries", [])}
    sizes: dict[str, int] = defaultdict(int)
    for path in bundle.rglob("*"):
        if not path.is_file() or path.is_symlink():
            continue
        size = path.stat().st_size
        if path.parent == bundle and path.name != "NOTICE.md":
            sizes["the program (bootloader + all Python modules, PYZ)"] += size
            continue
        rel = path.relative_to(contents).as_posix() if contents in path.parents else path.name
        for name, pattern in COMPONENTS:
            if re.search(pattern, rel):
                sizes[name] += size
                break
        else:
            if "/" not in rel and rel in system:
                sizes["system libraries from the build machine (X11/XCB, glib, OpenSSL, ...)"] += size
            else:
                sizes["other (smaller packages' extension modules, metadata)"] += size
    total = sum(sizes.values())
    lines = ["| component | MB | share |", "|---|---:|---:|"]
    for name, size in sorted(sizes.items(), key=lambda kv: -kv[1]):
        lines.append(f"| {name} | {size / 1e6:.0f} | {100 * size / total:.0f}% |")
    lines.append(f"| **total** | **{total / 1e6:.0f}** | |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(Path(sys.argv[1] if len(sys.argv) > 1 else "dist/AcetaDesk")))
