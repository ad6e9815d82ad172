"""`python -m acetadesk` and the `acetadesk` console script: signal handling first (base/signals.py),
then the command line and its heavy imports."""

from acetadesk.base.signals import install_startup_handlers


def console_main() -> int:
    """Install the start-up signal handlers, then run the command line."""
    install_startup_handlers()
    from acetadesk.cli import main

    return main()


if __name__ == "__main__":
    raise SystemExit(console_main())
