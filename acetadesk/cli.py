"""The command line: parses arguments and hands each subcommand to its module in `commands/`."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from acetadesk.errors import AcetaDeskError

# Each module exposes `register(subparsers)`; adding a command group is one line here.
COMMAND_MODULES = (
    "acetadesk.commands.series_cmd",
    "acetadesk.commands.pipeline_cmds",
    "acetadesk.commands.printing_cmds",
    "acetadesk.commands.validation_cmds",
    "acetadesk.commands.app_cmds",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="acetadesk",
        description="CT of an acetabular fracture to a hollow, fracture-preserving 3D-printable shell.",
    )
    parser.add_argument("--version", action="store_true", help="print versions and exit")
    parser.add_argument("--self-test", action="store_true",
                        help="headless check: sample case, filter, slice; exit 0 when all work")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # command group not built yet
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        if args.version:
            from acetadesk.about import version_report

            print(version_report())
            return 0
        if args.self_test:
            from acetadesk.selftest import run_self_test

            return run_self_test()
        if args.command is None:
            from acetadesk.commands.app_cmds import open_window

            return open_window(sample=False)
        return int(args.func(args) or 0)
    except AcetaDeskError as exc:
        print(f"acetadesk: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("acetadesk: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
