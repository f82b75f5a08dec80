#!/usr/bin/env bash
# The Hopper-v5 learning-curve comparison of docs/sac.md: dembpo's SAC and stable-baselines3's SAC,
# same settings, same seed, same evaluation protocol, one after the other (not at once: the
# machine has 2 cores), then one PNG and a Markdown table of the returns at 25k/50k/75k/100k.
#
# usage: bash benches/sac_hopper_curves.sh [STEPS] [SEED]     (defaults: 100000 0)
# needs: a release build (cargo build --release -p dembpo); creates (once) the hash-pinned
#        .venv-bench from benches/requirements-bench.txt (stable-baselines3 2.9.2, torch 2.15.0,
#        gymnasium 1.4.0, mujoco 3.17.0, matplotlib 3.11.2) with scripts/venv.sh.
# writes: /tmp/dembpo-hopper-s$SEED, /tmp/sb3-hopper-s$SEED (run folders and logs beside them),
#         docs/sac-hopper.png
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
steps=${1:-100000}
seed=${2:-0}
bin=${CARGO_TARGET_DIR:-target}/release/dembpo
py="$(bash scripts/venv.sh bench benches/requirements-bench.txt)"
echo "load average at start: $(cut -d' ' -f1-3 /proc/loadavg)"
"$bin" train --algo sac --env Hopper-v5 --steps "$steps" --seed "$seed" --quiet \
  --out "/tmp/dembpo-hopper-s$seed" | tee "/tmp/dembpo-hopper-s$seed.log"
OMP_NUM_THREADS=1 "$py" benches/sac_sb3_run.py --env Hopper-v5 --steps "$steps" --seed "$seed" \
  --threads 1 --out "/tmp/sb3-hopper-s$seed" | tee "/tmp/sb3-hopper-s$seed.log"
echo "load average at end: $(cut -d' ' -f1-3 /proc/loadavg)"
"$py" benches/sac_plot_curves.py --dembpo "/tmp/dembpo-hopper-s$seed/eval.csv" \
  --sb3 "/tmp/sb3-hopper-s$seed/eval.csv" --title "SAC on Hopper-v5, seed $seed" \
  --out docs/sac-hopper.png
