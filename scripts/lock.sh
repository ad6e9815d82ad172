#!/usr/bin/env bash
# Write constraints.txt: the exact versions of every package in .venv, the set the tests passed with.
# scripts/setup.sh installs with `-c constraints.txt`, so a fresh set-up gets these versions.
set -euo pipefail
cd "$(dirname "$0")/.."
{
  echo "# The versions the test suite passed with (scripts/lock.sh writes this file from .venv)."
  echo "# scripts/setup.sh installs with -c constraints.txt. Refresh: make lock"
  .venv/bin/python -m pip freeze --exclude-editable --all | grep -vE '^(pip|setuptools|wheel)==' | LC_ALL=C sort -f
} > constraints.txt
echo "lock: wrote constraints.txt ($(grep -vc '^#' constraints.txt) packages)"
