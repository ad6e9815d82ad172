"""`python -m acetadesk` runs the command line (signal handling first: see base/signals.py)."""

from acetadesk.base.signals import install_startup_handlers

install_startup_handlers()

from acetadesk.cli import main  # noqa: E402

raise SystemExit(main())
