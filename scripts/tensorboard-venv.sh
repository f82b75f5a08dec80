#!/usr/bin/env bash
# Creates (or reuses) the virtual environment .deps/tensorboard-venv with the hash-pinned
# fixtures/requirements-tensorboard.txt (tensorboard 2.21.0 and what it needs) and prints its
# python's path on stdout. The event-file test reads a run's tb/ with it; it also gives a
# `tensorboard` to look at runs with: "$(dirname "$(scripts/tensorboard-venv.sh)")/tensorboard"
# --logdir runs.
# Idempotent: a stamp holding the requirements file's sha256 makes a second run do nothing (and
# need no network). Concurrent callers wait for each other (flock on .deps/tensorboard-venv.lock).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deps="$root/.deps"
venv="$deps/tensorboard-venv"
req="$root/fixtures/requirements-tensorboard.txt"
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"

ready() { [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; }

if ready; then
  echo "$venv/bin/python"
  exit 0
fi

mkdir -p "$deps"
exec 9>"$deps/tensorboard-venv.lock"
flock 9
if ready; then # made by another caller while this one waited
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

echo "creating $venv (tensorboard 2.21.0) ..." >&2
rm -rf "$venv"
"$py" -m venv "$venv"
if ! "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  --require-hashes --only-binary=:all: --no-deps -r "$req" >&2; then
  rm -rf "$venv"
  echo "error: installing $req failed (is PyPI reachable?); run scripts/tensorboard-venv.sh again" >&2
  exit 1
fi
echo "$want" >"$stamp"
echo "$venv/bin/python"
