#!/usr/bin/env bash
# Issue 19's runs, on Hopper-v5 and then Walker2d-v5, started or resumed; run it again after any
# stop and it continues every run from its newest checkpoint:
#
#   scripts/paper-study.sh [RUNS_ROOT]         (default /work/runs; keep it outside the checkout)
#
# The study goes in budget stages, in the order scripts/paper-study-plan.sh lists (read once, at
# the start): mostly breadth first, so that whenever it stops the variants have been run to the
# same steps, except that MBPO goes to 100 000 steps on Hopper-v5 first, since the reproduction
# of its published curve is what the rest is built on. Each stage
# takes every run of an experiment to the stage's budget (`dembpo experiment` with a larger
# --steps trains finished runs on from their ends, to the bytes of runs started with that budget).
#   Hopper-v5, 3 seeds, one experiment per variant         → RUNS_ROOT/hopper-<variant>
#   sac, seed 0, to 300 000 (the paper's longer budget)    → RUNS_ROOT/sac-Hopper-v5-300k
#   Walker2d-v5, 2 seeds, the ablation and the weighting study
#                                       → RUNS_ROOT/ablation-Walker2d-v5, weighting-Walker2d-v5
# Every experiment runs 3 runs at once with one GEMM thread each, niced, evaluating every 1 000
# steps (the preset) and writing a checkpoint every 5 000. A stage an experiment has already
# passed (its experiment.toml has a larger budget) is skipped.
#
# Every phase runs one frozen binary, so a run resumed in a later session continues byte for byte:
# the first start records this checkout's commit in RUNS_ROOT/paper-study.commit and builds it in
# the worktree RUNS_ROOT/src-<commit>; later starts use that build, and rebuild it (same commit)
# when the folder is gone. If RUNS_ROOT itself is gone, the study starts again from the commit
# checked out now. To move the study to a newer commit, stop it and write that commit into the
# record: the runs then resume with its build. Do so only where the two binaries give the same
# bytes for the steps the runs have made, and say so in results/README.md. Stop it with SIGTERM
# to its process group (`kill -TERM -<pgid>`): the runs write their checkpoints first.
# SIGSTOP/SIGCONT the group to pause it for benchmarks and CI. Before any run goes on, the study
# checks that this CPU gives its binary's bytes (the golden run, below).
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

# `nice` orders processes only within one session's autogroup (Linux schedules autogroups, one
# per session, as equals when sched_autogroup_enabled is 1), and the study is started in a
# session of its own (setsid): lower the whole group, so that a build, a test suite or a
# benchmark beside it gets the cores and the study takes what they leave.
if [[ -w /proc/self/autogroup ]]; then
  echo 19 > /proc/self/autogroup 2>/dev/null || true
fi

