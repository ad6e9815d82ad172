"""A stand-in for CuraEngine in tests that count engine runs: `slicer.slice_placed` monkeypatched."""

from __future__ import annotations

from pathlib import Path

from acetadesk.printing.slicing.slicer import SliceResult


class FakeEngine:
    """Stands in for `slicer.slice_placed`: writes a G-code stub, answers a time from the pose height."""

    def __init__(self, seconds_for_height) -> None:
        self.seconds_for_height = seconds_for_height
        self.runs: list[dict] = []

    def __call__(self, placed, out, resolved, *, model_name, task=None, **_kw) -> SliceResult:
        height = float(placed.size_mm[2])
        self.runs.append({"triangles": len(placed.mesh.faces), "height": round(height, 3)})
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(";FLAVOR:Marlin\n")
        return SliceResult(
            model=model_name,
            gcode_path=Path(out),
            print_time_s=float(self.seconds_for_height(height)),
            filament_mm=1000.0 + height,
            filament_mm3=(1000.0 + height) * 6.4,
            layer_count=int(height / 0.2),
            flavor="marlin",
            orientation=placed.orientation.label,
            size_mm=placed.size_mm,
            engine_seconds=0.1,
            engine_version="fake",
            support_filament_mm=0.0,
            triangles=len(placed.mesh.faces),
        )
