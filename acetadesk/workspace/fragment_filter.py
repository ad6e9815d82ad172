"""The Filter step with fragments, without Qt: whether the next shell is one body per fragment, its
clearance, the bodies made (kept with the case as models fragment_<label>), their result text and
export (the run itself: `fragment_work`).

With fragments split in the Segment step (and not stale), "Make the shell" makes one watertight
shell per fragment, the clearance apart (`surface.fragment_shells.filter_fragments`); the union of
the bodies is the case's "shell" (printed in place), each body is the model `fragment_<label>` and
the report (names, colours, checks, gaps) is the case's filter report under "fragments". The user
may instead ask for one joined shell (`per_fragment = False`): the ordinary filter on the whole mask.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from acetadesk.base.errors import FilterError
from acetadesk.surface.fragment_shells import DEFAULT_CLEARANCE_MM, check_clearance
from acetadesk.tasks.fragment_filter_task import BODY_PREFIX, body_labels, body_name


@dataclass
class FragmentFilterSettings:
    """How the next shell treats the fragments (saved with the case in its ui_state)."""

    per_fragment: bool = True
    clearance_mm: float = DEFAULT_CLEARANCE_MM

    def set_clearance(self, mm: float) -> None:
        """A clearance the slicer keeps apart and the fragments survive (else a FilterError)."""
        check_clearance(float(mm))
        self.clearance_mm = float(mm)

    def to_json(self) -> dict:
        """Plain data for the case."""
        return {"per_fragment": self.per_fragment, "clearance_mm": self.clearance_mm}

    @classmethod
    def from_json(cls, d: dict | None) -> FragmentFilterSettings:
        """Back from `to_json` (a damaged value falls back to the default)."""
        d = d or {}
        out = cls(per_fragment=bool(d.get("per_fragment", True)))
        with contextlib.suppress(FilterError, TypeError, ValueError):
            out.set_clearance(float(d.get("clearance_mm", DEFAULT_CLEARANCE_MM)))
        return out


@dataclass
class Body:
    """One fragment's shell as the window shows it."""

    label: int
    name: str
    colour: tuple[int, int, int]
    mesh: Any
    watertight: bool | None
    own_area_share: float | None


def fragments_for_filter(ws) -> Any:
    """The `FragmentSet` the next filter run splits into bodies, or None (one joined shell): none
    split, only one, stale against the segmentation, or the user asked for one shell."""
    fs = ws.fragments.fragments
    if fs is None or fs.count < 2 or not ws.fragment_filter.per_fragment or ws.fragments.stale(ws.labelmap):
        return None
    return fs


def bodies(ws) -> list[Body]:
    """The bodies of the shell made from fragments ([] for a single shell or none)."""
    labels = body_labels(ws.models)
    report = ((ws.case.filter_report if ws.case is not None else None) or {}).get("fragments") or {}
    table = {int(b["label"]): b for b in report.get("bodies", [])}
    out = []
    for k in labels:
        info = table.get(k, {})
        checks = info.get("checks") or {}
        out.append(
            Body(
                k,
                str(info.get("name", f"fragment {k}")),
                tuple(int(v) for v in info.get("colour", (200, 200, 200))),  # type: ignore[arg-type]
                ws.models[body_name(k)],
                checks.get("watertight"),
                info.get("own_area_share"),
            )
        )
    return out


def result_text(report: dict) -> str:
    """What the Filter step says of a fragmented shell: the number of bodies, each watertight or not,
    the minimum gap between them and the clearance asked for."""
    frag = report.get("fragments") or {}
    parts = []
    for b in frag.get("bodies", []):
        checks = b.get("checks") or {}
        state = "watertight" if checks.get("watertight") else "NOT watertight"
        if checks.get("watertight") and not checks.get("printable", True):
            state += " (not printable)"
        parts.append(f"{b.get('name')}: {state}, {b.get('volume_mm3', 0) / 1000:.1f}\u00a0cm³")
    gap = frag.get("min_gap_mm")
    clearance = frag.get("clearance_mm", DEFAULT_CLEARANCE_MM)
    gap_text = (
        f"smallest gap between bodies {gap:.2f}\u00a0mm" if gap is not None else "no bodies within 5 mm"
    )
    verdict = "" if gap is None or gap >= clearance - 1e-6 else " (closer than the clearance)"
    return (
        f"{len(parts)} bodies, one per fragment: " + "; ".join(parts) + f". {gap_text}{verdict}; "
        f"clearance {clearance:.2f}\u00a0mm."
    )


def stale_body_entries(case_models: dict, models: dict) -> list[str]:
    """Saved fragment bodies that the new models no longer have (a new shell replaced them)."""
    return [k for k in case_models if k.startswith(BODY_PREFIX) and k not in models]


@dataclass
class _ShellBody:
    label: int
    name: str
    colour: tuple[int, int, int]
    shell: Any


@dataclass
class _Bodies:
    """The made bodies in the shape `fragment_shells.write_fragment_models` writes."""

    bodies: list[_ShellBody]
    union: Any

    def combined(self) -> Any:
        return self.union


def export_bodies(ws, path: str | Path) -> list[Path]:
    """Write the bodies the user exports: `x.stl` one STL holding every body and one per fragment
    beside it (x_1_main-fragment.stl ...); `x.3mf` one named, coloured object per fragment; a
    folder (no suffix) one STL per fragment in it. Names are the fragments' (no patient data)."""
    made = bodies(ws)
    if not made:
        raise FilterError(
            "There are no fragment bodies yet: split the bone in the Segment step, then make the shell."
        )
    return write_bodies([(b.label, b.name, b.colour, b.mesh) for b in made], ws.models["shell"], path)


def write_bodies(
    entries: list[tuple[int, str, tuple[int, int, int], Any]], union: Any, path: str | Path
) -> list[Path]:
    """Write bodies given as (label, name, colour, mesh) and their union as `export_bodies` says."""
    from acetadesk.base.files_atomic import check_writable
    from acetadesk.surface.fragment_shells import body_paths, write_fragment_models
    from acetadesk.surface.mesh_files import write_model

    shells = _Bodies([_ShellBody(*entry) for entry in entries], union)
    path = Path(path)
    if path.suffix.lower() in (".stl", ".3mf"):
        check_writable(path)
        return write_fragment_models(shells, path)  # type: ignore[arg-type]
    path.mkdir(parents=True, exist_ok=True)
    targets = body_paths(path / "fragment.stl", shells.bodies)  # type: ignore[arg-type]
    check_writable(targets[0])
    return [write_model(b.shell, t) for b, t in zip(shells.bodies, targets, strict=True)]
