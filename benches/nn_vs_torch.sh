#!/usr/bin/env bash
# The NN engine against PyTorch in one command: creates (once) the hash-pinned .venv-bench from
# benches/requirements-bench.txt (torch 2.15.0, CPU use only) and runs benches/nn_vs_torch.py in
# it, which runs `cargo bench --bench nn_engine` and the same workloads in PyTorch and prints the
# ratios (docs/design.md §3).
#
#   bash benches/nn_vs_torch.sh [--rounds N] [--skip-cargo] [--markdown]
#
# Arguments go to nn_vs_torch.py (--rounds: interleaved rounds of the two sides, default 3;
# --skip-cargo: reuse the last criterion results).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
py="$(bash "$root/scripts/venv.sh" bench "$root/benches/requirements-bench.txt")"
cd "$root"
exec "$py" benches/nn_vs_torch.py "$@"
