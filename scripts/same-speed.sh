#!/usr/bin/env bash
# scripts/same-speed.sh: are two voxray binaries as fast as each other?
#
# Usage: scripts/same-speed.sh [--rounds R] [--frames F] [--threads T] [--scene S]... BASE_BIN NEW_BIN
#
# For each BENCH.md scene (E-semi, E-opaque, A-semi, A-opaque, data from ../shared/data beside
# the repository; a scene whose data is absent is skipped with a message; --scene, repeatable,
# measures only the scenes it names) at 512×512, standard view, method new, the default SIMD
# path: `voxray bench` of the base and of the new binary in turn, R rounds (default 5) of one run
# each, base first in odd rounds and new first in even ones (A B B A …), each run loading the
# volume once and timing F frames (default 5) after its own warm-up frame, so loading,
# classification, encoding and PNG writing are outside the figures.
# Before the rounds each binary runs once, uncounted, to fill an encoding cache of its own (a
# temporary directory per binary: neither reads the other's coding, nor ~/.cache).
#
# Prints per scene: the median ms/frame of each binary over all its timed frames (R×F), the ratio
# new/base of those medians, and the median, min and max of the R round-by-round ratios (each
# round's new median over its base median), which holds when the machine's speed drifts; also the
# SIMD path the binaries report, the thread count and the load average at the start and the end.
# These machines are shared and noisy: a wide min–max means other work ran meanwhile; rerun on a
# quiet machine, with more --rounds, before reading a few per cent into a ratio.
#
# Exit status: 0 measured (the script never judges); 1 a run failed; 2 bad arguments, a missing
# binary, a binary without `bench --json`, or no scene's data present.
set -euo pipefail
export LC_ALL=C

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; }

rounds=5 frames=5 threads=() scenes=()
args=()
while [ $# -gt 0 ]; do
  case "$1" in
    -h | --help) usage; exit 0 ;;
    --rounds) rounds=${2:-}; shift 2 || { echo "same-speed.sh: --rounds needs a value" >&2; exit 2; } ;;
    --frames) frames=${2:-}; shift 2 || { echo "same-speed.sh: --frames needs a value" >&2; exit 2; } ;;
    --threads) threads=(--threads "${2:-}"); shift 2 || { echo "same-speed.sh: --threads needs a value" >&2; exit 2; } ;;
    --scene)
      case "${2:-}" in
        E-semi | E-opaque | A-semi | A-opaque) scenes+=("$2"); shift 2 ;;
        *) echo "same-speed.sh: --scene takes E-semi, E-opaque, A-semi or A-opaque, not '${2:-}'" >&2; exit 2 ;;
      esac ;;
    -*) echo "same-speed.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
for v in "$rounds" "$frames"; do
  if ! [[ "$v" =~ ^[1-9][0-9]*$ ]]; then
    echo "same-speed.sh: --rounds and --frames take a whole number of at least 1, not '$v'" >&2
    exit 2
  fi
