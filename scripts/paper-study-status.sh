#!/usr/bin/env bash
# Where issue 19's study (scripts/paper-study.sh) stands, in one screen:
#
#   scripts/paper-study-status.sh [RUNS_ROOT]        (default /work/runs)
#
# Prints the study's binary, whether its runs are going, paused (SIGSTOP) or stopped, then every
# experiment of the study in the order the study first reaches them (scripts/paper-study-plan.sh,
# the list the study runs from): its budget so far and each run's state, step, time left at its
# recent pace and last evaluation (`dembpo experiment status`, with the study's own binary), or
# "not started". Last come the study log's final lines.
# It only reads: it never starts, stops or changes a run.
set -euo pipefail
runs="${1:-/work/runs}"
if [[ ! -f "$runs/paper-study.commit" ]]; then
  echo "error: $runs holds no study (no paper-study.commit); start one with scripts/paper-study.sh $runs" >&2
  exit 2
fi
runs="$(cd "$runs" && pwd)"
commit="$(cat "$runs/paper-study.commit")"
src="$runs/src-${commit:0:12}"
bin="$src/target/release/dembpo"
if [[ ! -x "$bin" ]]; then
  echo "error: the study's binary $bin is not built; scripts/paper-study.sh $runs builds it when it resumes" >&2
  exit 2
fi
echo "study in $runs, binary of commit ${commit:0:12}"

# The study's training processes (its experiment drivers and their runs), by their state letter
# in /proc/PID/stat: T is stopped (paused with SIGSTOP).
running=0 paused=0
for pid in $(pgrep -f "^$bin (train|experiment) " || true); do
  state="$(awk '{ print $3 }' "/proc/$pid/stat" 2>/dev/null || true)"
  case "$state" in
    T | t) paused=$((paused + 1)) ;;
    "") ;;
    *) running=$((running + 1)) ;;
  esac
done
if (( paused > 0 )); then
  echo "processes: $((running + paused)), of which $paused paused (SIGSTOP); resume with: pkill -CONT -f \"$bin\""
elif (( running > 0 )); then
  echo "processes: $running going"
else
  echo "processes: none (stopped); resume with: setsid bash scripts/paper-study.sh $runs >> $runs/paper-study.out 2>&1 < /dev/null &"
fi

budget() { sed -n 's/^steps = \([0-9]*\)$/\1/p' "$1/experiment.toml"; }
# shellcheck source=scripts/paper-study-plan.sh
source "$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/paper-study-plan.sh"
for exp in $(paper_study_folders); do
  dir="$runs/$exp"
  echo
  if [[ ! -f "$dir/experiment.toml" ]]; then
    echo "== $exp: not started"
    continue
  fi
  echo "== $exp: budget $(budget "$dir") steps so far"
  "$bin" experiment status "$dir" | tail -n +2
done

if [[ -f "$runs/paper-study.out" ]]; then
  echo
  echo "== the study's log ($runs/paper-study.out), last lines"
  tail -n 4 "$runs/paper-study.out"
fi
