"""The command line: parses arguments and hands each subcommand to its module in `commands/`."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys

from acetadesk.base.errors import AcetaDeskError
from acetadesk.base.signals import (
    INTERRUPTED_STATUS,
    TERMINATED_STATUS,
    Terminated,
    install_run_handlers,
    install_startup_handlers,
    restore_handlers,
)

SIGPIPE_STATUS = 141
"""Exit status when stdout's reader closed early: 128 + SIGPIPE (13), what a shell reports for
`cat` or `yes` in the same place."""

# Each module exposes `register(subparsers)`; adding a command group is one line here.
COMMAND_MODULES = (
    "acetadesk.commands.series_cmd",
    "acetadesk.commands.pipeline_cmds",
    "acetadesk.commands.separate_cmd",
    "acetadesk.commands.reduce_cmd",
    "acetadesk.commands.fragments_cmd",
    "acetadesk.commands.printing_cmds",
    "acetadesk.commands.validation_cmds",
    "acetadesk.commands.pacs_cmds",
    "acetadesk.commands.app_cmds",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="acetadesk",
        description="CT of an acetabular fracture to a hollow, fracture-preserving 3D-printable shell.",
    )
    parser.add_argument("--version", action="store_true", help="print versions and exit")
    parser.add_argument(
        "--self-test",
        action="store_true",
        help="headless check: sample case, filter, slice; exit 0 when all work",
    )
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
    previous = install_startup_handlers()
    try:
        return _main(argv)
    finally:
        restore_handlers(previous)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    _route_library_logs()
    if args.command is None and not (args.version or args.self_test):
        restore_handlers({signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL})
    else:
        install_run_handlers()
    try:
        status = _run(args)
    except BrokenPipeError:
        if not _stdout_gone():
            raise  # some other pipe (a child process, a socket): a real error
        return _stdout_closed()
    except AcetaDeskError as exc:
        print(f"acetadesk: {exc}", file=sys.stderr)
        status = 2
    except KeyboardInterrupt:
        print("acetadesk: interrupted (partial output files removed)", file=sys.stderr)
        status = INTERRUPTED_STATUS
    except Terminated:
        print("acetadesk: terminated (partial output files removed)", file=sys.stderr)
        status = TERMINATED_STATUS
    try:
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's flush at exit
    except BrokenPipeError:
        _stdout_closed()
        return status or SIGPIPE_STATUS
    return status


def _run(args: argparse.Namespace) -> int:
    """The command the arguments name; its exit status."""
    if args.version:
        from acetadesk.tasks.about import version_report

        print(version_report())
        return 0
    if args.self_test:
        from acetadesk.commands.selftest import run_self_test

        return run_self_test()
    if args.command is None:
        from acetadesk.commands.app_cmds import open_window

        return open_window(sample=False)
    return int(args.func(args) or 0)


def cli_log_file():
    """The command line's log file (library messages; no patient data), or None if unwritable."""
    from acetadesk.base.paths import user_data_dir

    try:
        folder = user_data_dir() / "logs"
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return folder / "acetadesk-cli.log"


_library_handler: logging.Handler | None = None


def _route_library_logs() -> None:
    """pydicom's and ITK's messages go to the log file, never to the user's terminal."""
    global _library_handler
    from acetadesk.base.library_logs import route_library_logs

    if _library_handler is None:
        path = cli_log_file()
        if path is not None:
            _library_handler = logging.FileHandler(path, delay=True, encoding="utf-8")
            _library_handler.setFormatter(
                logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
            )
        else:
            _library_handler = logging.NullHandler()
        itk = logging.getLogger("acetadesk.itk")
        itk.propagate = False
        itk.addHandler(_library_handler)
    route_library_logs(_library_handler)


def _stdout_gone() -> bool:
    """Whether stdout is a pipe or socket whose reader has gone (where poll() can tell)."""
    try:
        import select

        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(event & (select.POLLERR | select.POLLHUP) for _, event in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll() (Windows), or stdout is no file
        return True


def _stdout_closed() -> int:
    """The reader of our output went away (``acetadesk jobs --json | head -1``): stop quietly.

    What is still buffered cannot be written; stdout is pointed at the null device so that the
    interpreter's flush at exit does not raise again. The status is the shell's for a process
    ended by SIGPIPE (128 + 13), as for other Unix tools.
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (AttributeError, OSError, ValueError):  # stdout is not a file (tests, embedding)
        pass
    return SIGPIPE_STATUS


if __name__ == "__main__":
    raise SystemExit(main())