# The runs must repeat their bytes wherever they are resumed. The first start records what the
# study's binary writes for the golden run (fixtures/runs/hopper-dembpo/args, the run
# shell/tests/golden_run.rs holds every commit to) on that CPU, in RUNS_ROOT/golden/, with the
# GEMM kernel it ran on (golden/kernel); every later start trains it again (≈ 30 s) on the
# fastest kernel this CPU has and goes on if it writes the same bytes. If it does not, and the
# recorded kernel is another one this CPU also runs (avx2+fma on an AVX-512 machine), it tries
# that kernel (DEMBPO_GEMM_KERNEL), and on a match runs the whole study on it. Otherwise it
# stops. Remove RUNS_ROOT/golden/ to accept a CPU that writes other bytes, knowing the runs then
# mix two sets of bits.
golden_sums() { # golden_sums OUT: trains the recorded golden run into OUT, prints its hashes
  local out="$1" args
  mapfile -t args < "$runs/golden/args"
  nice -n 19 "$bin" train "${args[@]}" --out "$out" --quiet > /dev/null
  (cd "$out" && sha256sum config.toml eval.csv model.csv progress.csv weights/*.dcw)
}
# The training outputs' hashes of a golden_sums listing: config.toml, which a later version may
# write with a key it added (at its default), is what the runs' config.toml already fixes.
training_sums() { grep -v ' config\.toml$' "$1"; }
same_sums() { cmp -s <(training_sums "$1") <(training_sums "$2"); }
kernel_of() { # kernel_of RUN: the GEMM kernel the run's first stretch ran on (provenance.csv)
  awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "gemm") c = i } NR == 2 { print $c }' \
    "$1/provenance.csv"
}
# RUNS_ROOT/gemm-kernel, when it exists, names the kernel the study should run on (line 1, a
# name as DEMBPO_GEMM_KERNEL takes it), written by hand after measuring, and the CPU it was
# measured on (line 2, `family F model M` as /proc/cpuinfo gives them; without it the name
# holds on any CPU). On a Zen 4, whose 512-bit FMAs run as two 256-bit halves, avx2+fma trains
# a DEMBPO round 1–2 % faster than avx512 (benches/RESULTS.md, 2026-12-24). Every kernel writes
# the same bytes, and the golden run holds it to that; a kernel measured on another CPU, one
# this CPU lacks, or one that writes other bytes is passed over with a warning.
# DEMBPO_GEMM_KERNEL set by the caller wins over the file, and the first start, which records
# the golden run, does not read it.
cpu_here() {
  printf 'family %s model %s' \
    "$(awk -F': ' '/^cpu family/ { print $2; exit }' /proc/cpuinfo)" \
    "$(awk -F': ' '/^model\t/ { print $2; exit }' /proc/cpuinfo)"
}
preferred_kernel_holds() {
  preferred="$(sed -n 1p "$runs/gemm-kernel" | tr -d '[:space:]')"
  local measured_on
  measured_on="$(sed -n 2p "$runs/gemm-kernel")"
  if [[ -n "$measured_on" && "$measured_on" != "$(cpu_here)" ]]; then
    echo "==> $runs/gemm-kernel names '$preferred' for a CPU of $measured_on; this one is" \
      "$(cpu_here): passing over it" >&2
    return 1
  fi
  if DEMBPO_GEMM_KERNEL="$preferred" golden_sums "$scratch/preferred" > "$scratch/sha256.preferred" \
    2> "$scratch/preferred.err" && same_sums "$scratch/sha256.preferred" "$runs/golden/sha256"; then
    return 0
  fi
  echo "==> warning: $runs/gemm-kernel names '$preferred', on which the golden run fails or writes" \
    "other bytes on this CPU; passing over it. $(head -n 1 "$scratch/preferred.err")" >&2
  return 1
}
cpu_now="$(lscpu | sed -n 's/^Model name:[[:space:]]*//p' | head -n 1) ($(grep -qw avx512f /proc/cpuinfo && echo AVX-512 || echo no AVX-512))"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
if [[ ! -f "$runs/golden/sha256" ]]; then
  mkdir -p "$runs/golden"
  cp "$root/fixtures/runs/hopper-dembpo/args" "$runs/golden/args"
  golden_sums "$scratch/run" > "$runs/golden/sha256.new"
  echo "$cpu_now" > "$runs/golden/cpu"
  kernel_of "$scratch/run" > "$runs/golden/kernel"
  mv "$runs/golden/sha256.new" "$runs/golden/sha256"
  echo "==> recorded the study binary's golden run on $cpu_now ($(cat "$runs/golden/kernel")) in $runs/golden/"
elif [[ -z "${DEMBPO_GEMM_KERNEL:-}" && -s "$runs/gemm-kernel" ]] && preferred_kernel_holds; then
  export DEMBPO_GEMM_KERNEL="$preferred"
  echo "==> the golden run repeats its bytes on $cpu_now with DEMBPO_GEMM_KERNEL=$preferred, the kernel $runs/gemm-kernel names: the study runs on that kernel"
else
  golden_sums "$scratch/run" > "$scratch/sha256"
  recorded_kernel="$(cat "$runs/golden/kernel" 2>/dev/null || true)"
  kernel_now="$(kernel_of "$scratch/run")"
  if same_sums "$scratch/sha256" "$runs/golden/sha256"; then
    echo "==> the golden run repeats its bytes on $cpu_now, kernel $kernel_now (recorded on $(cat "$runs/golden/cpu"))"
  else
    pinned=
    if [[ -n "$recorded_kernel" && "$recorded_kernel" != "$kernel_now" ]]; then
      echo "==> the golden run on $cpu_now's $kernel_now kernel differs; trying $recorded_kernel, the kernel it was recorded on"
      rm -rf "$scratch/run"
      if DEMBPO_GEMM_KERNEL="$recorded_kernel" golden_sums "$scratch/run" > "$scratch/sha256.pinned" \
        && same_sums "$scratch/sha256.pinned" "$runs/golden/sha256"; then
        pinned="$recorded_kernel"
      fi
    fi
    if [[ -z "$pinned" ]]; then
      echo "error: on this CPU ($cpu_now) the study's binary writes other bytes for the golden run" \
        "than on the CPU the study started on ($(cat "$runs/golden/cpu")); resumed here its runs" \
        "would no longer be reproducible. Not resuming. Files that differ:" >&2
      diff <(training_sums "$runs/golden/sha256") <(training_sums "$scratch/sha256") >&2 || true
      exit 3
    fi
    export DEMBPO_GEMM_KERNEL="$pinned"
    echo "==> the golden run repeats its bytes on $cpu_now with DEMBPO_GEMM_KERNEL=$pinned: the study runs on that kernel"
  fi
fi
rm -rf "$scratch" # now, rather than at exit hours later (the trap covers the early exits)

every=(--set train.checkpoint_interval=5000)
study() {
  nice -n 19 "$bin" experiment "$@" "${every[@]}" --jobs 3
}
# Runs one stage of an experiment: `stage STEPS OUT experiment-args…`, skipped when OUT's plan
# already has a larger budget (a later stage has started there).
stage() {
  local steps="$1" out="$2"
  shift 2
  local plan="$out/experiment.toml" planned=0
  if [[ -f "$plan" ]]; then
    planned="$(sed -n 's/^steps = \([0-9]*\)$/\1/p' "$plan")"
  fi
  if (( ${planned:-0} > steps )); then
    echo "==> $out is past $steps steps (its plan: $planned); skipping that stage"
    return
  fi
  study "$@" --steps "$steps" --out "$out"
}
# shellcheck source=scripts/paper-study-plan.sh
source "$root/scripts/paper-study-plan.sh"
mapfile -t plan < <(paper_study_plan)
for line in "${plan[@]}"; do
  read -r -a fields <<< "$line"
  echo "==> stage: ${fields[1]} to ${fields[0]} steps ($(date -u +%FT%TZ))"
  stage "${fields[0]}" "$runs/${fields[1]}" "${fields[@]:2}"
done
echo "==> the study is complete ($(date -u +%FT%TZ)); collect it with scripts/collect-paper-study.sh"
