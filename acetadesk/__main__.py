"""`python -m acetadesk` runs the command line."""

from acetadesk.cli import main

raise SystemExit(main())
