#!/usr/bin/env bash
# Bundle smoke test: runs the BUILT program as a fresh machine would, never the source tree.
#   packaging/smoke_test.sh [ARCHIVE_OR_BUNDLE_DIR]   (default: the archive make bundle wrote, else dist/AcetaDesk)
# An archive is unpacked into a temporary folder first (so the archive itself is what is tested,
# at a path other than the one it was built at). Then, with an empty HOME and ACETADESK_HOME, a PATH
# with nothing on it (so /usr/bin/CuraEngine cannot be found: the bundle's own engine must be) and a
# clean environment:
#   1. acetadesk --version                  (versions, CuraEngine 4.13 from the bundle)
#   2. every acetadesk module imports      (nothing the program imports was left out)
#   3. a JPEG 2000 DICOM series decodes    (../shared/data/totalseg-example, when present)
#   4. acetadesk --self-test (quick mode)   (sample case, filter, slice with the bundled engine and definitions)
#   5. acetadesk gui --sample under Xvfb    (screenshot; time to first paint and to a settled window,
#                                             for the first and a second start)
# Logs and the screenshot go to tests/_artifacts/bundle/. SMOKE_STEPS="1 5" runs only those steps
# (step 5 needs the sample case that step 4 generates; it then generates it itself, ~30 s).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
OUT=$ROOT/tests/_artifacts/bundle
mkdir -p "$OUT"
rm -f "$OUT/window.txt"
PY=$ROOT/.venv/bin/python
t0=$(date +%s)
steps=" ${SMOKE_STEPS:-1 2 3 4 5} "
want() { [[ "$steps" == *" $1 "* ]]; }
step() { echo "== smoke: $*"; }
fail() { echo "== smoke: FAILED: $*" >&2; exit 1; }

work=$(mktemp -d /tmp/acetadesk-smoke.XXXXXX)
xvfb_pid=""
app_pid=""
cleanup() {
  [ -n "$app_pid" ] && kill "$app_pid" 2>/dev/null || true
  [ -n "$xvfb_pid" ] && kill "$xvfb_pid" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

src=${1:-}
if [ -z "$src" ]; then
  src=$(ls -t dist/AcetaDesk-*-linux-*.tar.* 2>/dev/null | head -1 || true)
  [ -n "$src" ] || src=dist/AcetaDesk
fi
if [ -f "$src" ]; then
  step "unpacking $src"
  mkdir -p "$work/install"
  case "$src" in
    *.zst) zstd -dc "$src" | tar -C "$work/install" -xf - ;;
    *) tar -C "$work/install" -xzf "$src" ;;
  esac
  bundle=$work/install/AcetaDesk
else
  bundle=$(cd "$src" && pwd)
fi
exe=$bundle/acetadesk
[ -x "$exe" ] || fail "no program at $exe"
mkdir -p "$work/home" "$work/emptybin" "$work/tmp"
clean_env=(env -i HOME="$work/home" ACETADESK_HOME="$work/home/acetadesk" PATH="$work/emptybin"
           LANG=C.UTF-8 TMPDIR="$work/tmp")

if want 1; then
step "1. --version"
"${clean_env[@]}" "$exe" --version | tee "$OUT/version.txt"
grep -q "^CuraEngine: 4\.13" "$OUT/version.txt" || fail "CuraEngine 4.13 not found by the bundle"
fi

if want 2; then
step "2. import check"
"${clean_env[@]}" QT_QPA_PLATFORM=offscreen ACETADESK_BUNDLE_IMPORT_CHECK=1 "$exe" | tee "$OUT/imports.txt" | tail -1
if grep -q "FAILED" "$OUT/imports.txt"; then fail "modules do not import in the bundle (see $OUT/imports.txt)"; fi
fi

j2k=$ROOT/../shared/data/totalseg-example/example_ct_dicom
if want 3; then
step "3. JPEG 2000 DICOM"
if [ -d "$j2k" ]; then
  "${clean_env[@]}" ACETADESK_BUNDLE_LOAD_CHECK="$j2k" "$exe" | tee "$OUT/jpeg2000.txt"
else
  echo "skipped: $j2k is absent"
fi
fi

self_test_s=-
if want 4; then
step "4. --self-test (ACETADESK_SELF_TEST=quick)"
ts=$(date +%s)
"${clean_env[@]}" ACETADESK_SELF_TEST=quick "$exe" --self-test 2>&1 | tee "$OUT/self-test.txt"
grep -q "^\[self-test\] passed" "$OUT/self-test.txt" || fail "the self-test did not pass"
grep -q "slicing engine: $bundle/_internal/engine/CuraEngine" "$OUT/self-test.txt" \
  || fail "the self-test did not slice with the bundled CuraEngine"
grep -q "Cura definitions: $bundle/_internal/resources/cura" "$OUT/self-test.txt" \
  || fail "the self-test did not use the bundled Cura definitions"
self_test_s=$(($(date +%s) - ts))
fi

if want 5; then
step "5. window under Xvfb"
mkdir -p "$work/fb"
exec 3>"$work/display"
Xvfb -displayfd 3 -screen 0 1600x1000x24 -fbdir "$work/fb" -nolisten tcp >"$OUT/xvfb.log" 2>&1 &
xvfb_pid=$!
exec 3>&-
for _ in $(seq 50); do [ -s "$work/display" ] && break; sleep 0.1; done
display=":$(head -1 "$work/display")"
[ "$display" != ":" ] || fail "Xvfb did not start (see $OUT/xvfb.log)"
# twice: the first start in this user folder (font and Qt caches cold), then a second one
for run in 1 2; do
  rm -f "$work/ready" "$work/launched"
  "$PY" packaging/xvfb_screen.py "$work/fb/Xvfb_screen0" --out "$OUT/window.png" --timeout 120 --settle 3 \
    --ready-file "$work/ready" --since-file "$work/launched" > "$work/watch.json" &
  watch_pid=$!
  for _ in $(seq 100); do [ -e "$work/ready" ] && break; sleep 0.1; done
  date +%s.%N > "$work/launched"
  "${clean_env[@]}" DISPLAY="$display" "$exe" gui --sample >"$OUT/gui-$run.log" 2>&1 &
  app_pid=$!
  wait "$watch_pid" || fail "the window never painted (see $OUT/gui-$run.log)"
  kill -0 "$app_pid" 2>/dev/null || fail "the program exited while its window was up (see $OUT/gui-$run.log)"
  # CPU seconds the program used until then (user + system): the start-up time on an idle machine
  cpu=$(awk -v hz="$(getconf CLK_TCK)" '{printf "%.2f", ($14 + $15) / hz}' "/proc/$app_pid/stat")
  kill "$app_pid"; wait "$app_pid" 2>/dev/null || true; app_pid=""
  echo "start $run: $(cat "$work/watch.json") cpu_s=$cpu load=$(cut -d' ' -f1 /proc/loadavg)" \
    | tee -a "$OUT/window.txt"
  sleep 1  # the screen is black again before the next start
done
fi
echo "== smoke: passed in $(($(date +%s) - t0)) s (self-test ${self_test_s} s); screenshot $OUT/window.png"
