#!/usr/bin/env bash
# Scaling study: ms/frame and peak memory of E-semi for images 256², 512², 1024² and the E volume
# resampled to 128³, 256³, 512³; one method (default new). Writes bench/out/scaling.json (one object
# per run) and, with the peer venv's matplotlib (bench/peers/run.sh makes it), bench/out/scaling.png.
# Usage: bench/scaling.sh [METHOD] [FRAMES]
set -euo pipefail
cd "$(dirname "$0")/.."
method=${1:-new}
frames=${2:-3}
case "$method" in
  reference|old|new) ;;
  *) echo "bench/scaling.sh: unknown method '$method' (reference, old or new); usage: bench/scaling.sh [METHOD] [FRAMES]" >&2; exit 2 ;;
esac
if ! [[ "$frames" =~ ^[1-9][0-9]*$ ]]; then
  echo "bench/scaling.sh: FRAMES must be a whole number of at least 1, not '$frames'" >&2
  exit 2
fi
bin=target/release/voxray
[ -x "$bin" ] || cargo build --release -p voxray-cli
mkdir -p bench/out
out=bench/out/scaling.json
: > "$out"
for vol in 128 256 512; do
  for size in 256 512 1024; do
    log=$(mktemp)
    if ! json=$(/usr/bin/time -v "$bin" bench --scene E-semi --resample "$vol,$vol,$vol" --size "$size" \
                  --frames "$frames" --method "$method" --no-cache --json 2>"$log"); then
      # voxray's own message: what precedes the timing report.
      echo "bench/scaling.sh: voxray bench failed for the volume at ${vol}³, image ${size}²:" >&2
      sed -e '/Command being timed/,$d' -e '/^Command exited with/d' "$log" >&2
      rm -f "$log"
      exit 1
    fi
    rss=$(awk -F: '/Maximum resident set size/ {gsub(/ /, "", $2); print $2}' "$log")
    rm -f "$log"
    python3 -c "import json,sys; d=json.loads(sys.argv[1]); d['volume']=int(sys.argv[2]); d['peak_rss_kib']=int(sys.argv[3]); print(json.dumps(d))" \
      "$json" "$vol" "$rss" >> "$out"
    echo "volume ${vol}³ image ${size}²: $(python3 -c "import json,sys; d=json.loads(sys.argv[1]); print(f\"{d['ms_median']:.1f} ms/frame, {d['samples']} samples\")" "$json"), peak RSS ${rss} KiB"
  done
done
py=bench/peers/.venv/bin/python
if [ -x "$py" ]; then
  "$py" - "$out" bench/out/scaling.png <<'PY'
import json, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
fig, ax = plt.subplots(1, 2, figsize=(10, 4))
for vol in sorted({r["volume"] for r in rows}):
    rs = sorted((r for r in rows if r["volume"] == vol), key=lambda r: r["size"])
    ax[0].plot([r["size"] for r in rs], [r["ms_median"] for r in rs], "o-", label=f"{vol}³")
    ax[1].plot([r["size"] for r in rs], [r["peak_rss_kib"] / 1024 for r in rs], "o-", label=f"{vol}³")
for a, t in zip(ax, ["ms per frame", "peak memory (MiB)"]):
    a.set_xscale("log", base=2); a.set_yscale("log"); a.set_xlabel("image edge (pixels)"); a.set_title(t)
    a.legend(title="E resampled"); a.grid(True, which="both", alpha=0.3)
fig.suptitle(f"voxray E-semi scaling, method {rows[0]['method']}, {rows[0]['threads']} threads")
fig.tight_layout()
fig.savefig(sys.argv[2], dpi=100)
print("wrote", sys.argv[2])
PY
fi
