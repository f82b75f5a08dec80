#!/usr/bin/env bash
# The whole test suite, from a fresh clone: set-up (MuJoCo + Gymnasium assets from PyPI), format
# and lint checks, every test of the workspace, and the core's freestanding checks.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

step() { printf '\n==> %s\n' "$*"; }

step "set-up: MuJoCo 3.17.0 and Gymnasium 1.4.0 assets"
scripts/setup-mujoco.sh

step "set-up: a TrueType font for the plots (Debian fonts-dejavu-core)"
if [ ! -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] && [ -z "${DEMBPO_FONT:-}" ]; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q fonts-dejavu-core >/dev/null
  else
    echo "error: no DejaVu Sans font; install fonts-dejavu-core (or set DEMBPO_FONT to a .ttf file)" >&2
    exit 1
  fi
fi

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "cargo test (workspace)"
cargo test --workspace --locked

if [ -x core/ci-freestanding.sh ]; then
  step "core: no_std / no-alloc / C ABI checks"
  core/ci-freestanding.sh
fi

step "all tests passed"
