#!/usr/bin/env bash
# One SAC update, dembpo against stable-baselines3, in one command: creates (once) the
# hash-pinned .venv-bench from benches/requirements-bench.txt (stable-baselines3 2.9.2,
# torch 2.15.0, gymnasium 1.4.0, mujoco 3.17.0) and runs benches/sac_vs_sb3.py in it, which runs
# `cargo bench --bench sac_update` and SB3's update at the same dimensions and prints the ratios.
#
#   bash benches/sac_vs_sb3.sh [--rounds N] [--skip-cargo] [--markdown]
#
# Arguments go to sac_vs_sb3.py (--rounds: interleaved rounds of the two sides, default 5;
# --skip-cargo: reuse the last criterion result).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
py="$(bash "$root/scripts/venv.sh" bench "$root/benches/requirements-bench.txt")"
cd "$root"
exec "$py" benches/sac_vs_sb3.py "$@"
