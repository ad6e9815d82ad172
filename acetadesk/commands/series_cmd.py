"""`acetadesk series PATH`: list the DICOM series under a folder and whether each is usable."""

from __future__ import annotations

import argparse
from pathlib import Path

from acetadesk.base.errors import LoadError
from acetadesk.imaging.dicom import SeriesInfo, scan_folder


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `series` subcommand."""
    p = subparsers.add_parser(
        "series",
        help="list the DICOM series found under a folder",
        description="List the DICOM series under PATH (searched "
        "recursively): index, modality, description, images, spacing, "
        "and whether each is a usable CT volume.",
    )
    p.add_argument("path", metavar="PATH", help="a DICOM folder (a volume file needs no listing)")
    p.add_argument(
        "--show-patient",
        action="store_true",
        help="also print the patient's name and ID (on the screen only)",
    )
    p.set_defaults(func=run)


def _spacing(s: SeriesInfo) -> str:
    if s.pixel_spacing is None:
        return "-"
    dx, dy = s.pixel_spacing
    step = f" x {s.slice_step:.2f}" if s.slice_step is not None else ""
    return f"{dx:.3f} x {dy:.3f}{step}"


def _folder(s: SeriesInfo, root: Path | None) -> str:
    parent = s.files[0].parent if s.files else None
    if parent is None or root is None:
        return "."
    try:
        return str(parent.relative_to(root)) or "."
    except ValueError:
        return str(parent)


def format_listing(series: list[SeriesInfo], show_patient: bool = False, root: Path | None = None) -> str:
    """The table printed by `acetadesk series`."""
    rows = [("#", "series", "modality", "description", "images", "spacing mm", "folder", "usable")]
    for i, s in enumerate(series):
        if s.not_ct_reason:  # PET, MR, NM...: values are not Hounsfield units
            state = f"no: {s.not_ct_reason}"
        elif s.is_volume:
            state = "yes" + (f" ({'; '.join(w.split(':')[0] for w in s.warnings)})" if s.warnings else "")
        else:
            state = f"no: {s.reason}"
        desc = s.description or "(no description)"
        if s.part:
            desc += f" [{s.part}]"
        number = str(s.series_number) if s.series_number is not None else "-"
        rows.append(
            (str(i), number, s.modality or "?", desc, str(s.n_images), _spacing(s), _folder(s, root), state)
        )
    last = len(rows[0]) - 1
    widths = [max(len(r[c]) for r in rows) for c in range(last)]
    lines = ["  ".join(r[c].ljust(widths[c]) for c in range(last)) + "  " + r[last] for r in rows]
    if show_patient:
        seen = []
        for s in series:
            who = (s.patient.name, s.patient.patient_id)
            if who not in seen:
                seen.append(who)
        lines.append("")
        lines += [f"patient: {name or '(no name)'}  ID: {pid or '(none)'}" for name, pid in seen]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """List the series; exit 0 when at least one DICOM series was found."""
    folder = Path(args.path).expanduser()
    if not folder.exists():
        raise LoadError(f"No such folder: {folder}. Check the path.")
    if not folder.is_dir():
        from acetadesk.imaging.files import volume_suffix

        if volume_suffix(folder):
            raise LoadError(
                f"{folder.name} is a volume file, not a DICOM folder: it holds one volume "
                f"and no series to list. Open it directly with `acetadesk filter {folder}` "
                "or in the window."
            )
        raise LoadError(
            f"{folder.name} is a file: give the folder that holds the DICOM series "
            f"(e.g. {folder.resolve().parent})."
        )
    scan = scan_folder(folder)
    if scan.denied:
        from acetadesk.base.files_atomic import permission_message

        more = f" (and {len(scan.denied) - 1} more)" if len(scan.denied) > 1 else ""
        raise LoadError(permission_message(scan.denied[0]) + more)
    if not scan.series:
        raise LoadError(
            f"No DICOM series under {folder} ({scan.files_seen} files, "
            f"{scan.non_dicom} not DICOM, {len(scan.unreadable)} damaged)."
        )
    usable = sum(s.is_ct_volume for s in scan.series)
    print(
        f"{len(scan.series)} series under {folder} ({usable} usable CT volume{'s' if usable != 1 else ''}):"
    )
    print(format_listing(scan.series, args.show_patient, folder))
    if scan.unreadable:
        print(f"{len(scan.unreadable)} damaged DICOM files skipped, e.g. {scan.unreadable[0].name}")
    return 0
