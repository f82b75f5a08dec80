# Issue 19's study plan, in the order scripts/paper-study.sh runs it; sourced by that script and
# by scripts/paper-study-status.sh, so the two never list different experiments.
#
# `paper_study_plan` prints one stage per line: `STEPS FOLDER EXPERIMENT-ARGS…`, FOLDER relative
# to RUNS_ROOT. A stage takes every run of the experiment in FOLDER to STEPS (`dembpo experiment`
# with a larger --steps trains finished runs on from their ends, to the bytes of runs started
# with that budget). `paper_study_folders` prints each folder once, in the order first reached.
#
# The order:
#   1. mbpo to 100 000 — issue 19's first item, MBPO's published Hopper curve, before the others
#      go further: a shortfall there is a bug in the machinery every variant shares until shown
#      otherwise, and would void the others' later runs. One stage, not 50 000 then 100 000:
#      nothing runs between the two, and a stage's end leaves a core idle while its last run
#      finishes alone
#   2. sac, dembpo, dembpo-forward-only and bmpo to 50 000, then to 100 000; one experiment
#      per variant, Hopper-v5, 3 seeds                          → hopper-<variant>
#      (no 25 000 stage first: results/paper-hopper holds all five at 25 000 from the study's
#      third start, whose run folders went with the machine before the session of 2026-12-24
#      19:28 UTC, and runs that pass 25 000 on their way write those bytes again)
#   3. sac, seed 0, to 300 000 (the paper's longer budget)      → sac-Hopper-v5-300k
#   4. Walker2d-v5, 2 seeds, to 25 000, then 50 000:
#        the ablation (mbpo, dembpo-no-constraint, dembpo-forward-only, dembpo)
#                                                                → ablation-Walker2d-v5
#        the weighting study, constant λ = 0.5 and inverted λ     → weighting-Walker2d-v5
#      (its third curve, λ decay, is the ablation's dembpo runs: `--lambda decay` is dembpo's
#      default, so those runs are the same configuration)
paper_study_plan() {
  local hopper=(--env Hopper-v5 --seeds 3) v steps
  hopper_stage() { # hopper_stage STEPS VARIANT
    local kind=compare
    [[ "$2" == dembpo-forward-only ]] && kind=ablation
    echo "$1 hopper-$2 $kind ${hopper[*]} --only $2"
  }
  hopper_stage 100000 mbpo
  for steps in 50000 100000; do
    for v in sac dembpo dembpo-forward-only bmpo; do hopper_stage "$steps" "$v"; done
  done
  echo "300000 sac-Hopper-v5-300k compare --env Hopper-v5 --seeds 1 --only sac"
  for steps in 25000 50000; do
    echo "$steps ablation-Walker2d-v5 ablation --env Walker2d-v5 --seeds 2"
    echo "$steps weighting-Walker2d-v5 weighting --env Walker2d-v5 --seeds 2 --only constant-0.5,inverted"
  done
}

paper_study_folders() {
  paper_study_plan | awk '!seen[$2]++ { print $2 }'
}

# Checks the plan (scripts/test.sh runs it): every stage's budget is a number, each folder's
# budgets rise in plan order (a lower one after a higher would be skipped without a word), and
# scripts/collect-paper-study.sh (the path given) collects every folder.
paper_study_plan_check() {
  local collector="$1" steps folder rest
  declare -A last=()
  while read -r steps folder rest; do
    if [[ ! "$steps" =~ ^[0-9]+$ || -z "$rest" ]]; then
      echo "error: paper study plan line '$steps $folder $rest' is not 'STEPS FOLDER EXPERIMENT-ARGS…'" >&2
      return 1
    fi
    if (( steps <= ${last[$folder]:-0} )); then
      echo "error: paper study plan takes $folder to $steps steps after ${last[$folder]}; budgets must rise" >&2
      return 1
    fi
    last[$folder]=$steps
    if ! grep -q "=$folder/" "$collector"; then
      echo "error: paper study plan runs $folder, which $collector does not collect" >&2
      return 1
    fi
  done < <(paper_study_plan)
}
