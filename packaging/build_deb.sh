#!/usr/bin/env bash
# A Debian package of the built bundle (make deb, after make bundle), for hospitals whose IT installs
# software centrally: /opt/acetadesk (the one-folder bundle, unchanged), /usr/bin/acetadesk, a desktop
# entry. The per-user archive (no administrator rights) stays the main Linux download.
#   packaging/build_deb.sh [BUNDLE_DIR]   -> dist/acetadesk_VERSION_ARCH.deb
# Depends: the system libraries the bundle loads but does not carry (OpenGL, X11/XCB, fonts, glibc),
# found with ldd over the bundle's binaries and mapped to their packages with dpkg -S.
set -euo pipefail
cd "$(dirname "$0")/.."
bundle=${1:-dist/AcetaDesk}
PY=.venv/bin/python
[ -x "$bundle/acetadesk" ] || { echo "deb: no bundle in $bundle (make bundle builds it)" >&2; exit 2; }
command -v dpkg-deb >/dev/null || { echo "deb: dpkg-deb is missing (apt-get install dpkg)" >&2; exit 2; }
started=$(date +%s)
version=$("$PY" -c "import sys; sys.path.insert(0, 'packaging'); import bundle_config as c; print(c.read_version())")
arch=$(dpkg --print-architecture)
root=build/deb/acetadesk_${version}_${arch}
rm -rf "$root"
mkdir -p "$root/DEBIAN" "$root/opt" "$root/usr/bin" "$root/usr/share/applications"
cp -a "$bundle" "$root/opt/acetadesk"
ln -s /opt/acetadesk/acetadesk "$root/usr/bin/acetadesk"
install -m 644 packaging/linux/acetadesk.desktop "$root/usr/share/applications/acetadesk.desktop"

# Libraries the bundle needs and does not carry (ldd runs outside the bundle's own library path, so
# a library the bundle holds a copy of is skipped by name) -> their Debian packages (dpkg -S).
carried=$(find "$root/opt/acetadesk" -name '*.so*' -printf '%f\n' | sort -u)
libs=$(find "$root/opt/acetadesk" -type f \( -name '*.so*' -o -perm -u+x \) -print0 \
  | xargs -0 -r ldd 2>/dev/null | awk '/=> \// {print $3}' | grep -v "^$PWD/$root" | sort -u \
  | while read -r lib; do grep -qxF "$(basename "$lib")" <<<"$carried" || echo "$lib"; done)
packages=$(for lib in $libs; do dpkg -S "$(readlink -f "$lib")" 2>/dev/null || dpkg -S "$lib" 2>/dev/null; done \
  | cut -d: -f1 | sort -u | tr '\n' ' ')
depends=$(echo "$packages" | xargs -n1 | grep -v '^$' | paste -sd, - | sed 's/,/, /g')
[ -n "$depends" ] || depends="libc6"
# Qt finds fonts through fontconfig, which the bundle carries, but not the fonts themselves
depends="$depends, fontconfig-config, fonts-dejavu-core | fonts-liberation2 | fonts-freefont-ttf"
size=$(du -sk "$root" | cut -f1)
cat > "$root/DEBIAN/control" <<CONTROL
Package: acetadesk
Version: $version
Architecture: $arch
Maintainer: AcetaDesk developers <acetadesk@invalid>
Installed-Size: $size
Depends: $depends
Section: science
Priority: optional
Homepage: https://example.invalid/acetadesk
Description: 3D-printable models of acetabular fractures from CT, the same day
 AcetaDesk turns the CT of an acetabular fracture into a hollow, fracture-preserving 0.8 mm
 shell (the surface filter of Weidert, Andress et al., IJCARS 2020), estimates and slices it
 for an Ultimaker 2+ with the bundled CuraEngine, prints it over USB and validates the print.
 Self-contained: Python, Qt, VTK, SimpleITK and CuraEngine are inside /opt/acetadesk.
 Licences: /opt/acetadesk/NOTICE.md.
CONTROL
mkdir -p dist
out="dist/acetadesk_${version}_${arch}.deb"
dpkg-deb --root-owner-group -Zzstd -z3 --build "$root" "$out" >/dev/null
rm -rf "$root"
echo "deb: $out ($(du -sm "$out" | cut -f1) MB) in $(($(date +%s) - started)) s; Depends: $depends"
