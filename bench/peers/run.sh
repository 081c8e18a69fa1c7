#!/usr/bin/env bash
# Side-by-side benchmark against VTK's CPU ray caster. Makes its own virtual environment with vtk and
# nibabel from PyPI, builds voxray in release mode, then runs vtk_compare.py (arguments pass through:
# --scene, --size, --method, --frames, --rounds, --threads, --json).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$here/../.."
if [ ! -x "$here/.venv/bin/python" ]; then
    python3 -m venv "$here/.venv"
    "$here/.venv/bin/pip" install --quiet vtk nibabel numpy
fi
(cd "$root" && cargo build --release -p voxray-cli)
exec "$here/.venv/bin/python" "$here/vtk_compare.py" "$@"
