#!/usr/bin/env bash
# scripts/same-bytes.sh: do two voxray binaries write the same image bytes?
#
# Usage: scripts/same-bytes.sh BASE_BIN NEW_BIN [OUTDIR]
#
# Renders with both binaries, at 256×256, every BENCH.md scene (E-semi, E-opaque, A-semi,
# A-opaque, data from ../shared/data beside the repository) in both views (standard, inner),
# with every method (reference, old, new) and every SIMD path this CPU runs (scalar, avx2, and
# avx512 where /proc/cpuinfo lists avx512f), plus the built-in phantom with the CLI's defaults
# (no options but -o). Each pair of PNGs is compared with cmp.
#
# The encoding cache is kept out of the comparison: the scene renders pass --no-cache (each binary
# builds its own coding), and the phantom render, which keeps the defaults, gets an empty cache
# directory of its own per binary through VOXRAY_CACHE_DIR.
#
# Prints one line per case, `same` or `DIFFERENT` (or `FAILED` where a binary exited non-zero,
# with its error), then a summary. The images stay in OUTDIR (default: a new directory under
# /tmp), OUTDIR/base/CASE.png and OUTDIR/new/CASE.png.
#
# Exit status: 0 every case the same; 1 some case differs or failed; 2 bad arguments, a missing
# binary or a binary lacking an option the script needs.
set -euo pipefail
export LC_ALL=C

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; }

case "${1:-}" in
  -h | --help) usage; exit 0 ;;
esac
if [ $# -lt 2 ] || [ $# -gt 3 ]; then
  echo "same-bytes.sh: expected BASE_BIN NEW_BIN [OUTDIR] (see --help)" >&2
  exit 2
fi

root=$(cd "$(dirname "$0")/.." && pwd)
data="$root/../shared/data"

. "$root/scripts/lib/binary.sh"
base=$(abs_bin "$1")
new=$(abs_bin "$2")
out=${3:-$(mktemp -d /tmp/same-bytes.XXXXXX)}
mkdir -p "$out/base" "$out/new" "$out/cache-base" "$out/cache-new"
out=$(cd "$out" && pwd)

# Both binaries must take every option used here; say which one lacks what.
need=(--scene --view --data-dir --size --method --simd --no-cache -o)
for b in "$base" "$new"; do
  help=$("$b" render --help 2>&1) || { echo "same-bytes.sh: '$b render --help' failed:" >&2; echo "$help" >&2; exit 2; }
  missing=()
  for f in "${need[@]}"; do
    grep -q -- "\(^\|[ ,]\)$f[ ,<=]\|\(^\|[ ,]\)$f\$" <<<"$help" || missing+=("$f")
  done
  for v in inner scalar avx2; do grep -q -- "$v" <<<"$help" || missing+=("value $v"); done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "same-bytes.sh: $b render lacks ${missing[*]}; this script needs them in both binaries" >&2
    exit 2
  fi
done

simds=(scalar avx2)
if grep -q avx512f /proc/cpuinfo; then simds+=(avx512); else echo "note: no avx512f in /proc/cpuinfo: the avx512 path is not run"; fi
echo "base: $base"
echo "new:  $new"
echo "images: $out/{base,new}"

same=0 diff=0 failed=0 skipped=0
diffs=()

# render_pair CASE ARGS...: renders CASE with both binaries (ARGS plus -o), compares the PNGs.
render_pair() {
  local name=$1; shift
  local ok=1 which bin err
  for which in base new; do
    if [ "$which" = base ]; then bin=$base; else bin=$new; fi
    rm -f "$out/$which/$name.png"
    if ! err=$(cd "$root" && VOXRAY_CACHE_DIR="$out/cache-$which" "$bin" render "$@" -o "$out/$which/$name.png" 2>&1 >/dev/null); then
      printf 'FAILED     %s (%s exited non-zero: %s)\n' "$name" "$which" "$(tail -n 3 <<<"$err" | tr '\n' ' ')"
      ok=0
    fi
  done
  if [ $ok = 0 ]; then
    failed=$((failed + 1)); diffs+=("$name (failed)"); return
  fi
  if cmp -s "$out/base/$name.png" "$out/new/$name.png"; then
    printf 'same       %s\n' "$name"; same=$((same + 1))
  else
    printf 'DIFFERENT  %s  (%s)\n' "$name" "$(cmp "$out/base/$name.png" "$out/new/$name.png" 2>&1 | head -n 1)"
    diff=$((diff + 1)); diffs+=("$name")
  fi
}

for scene in E-semi E-opaque A-semi A-opaque; do
  case "$scene" in
    E-*) file=opensciviz/engine.nii.gz ;;
    A-*) file=ct/CT_AVM.nii.gz ;;
  esac
  if [ ! -f "$data/$file" ]; then
    echo "skipped    $scene: $data/$file is absent (see ../shared/data/MANIFEST.md)"
    skipped=$((skipped + 1)); continue
  fi
  for view in standard inner; do
    for method in reference old new; do
      for simd in "${simds[@]}"; do
        render_pair "$scene-$view-$method-$simd-256" --scene "$scene" --data-dir "$data" --view "$view" \
          --method "$method" --simd "$simd" --size 256 --no-cache
      done
    done
  done
done
render_pair phantom-defaults

total=$((same + diff + failed))
echo
echo "summary: $total cases, $same same, $diff DIFFERENT, $failed failed, $skipped scenes skipped (SIMD paths: ${simds[*]})"
if [ $((diff + failed)) -gt 0 ]; then
  printf '  not the same: %s\n' "${diffs[@]}"
  exit 1
fi
