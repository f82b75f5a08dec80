#!/usr/bin/env bash
# The whole test suite, from a fresh clone: set-up (MuJoCo + Gymnasium assets from PyPI), format
# and lint checks, every test of the workspace, and the core's freestanding checks.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

step() { printf '\n==> %s\n' "$*"; }

# The suite's wall time and the CPU it ran on, printed last whether it passed or not, so that a
# slow suite shows in every CI log.
suite_start=$(date +%s)
cpu_model=$(lscpu 2>/dev/null | sed -n 's/^Model name:[[:space:]]*//p' | head -n 1)
cpu_model=${cpu_model:-$(uname -m)}
if grep -qw avx512f /proc/cpuinfo 2>/dev/null; then cpu_model+=", AVX-512"
elif grep -qw avx2 /proc/cpuinfo 2>/dev/null; then cpu_model+=", AVX2, no AVX-512"; fi
slurm_started=
report_time() {
  local status=$? elapsed=$(( $(date +%s) - suite_start ))
  if [ -n "$slurm_started" ]; then scripts/slurm-dev.sh down || true; fi
  printf '\n==> test suite: %s after %dm%02ds wall on %s (%s cores)\n' \
    "$([ "$status" = 0 ] && echo passed || echo "FAILED (exit $status)")" \
    $((elapsed / 60)) $((elapsed % 60)) "$cpu_model" "$(nproc)"
}
trap report_time EXIT

step "set-up: MuJoCo 3.17.0 and Gymnasium 1.4.0 assets"
scripts/setup-mujoco.sh

step "cargo fmt --check"
cargo fmt --all -- --check

step "layers point down, no import circles (docs/design.md §2)"
python3 scripts/check-layers.py

step "scripts parse (bash -n); the paper study's plan is well formed and fully collected"
for f in scripts/*.sh benches/*.sh core/*.sh; do bash -n "$f"; done
(source scripts/paper-study-plan.sh && paper_study_plan_check scripts/collect-paper-study.sh)

step "cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --locked -- -D warnings

# (with the test-only fault hooks that shell/tests/cli_resume.rs drives through this binary)
step "release build (the model-based integration tests train with it, see shell/tests/model_based.rs)"
cargo build --release --locked -p dembpo --features fault-injection
export DEMBPO_BIN="$root/target/release/dembpo"

# shell/tests/slurm.rs runs experiments on a real single-node Slurm (Debian's slurm-wlm and
# munge, installed when missing); the suite brings it up here and takes it down on exit, and the
# tests fail rather than skip when it cannot. Without root there is no Slurm, and they skip.
if [ "$(id -u)" = 0 ]; then
  step "Slurm: a single-node cluster for the experiment tests (scripts/slurm-dev.sh)"
  if ! scripts/slurm-dev.sh status 2>/dev/null; then
    scripts/slurm-dev.sh up
    slurm_started=1
  fi
  export DEMBPO_REQUIRE_SLURM=1
else
  printf '\nWARNING: not root: no Slurm cluster, so the Slurm tests (shell/tests/slurm.rs) skip\n'
fi

step "cargo test (workspace)"
cargo test --workspace --locked

# core/ci-freestanding.sh (bare-metal build, no allocator symbols, the C program against
# include/dembpo.h) runs inside the workspace tests, from tests/core_capi.rs.

step "results/: every committed study's table regenerates from its committed files"
scripts/replot-results.sh --check

step "core: replay every input the weight-parser fuzzer ever crashed on"
cargo test --manifest-path core/fuzz/Cargo.toml --locked

step "all tests passed"
