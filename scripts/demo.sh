#!/usr/bin/env bash
# The main job, from a fresh clone: set-up, a release build, and a short training run on
# InvertedPendulum-v5 that shows progress and writes a run folder under runs/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
scripts/setup-mujoco.sh
cargo build --release --locked -p dembpo
exec target/release/dembpo train --env InvertedPendulum-v5 --steps 5000 "$@"
