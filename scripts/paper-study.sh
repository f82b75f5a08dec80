#!/usr/bin/env bash
# Issue 19's runs, on Hopper-v5 and then Walker2d-v5, started or resumed; run it again after any
# stop and it continues every run from its newest checkpoint:
#
#   scripts/paper-study.sh [RUNS_ROOT]         (default /work/runs; keep it outside the checkout)
#
# Phases, one after the other, each a `dembpo experiment` with one GEMM thread per run, niced,
# evaluation every 1 000 steps (the preset) and a checkpoint every 5 000:
#   1. mbpo, seeds 0-2, to 100 000 steps, all three at once   → RUNS_ROOT/compare-Hopper-v5
#   2. dembpo, bmpo and sac, seeds 0-2, to 100 000, two at once → RUNS_ROOT/compare-Hopper-v5-rest
#   3. dembpo-forward-only, seeds 0-2, to 100 000              → RUNS_ROOT/ablation-Hopper-v5
#   4. sac, seed 0, to 300 000 (the paper's longer budget)     → RUNS_ROOT/sac-Hopper-v5-300k
#   5. the ablation on Walker2d-v5 (mbpo, dembpo-no-constraint, dembpo-forward-only, dembpo),
#      seeds 0-1, to 50 000                                   → RUNS_ROOT/ablation-Walker2d-v5
#   6. the weighting study on Walker2d-v5, constant λ = 0.5 and inverted λ, seeds 0-1, to 50 000
#      → RUNS_ROOT/weighting-Walker2d-v5; its third curve, λ decay, is phase 5's dembpo runs
#      (`--lambda decay` is dembpo's default, so those runs are the same configuration)
#
# Every phase runs one frozen binary, so a run resumed in a later session continues byte for byte:
# the first start records this checkout's commit in RUNS_ROOT/paper-study.commit and builds it in
# the worktree RUNS_ROOT/src-<commit>; later starts use that build, and rebuild it (same commit)
# when the folder is gone. If RUNS_ROOT itself is gone, the study starts again from the commit
# checked out now. To move the study to a newer commit, stop it and write that commit into the
# record: the runs then resume with its build. Do so only where the two binaries give the same
# bytes for the steps the runs have made, and say so in results/README.md (done on 2026-12-22,
# from 6928ed3 to a47349f and then e5587ef, before Hopper's first horizon step). Stop it with SIGTERM to its process group (`kill -TERM -<pgid>`): the runs
# write their checkpoints first. SIGSTOP/SIGCONT the group to pause it for benchmarks and CI.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
runs="${1:-/work/runs}"
case "$runs" in
  "$root" | "$root"/*)
    echo "error: RUNS_ROOT $runs is inside the checkout; give a folder outside it" >&2
    exit 2
    ;;
esac
mkdir -p "$runs"
runs="$(cd "$runs" && pwd)"

record="$runs/paper-study.commit"
# the record's name while the study was scripts/hopper-study.sh (Hopper only)
if [[ ! -f "$record" && -f "$runs/hopper-study.commit" ]]; then
  mv "$runs/hopper-study.commit" "$record"
fi
if [[ ! -f "$record" ]]; then
  if [[ -n "$(git -C "$root" status --porcelain --untracked-files=no)" ]]; then
    echo "error: the checkout has uncommitted changes; the study's binary must be a commit" >&2
    exit 2
  fi
  git -C "$root" rev-parse HEAD > "$record"
fi
commit="$(cat "$record")"
src="$runs/src-${commit:0:12}"
bin="$src/target/release/dembpo"
if [[ ! -x "$bin" ]]; then
  echo "==> building the study's binary (commit ${commit:0:12}) in $src"
  if [[ ! -d "$src" ]]; then
    git -C "$root" worktree prune # a worktree whose folder went with an earlier RUNS_ROOT
    git -C "$root" worktree add --detach "$src" "$commit"
  fi
  (cd "$src" && scripts/setup-mujoco.sh && cargo build --release --locked -p dembpo)
fi
echo "==> binary $bin (commit ${commit:0:12}), runs in $runs, $(date -u +%FT%TZ)"

every=(--set train.checkpoint_interval=5000)
study() {
  nice -n 19 "$bin" experiment "$@" "${every[@]}"
}
study compare --env Hopper-v5 --seeds 3 --steps 100000 --only mbpo --jobs 3 \
  --out "$runs/compare-Hopper-v5"
study compare --env Hopper-v5 --seeds 3 --steps 100000 --only dembpo,bmpo,sac --jobs 2 \
  --out "$runs/compare-Hopper-v5-rest"
study ablation --env Hopper-v5 --seeds 3 --steps 100000 --only dembpo-forward-only --jobs 2 \
  --out "$runs/ablation-Hopper-v5"
study compare --env Hopper-v5 --seeds 1 --steps 300000 --only sac --jobs 1 \
  --out "$runs/sac-Hopper-v5-300k"
study ablation --env Walker2d-v5 --seeds 2 --steps 50000 --jobs 2 \
  --out "$runs/ablation-Walker2d-v5"
study weighting --env Walker2d-v5 --seeds 2 --steps 50000 --only constant-0.5,inverted --jobs 2 \
  --out "$runs/weighting-Walker2d-v5"
echo "==> the study is complete ($(date -u +%FT%TZ)); collect it with scripts/collect-results.sh"
