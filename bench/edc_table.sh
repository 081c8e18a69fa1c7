#!/usr/bin/env bash
# The acceleration table of the EDC issue: for each BENCH.md scene and size, the reference, old and
# new methods side by side (voxray compare runs old and new in one process, alternating warm-ups),
# printed as a Markdown table. Usage: bench/edc_table.sh [FRAMES] (default 5).
set -euo pipefail
cd "$(dirname "$0")/.."
frames=${1:-5}
if ! [[ "$frames" =~ ^[1-9][0-9]*$ ]]; then
  echo "bench/edc_table.sh: FRAMES must be a whole number of at least 1, not '$frames'" >&2
  exit 2
fi
bin=target/release/voxray
[ -x "$bin" ] || cargo build --release -p voxray-cli
echo "| scene | view | size | ref ms | old ms | new ms | speedup-I | samples old | samples new | speedup-II | error % (new vs old) | avg coherence | encode ms |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for scene in E-semi A-semi E-opaque A-opaque; do
  for view in standard inner; do
    [ "$view" = inner ] && [ "$scene" != A-semi ] && [ "$scene" != E-semi ] && continue
    for size in 256 512; do
      ref=$("$bin" bench --scene "$scene" --view "$view" --size "$size" --frames "$frames" --method reference --json)
      cmp=$("$bin" compare --scene "$scene" --view "$view" --size "$size" --frames "$frames" --no-cache --json -o /tmp/voxray-edc-table)
      python3 - "$scene" "$view" "$size" "$ref" "$cmp" <<'PY'
import json, sys
scene, view, size, ref, cmp = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4]), json.loads(sys.argv[5])
print(f"| {scene} | {view} | {size}² | {ref['ms_median']:.1f} | {cmp['ms_a']:.1f} | {cmp['ms_b']:.1f} | {cmp['speedup_time']:.2f} | "
      f"{cmp['samples_a']} | {cmp['samples_b']} | {cmp['speedup_samples']:.2f} | {cmp['error_percent']:.2f} | "
      f"{cmp['avg_coherence_distance']:.3f} | {cmp['encode_ms']:.0f} |")
PY
    done
  done
done
