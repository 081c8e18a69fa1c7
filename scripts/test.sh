#!/usr/bin/env bash
# Runs every test of voxray: unit tests, integration tests (those reading ../shared/data skip with a
# printed reason where it is absent), the golden image, the CLI, and the doc examples.
# Heavy tests run optimised (the workspace's test profile), so the suite stays fast on two cores.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v cargo >/dev/null 2>&1; then
    if [ -x "$HOME/.cargo/bin/cargo" ]; then
        export PATH="$HOME/.cargo/bin:$PATH"
    else
        echo "scripts/test.sh: cargo not found; install Rust with rustup (https://rustup.rs) and retry" >&2
        exit 1
    fi
fi

cargo test --workspace --locked --all-targets
cargo test --workspace --locked --doc
