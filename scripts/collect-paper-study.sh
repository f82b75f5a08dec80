#!/usr/bin/env bash
# Collects issue 19's study (scripts/paper-study.sh) into results/, one comparison per folder,
# with its tables and curves:
#
#   scripts/collect-paper-study.sh [--replace] [RUNS_ROOT]       (default /work/runs)
#
#   results/paper-hopper/               dembpo, mbpo, bmpo, sac and dembpo-forward-only
#                                       (RUNS_ROOT/hopper-<variant>)
#   results/paper-hopper-sac-300k/      sac, seed 0, to 300k (RUNS_ROOT/sac-Hopper-v5-300k)
#   results/paper-walker2d-ablation/    RUNS_ROOT/ablation-Walker2d-v5
#   results/paper-walker2d-weighting/   decay (the ablation's dembpo runs: the same
#                                       configuration), constant-0.5 and inverted
#                                       (RUNS_ROOT/weighting-Walker2d-v5)
#
# Each goes through scripts/collect-results.sh (small files only, never checkpoints or weights),
# so scripts/replot-results.sh regenerates it from results/ alone. An experiment not started yet
# is passed over; a study collected while its runs are going is partial, and the next
# collection replaces its files — unless a run is behind what results/ holds of it (a lost run
# started again), which leaves that copy as it is, or is not the same run, which stops the
# collection; --replace goes to scripts/collect-results.sh. Returns are quoted at the study's stages (25k, 50k, 100k on
# Hopper; 25k, 50k on Walker2d); a stage not reached yet reads "—".
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
replace=()
if [[ "${1:-}" == "--replace" ]]; then
  replace=(--replace)
  shift
fi
runs="${1:-/work/runs}"
if [[ ! -d "$runs" ]]; then
  echo "error: $runs is not a folder" >&2
  exit 2
fi
links="$(mktemp -d)"
trap 'rm -rf "$links"' EXIT

# collect STUDY TITLE "VARIANT=EXPERIMENT_FOLDER/VARIANT_FOLDER"… -- plot options…
collect() {
  local study="$1" title="$2"
  shift 2
  local dir="$links/$study" found=0
  mkdir -p "$dir"
  while [[ $# -gt 0 && "$1" != "--" ]]; do
    local name="${1%%=*}" from="$runs/${1#*=}"
    if [[ -d "$from" ]]; then
      ln -s "$from" "$dir/$name"
      found=1
    fi
    shift
  done
  shift # --
  if [[ "$found" == 0 ]]; then
    echo "==> $study: not started yet, passed over"
    return
  fi
  echo "==> $study"
  "$root/scripts/collect-results.sh" "${replace[@]}" "$dir" "$study" --title "$title" "$@"
}

hopper_mbpo="MBPO, authors' runs (Hopper-v2)=results/published/mbpo-hopper-v2.csv"
walker_mbpo="MBPO, authors' runs (Walker2d-v2)=results/published/mbpo-walker2d-v2.csv"
collect paper-hopper "Hopper-v5, 3 seeds (issue 19)" \
  dembpo=hopper-dembpo/dembpo mbpo=hopper-mbpo/mbpo bmpo=hopper-bmpo/bmpo sac=hopper-sac/sac \
  dembpo-forward-only=hopper-dembpo-forward-only/dembpo-forward-only -- \
  --at 25000,50000,100000 --thresholds 1000,2000,3000 --published "$hopper_mbpo"
collect paper-hopper-sac-300k "SAC on Hopper-v5 to 300k, seed 0 (issue 19)" \
  sac=sac-Hopper-v5-300k/sac -- \
  --at 25000,50000,100000,300000 --thresholds 1000,2000,3000
collect paper-walker2d-ablation "Walker2d-v5 ablation, 2 seeds (issue 19)" \
  mbpo=ablation-Walker2d-v5/mbpo \
  dembpo-no-constraint=ablation-Walker2d-v5/dembpo-no-constraint \
  dembpo-forward-only=ablation-Walker2d-v5/dembpo-forward-only \
  dembpo=ablation-Walker2d-v5/dembpo -- \
  --at 25000,50000 --thresholds 1000,2000,3000 --published "$walker_mbpo"
# (only once the weighting study itself has started: its decay curve alone is the ablation's)
[[ -d "$runs/weighting-Walker2d-v5" ]] || exit 0
collect paper-walker2d-weighting "Walker2d-v5, λ schedules, 2 seeds (issue 19)" \
  decay=ablation-Walker2d-v5/dembpo constant-0.5=weighting-Walker2d-v5/constant-0.5 \
  inverted=weighting-Walker2d-v5/inverted -- \
  --at 25000,50000 --thresholds 1000,2000,3000
