#!/usr/bin/env bash
# Checks the .deb that packaging/build_deb.sh wrote, without installing it: its fields, its file
# layout, the desktop entry, and that the program inside runs (--version) from the unpacked tree
# with an empty HOME and nothing on PATH.
#   packaging/check_deb.sh [FILE.deb]
set -euo pipefail
cd "$(dirname "$0")/.."
deb=${1:-$(ls -t dist/acetadesk_*.deb 2>/dev/null | head -1)}
[ -f "$deb" ] || { echo "check_deb: no .deb in dist/ (packaging/build_deb.sh builds it)" >&2; exit 2; }
fail() { echo "check_deb: FAILED: $*" >&2; exit 1; }
work=$(mktemp -d /tmp/acetadesk-deb.XXXXXX)
trap 'rm -rf "$work"' EXIT
info=$(dpkg-deb -f "$deb")
for field in Package Version Architecture Depends Description Installed-Size; do
  grep -q "^$field: ." <<<"$info" || fail "no $field field"
done
grep -q "^Package: acetadesk$" <<<"$info" || fail "package name"
dpkg-deb -x "$deb" "$work/root"
[ -x "$work/root/opt/acetadesk/acetadesk" ] || fail "no /opt/acetadesk/acetadesk"
[ "$(readlink "$work/root/usr/bin/acetadesk")" = /opt/acetadesk/acetadesk ] || fail "/usr/bin/acetadesk link"
[ -f "$work/root/opt/acetadesk/NOTICE.md" ] || [ -f "$work/root/opt/acetadesk/_internal/NOTICE.md" ] \
  || fail "no NOTICE.md (licences) in the package"
grep -q "^Exec=acetadesk gui %f$" "$work/root/usr/share/applications/acetadesk.desktop" || fail "desktop entry"
if command -v desktop-file-validate >/dev/null; then
  desktop-file-validate "$work/root/usr/share/applications/acetadesk.desktop"
fi
mkdir -p "$work/home"
version=$(env -i HOME="$work/home" PATH=/nonexistent "$work/root/opt/acetadesk/acetadesk" --version)
grep -q "^AcetaDesk: $(grep '^Version:' <<<"$info" | cut -d' ' -f2)" <<<"$version" \
  || fail "--version of the packaged program: $version"
grep -qi "curaengine" <<<"$version" || fail "no CuraEngine in --version: $version"
echo "check_deb: $deb ok ($(du -sm "$deb" | cut -f1) MB): $(head -1 <<<"$version")"
