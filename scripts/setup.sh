#!/usr/bin/env bash
# Set up AcetaDesk on a fresh Debian/Ubuntu machine: system packages (when root), a .venv at the
# repository root with the project installed, and Cura's printer definitions in the user's data folder.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(python3 python3-venv python3-dev cura-engine xvfb xauth libgl1 libegl1 libglu1-mesa
  libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 libxcb-image0 libxcb-render-util0
  libxcb-xinerama0 libxcb-shape0 libxcb-randr0 libxrender1 libxi6 libdbus-1-3 libfontconfig1 fonts-dejavu-core
  orthanc dcmtk)
# orthanc and dcmtk are the independent DICOM peers of the PACS tests (tests/pacs): the tests start
# their own Orthanc on loopback ports; the Debian service that the package installs is stopped.

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "setup: installing system packages: ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    if [[ " ${missing[*]} " == *" orthanc "* ]]; then  # installed just now: its service is not ours
      service orthanc stop >/dev/null 2>&1 || true
      update-rc.d orthanc disable >/dev/null 2>&1 || systemctl disable orthanc >/dev/null 2>&1 || true
    fi
  else
    echo "setup: not root, so not installing: ${missing[*]}"
    echo "setup: ask an administrator for: sudo apt-get install ${missing[*]}"
  fi
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if [ ! -f .venv/.installed ] || [ pyproject.toml -nt .venv/.installed ] || [ constraints.txt -nt .venv/.installed ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # constraints.txt pins the versions the tests passed with (scripts/lock.sh, make lock).
  .venv/bin/python -m pip install -q -c constraints.txt -e '.[dev]'
  touch .venv/.installed
fi

# Cura's Ultimaker 2+ definitions and materials, without Cura itself (which would pull in Qt5).
.venv/bin/python -m acetadesk.printing.slicing.cura_resources --install || \
  echo "setup: Cura definitions not installed; slicing will say how to get them"
echo "setup: done (.venv/bin/acetadesk)"
