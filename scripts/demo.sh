#!/usr/bin/env bash
# The main job, from a fresh clone, in a few minutes on 2 cores:
#   1. set-up (MuJoCo 3.17.0 and Gymnasium's models from PyPI) and a release build;
#   2. DEMBPO on InvertedPendulum-v5 with a progress bar, until an evaluation returns 1000
#      (at most 5 000 env steps);
#   3. the learning curve as a PNG;
#   4. the export of the trained networks (dembpo-core's format and safetensors);
#   5. the exported policy evaluated through dembpo-core's inference in the real environment.
# Extra arguments go to `dembpo train` after the demo's own (e.g. --set train.eval_episodes=5).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
scripts/setup-mujoco.sh
cargo build --release --locked -p dembpo
bin=target/release/dembpo
run="runs/demo-$(date -u +%Y%m%dT%H%M%S)"

echo "==> training DEMBPO on InvertedPendulum-v5 into $run"
# MBPO's pendulum preset with 20 000 rollout start states instead of 100 000 (the pendulum's
# model pool needs no more) and a stop at the first evaluation of 1000.
"$bin" train --algo dembpo --env InvertedPendulum-v5 --steps 5000 --seed 0 --out "$run" \
  --set model_based.rollout_batch=20000 --set train.stop_at_return=1000 "$@"

echo "==> learning curve"
"$bin" plot "$run" --out "$run" --title "DEMBPO on InvertedPendulum-v5" --reference 1000 --reference-label "maximum return"

echo "==> export"
"$bin" export --run "$run" --out "$run/export"

echo "==> the exported policy, run by dembpo-core"
"$bin" eval --policy "$run/export/actor.dcw" --env InvertedPendulum-v5 --episodes 10
echo "==> done: $run/curves.png, $run/export/"