done
[ ${#scenes[@]} -gt 0 ] || scenes=(E-semi E-opaque A-semi A-opaque)
if [ ${#args[@]} -ne 2 ]; then
  echo "same-speed.sh: expected BASE_BIN NEW_BIN (see --help)" >&2
  exit 2
fi

root=$(cd "$(dirname "$0")/.." && pwd)
data="$root/../shared/data"

. "$root/scripts/lib/binary.sh"
base=$(abs_bin "${args[0]}")
new=$(abs_bin "${args[1]}")
for b in "$base" "$new"; do
  help=$("$b" bench --help 2>&1) || { echo "same-speed.sh: '$b bench --help' failed:" >&2; echo "$help" >&2; exit 2; }
  for f in --scene --size --method --frames --json --cache-dir; do
    grep -q -- "$f" <<<"$help" || { echo "same-speed.sh: $b bench lacks $f; this script needs it in both binaries" >&2; exit 2; }
  done
done

tmp=$(mktemp -d /tmp/same-speed.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/cache-base" "$tmp/cache-new"

# bench WHICH SCENE FRAMES: one `voxray bench --json` run, its JSON line on stdout.
bench() {
  local bin=$base
  [ "$1" = new ] && bin=$new
  local o
  if ! o=$(cd "$root" && "$bin" bench --scene "$2" --data-dir "$data" --size 512 --view standard --method new \
    --frames "$3" --json --cache-dir "$tmp/cache-$1" "${threads[@]}" 2>"$tmp/err"); then
    echo "same-speed.sh: the $1 binary failed on $2:" >&2
    tail -n 5 "$tmp/err" >&2
    exit 1
  fi
  grep '"ms_all"' <<<"$o" | tail -n 1
}
# field JSON NAME: a number or string field of a one-line JSON object.
field() { sed -n "s/.*\"$2\":\"\{0,1\}\([^\",}]*\).*/\1/p" <<<"$1"; }
# frames JSON: the ms_all list, one number a line.
frames_of() { sed -n 's/.*"ms_all":\[\([^]]*\)\].*/\1/p' <<<"$1" | tr ',' '\n'; }
# median of numbers on stdin.
median() { sort -g | awk '{ v[NR] = $1 } END { if (NR == 0) exit 1; if (NR % 2) print v[(NR + 1) / 2]; else print (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }

echo "base: $base"
echo "new:  $new"
echo "cpu:  $(lscpu 2>/dev/null | sed -n 's/^Model name: *//p' | head -n 1), avx512f: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no)"
echo "512×512, standard view, method new, default SIMD; $rounds rounds (base/new alternating, A B B A …), $frames timed frames a run after one warm-up frame"
echo "load average at start: $(cut -d' ' -f1-3 /proc/loadavg) (a busy machine widens the round ratios)"
echo
printf '%-9s %-7s %-8s %12s %12s %10s %24s\n' scene simd threads "base ms" "new ms" new/base "round ratios med (min–max)"

measured=0
for scene in "${scenes[@]}"; do
  case "$scene" in
    E-*) file=opensciviz/engine.nii.gz ;;
    A-*) file=ct/CT_AVM.nii.gz ;;
  esac
  if [ ! -f "$data/$file" ]; then
    echo "$scene: skipped, $data/$file is absent (see ../shared/data/MANIFEST.md)"
    continue
  fi
  # Uncounted: fills each binary's own encoding cache, and the page cache with the file.
  bench base "$scene" 1 >/dev/null
  bench new "$scene" 1 >/dev/null
  : >"$tmp/base" ; : >"$tmp/new" ; : >"$tmp/ratios"
  simd_b="" simd_n="" thr=""
  for r in $(seq "$rounds"); do
    # Base first in odd rounds, new first in even ones (A B B A …): a drift favours neither.
    if [ $((r % 2)) = 1 ]; then
      jb=$(bench base "$scene" "$frames"); jn=$(bench new "$scene" "$frames")
    else
      jn=$(bench new "$scene" "$frames"); jb=$(bench base "$scene" "$frames")
    fi
    frames_of "$jb" >>"$tmp/base"
    frames_of "$jn" >>"$tmp/new"
    awk -v a="$(field "$jn" ms_median)" -v b="$(field "$jb" ms_median)" 'BEGIN { printf "%.6f\n", a / b }' >>"$tmp/ratios"
    simd_b=$(field "$jb" simd) simd_n=$(field "$jn" simd) thr=$(field "$jn" threads)
  done
  mb=$(median <"$tmp/base")
  mn=$(median <"$tmp/new")
  rmed=$(median <"$tmp/ratios")
  rmin=$(sort -g "$tmp/ratios" | head -n 1)
  rmax=$(sort -g "$tmp/ratios" | tail -n 1)
  simd=$simd_n
  [ "$simd_b" = "$simd_n" ] || simd="$simd_b/$simd_n"
  printf '%-9s %-7s %-8s %12.1f %12.1f %10.3f %12.3f (%.3f–%.3f)\n' "$scene" "$simd" "$thr" "$mb" "$mn" \
    "$(awk -v a="$mn" -v b="$mb" 'BEGIN { print a / b }')" "$rmed" "$rmin" "$rmax"
  measured=$((measured + 1))
done
echo "load average at end: $(cut -d' ' -f1-3 /proc/loadavg)"
if [ $measured = 0 ]; then
  echo "same-speed.sh: no scene's data under $data; nothing measured" >&2
  exit 2
fi
