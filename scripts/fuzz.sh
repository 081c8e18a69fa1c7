#!/usr/bin/env bash
# Fuzzes every reader for a fixed time each: NIfTI, NRRD, MetaImage, VTI, DICOM, raw, the
# transfer-function JSON and the cache file (fuzz/fuzz_targets/). Seeds come from small files the
# project's writers make (fuzz/src/make_seeds.rs); the corpora grow in fuzz/corpus/ and inputs that
# crash land in fuzz/artifacts/TARGET/ (both ignored by git). A crash found becomes a regression
# test: copy the input into crates/voxray-io/tests/fuzz-regressions/TARGET/ and fix the reader;
# tests/fuzz_regressions.rs runs every such file through its target on every test run.
#
# Usage: scripts/fuzz.sh [SECONDS_PER_TARGET (default 60)] [TARGET ...]
# Needs a nightly toolchain (libFuzzer's coverage instrumentation); installs cargo-fuzz if missing.
# Not part of scripts/test.sh: it runs for minutes.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds="${1:-60}"
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(nifti nrrd metaimage vti dicom raw transfer_json cache_file)
fi

if ! rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
    echo "scripts/fuzz.sh: installing the nightly toolchain (cargo fuzz needs it)" >&2
    rustup toolchain install nightly --profile minimal
fi
if ! command -v cargo-fuzz >/dev/null 2>&1; then
    echo "scripts/fuzz.sh: installing cargo-fuzz from crates.io" >&2
    cargo install cargo-fuzz --locked
fi

# Seeds: small valid files of every format.
cargo run --quiet --release --manifest-path fuzz/Cargo.toml --bin make-seeds -- fuzz/corpus

printf '%-14s %12s %10s %8s %s\n' target executions exec/s crashes "(crash inputs)" | tee fuzz/last-run.txt
for t in "${targets[@]}"; do
    mkdir -p "fuzz/artifacts/$t"
    before=$(find "fuzz/artifacts/$t" -type f | wc -l)
    log="fuzz/artifacts/$t.log"
    # -rss_limit_mb: a reader that allocates past its 64 MiB budget by far is a crash too.
    # -timeout: an input that takes over 10 s is a hang.
    set +e
    cargo +nightly fuzz run --release "$t" "fuzz/corpus/$t" -- \
        -max_total_time="$seconds" -rss_limit_mb=1024 -timeout=10 -print_final_stats=1 >"$log" 2>&1
    set -e
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    speed=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    after=$(find "fuzz/artifacts/$t" -type f | wc -l)
    printf '%-14s %12s %10s %8s %s\n' "$t" "${runs:-?}" "${speed:-?}" "$((after - before))" \
        "$(find "fuzz/artifacts/$t" -type f | tr '\n' ' ')" | tee -a fuzz/last-run.txt
done
