# Sourced by scripts/same-bytes.sh and scripts/same-speed.sh.

# The absolute path of voxray binary $1 (a path, or a name on PATH); exits 2 where it is not an
# executable file, naming the calling script.
abs_bin() {
  local b=$1
  case "$b" in */*) ;; *) b=$(command -v "$b" || true) ;; esac
  if [ -z "$b" ] || [ ! -f "$b" ] || [ ! -x "$b" ]; then
    echo "$(basename "$0"): '$1' is not an executable file (build it with cargo build --release -p voxray-cli)" >&2
    exit 2
  fi
  echo "$(cd "$(dirname "$b")" && pwd)/$(basename "$b")"
}
