#!/usr/bin/env bash
# Build the Linux bundle (`make bundle`): dist/AcetaDesk/ (a PyInstaller one-folder bundle with
# CuraEngine and Cura's definitions inside) and dist/AcetaDesk-<version>-linux-x86_64.tar.zst
# (.tar.gz where zstd is missing). Needs `make setup` first (the Makefile does it).
#   BUNDLE_NO_ARCHIVE=1  skip the archive
#   BUNDLE_CLEAN=1       start PyInstaller from an empty cache (build/pyinstaller)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
started=$(date +%s)

# Build tools: the `bundle` extra (PyInstaller, patchelf), installed once into the .venv.
if ! "$PY" -c "import PyInstaller" 2>/dev/null || [ ! -x .venv/bin/patchelf ]; then
  echo "bundle: installing the build tools (.[bundle])"
  nice "$PY" -m pip install -q -e '.[dev,bundle]'
fi
export PATH="$PWD/.venv/bin:$PATH"  # patchelf's binary
if [ ! -x /usr/bin/CuraEngine ] && [ -z "${ACETADESK_BUNDLE_CURAENGINE:-}" ]; then
  echo "bundle: /usr/bin/CuraEngine is missing: sudo apt-get install cura-engine" >&2
  exit 2
fi

version=$("$PY" -c "import sys; sys.path.insert(0, 'packaging'); import bundle_config as c; print(c.read_version())")
echo "bundle: AcetaDesk $version"
rm -rf dist/AcetaDesk
clean=()
[ -n "${BUNDLE_CLEAN:-}" ] && clean=(--clean)
nice "$PY" -m PyInstaller --noconfirm "${clean[@]}" --log-level WARN \
  --distpath dist --workpath build/pyinstaller packaging/acetadesk.spec
built=$(date +%s)

# The Windows installer reads its version from here (packaging/windows/version.iss.in -> build/).
"$PY" packaging/write_version.py

size=$(du -sm dist/AcetaDesk | cut -f1)
echo "bundle: dist/AcetaDesk ($size MB) in $((built - started)) s"
"$PY" packaging/size_report.py dist/AcetaDesk
if [ -z "${BUNDLE_NO_ARCHIVE:-}" ]; then
  name="AcetaDesk-$version-linux-$(uname -m)"
  if command -v zstd >/dev/null; then
    archive="dist/$name.tar.zst"
    tar -C dist -cf - AcetaDesk | nice zstd -q -T0 -10 -f -o "$archive"
  else
    archive="dist/$name.tar.gz"
    tar -C dist -czf "$archive" AcetaDesk
  fi
  echo "bundle: $archive ($(du -sm "$archive" | cut -f1) MB) in $(($(date +%s) - built)) s"
fi
echo "bundle: done in $(($(date +%s) - started)) s"
