#!/usr/bin/env bash
# Creates (or reuses) the virtual environment .venv-NAME at the repository's root from the
# hash-pinned requirements file REQ, and prints its python's path on stdout.
#
#   bash scripts/venv.sh NAME REQ          e.g. bash scripts/venv.sh bench benches/requirements-bench.txt
#
# Idempotent: a stamp holding REQ's sha256 makes a second run do nothing (no network); a changed
# REQ rebuilds the environment from scratch. Wheels only (--only-binary=:all:), every one checked
# against its hash (--require-hashes), no resolver (--no-deps: REQ lists every package).
# PYTHON=/path/to/python3.11 picks the interpreter (the pins are CPython 3.11 wheels).
set -euo pipefail

if [ $# -ne 2 ]; then
  echo "usage: bash scripts/venv.sh NAME REQUIREMENTS_FILE" >&2
  exit 2
fi
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
name="$1"
req="$(cd "$(dirname "$2")" && pwd)/$(basename "$2")"
if [ ! -f "$req" ]; then
  echo "error: $2 does not exist" >&2
  exit 2
fi
venv="$root/.venv-$name"
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"

if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  echo "$venv/bin/python"
  exit 0
fi

py="${PYTHON:-python3}"
if ! command -v "$py" >/dev/null 2>&1; then
  echo "error: $py not found; install Python 3.11 (or set PYTHON=/path/to/python3.11)" >&2
  exit 1
fi
ver="$("$py" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$ver" != "3.11" ]; then
  echo "error: $py is Python $ver; the hash-pinned wheels in $req are for CPython 3.11 (set PYTHON=/path/to/python3.11)" >&2
  exit 1
fi

echo "creating $venv from $req (a first run downloads the wheels) ..." >&2
rm -rf "$venv"
"$py" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  --require-hashes --only-binary=:all: --no-deps -r "$req" >&2
echo "$want" >"$stamp"
echo "$venv/bin/python"
