#!/usr/bin/env bash
# Copies a study's small files into the repository and regenerates its tables and curves:
#
#   scripts/collect-results.sh RUNS_DIR STUDY [dembpo plot options…]
#
# RUNS_DIR is an experiment folder (<variant>/seed<k>/ run folders, as `dembpo experiment` writes
# them, e.g. /work/runs/compare-Hopper-v5) or one run folder. Each run's config.toml, eval.csv,
# progress.csv, model.csv, timing.csv and provenance.csv (those it has) go to
# results/STUDY/<variant>/seed<k>/ (never checkpoints or weights); then `dembpo plot
# results/STUDY` writes results/STUDY/{results.md,curves.png} and each run's model diagnostics,
# with the options given (e.g. --at 25000,50000,100000
# --thresholds 1000,2000,3000 --published "MBPO, authors' runs (Hopper-v2)=results/published/mbpo-hopper-v2.csv").
# Run folders may be symbolic links (to pick and name runs from several places). Rerunning it
# replaces the copies, so a study still running can be collected again later. The options are
# kept in results/STUDY/plot-args, from which scripts/replot-results.sh regenerates the study's
# tables and curves without the run folders.
#
# A run already in results/ is the same run as the folder's only if their eval.csv, progress.csv
# and model.csv agree, byte for byte, as far as the shorter of each goes: a run started again
# (after its folder was lost) writes the same bytes as the one collected before. So:
#   - a folder that has gone further than results' copy replaces it;
#   - a folder behind results' copy (a lost run started again, not yet where it was) leaves the
#     copy as it is, so a collection never shortens a curve that results/ holds;
#   - a folder whose bytes differ from results' copy stops the collection with the first line
#     that differs, since the two are not the same run: pass --replace (first) to replace
#     results' copies whatever they hold, for a study run again with another binary or setting.
# DEMBPO_RESULTS_DIR puts the copies in another folder than the checkout's results/, and
# DEMBPO_BIN names the binary that plots them (default: the checkout's release build).
set -euo pipefail

replace=
if [[ "${1:-}" == "--replace" ]]; then
  replace=1
  shift
fi
if [[ $# -lt 2 ]]; then
  echo "usage: $0 [--replace] RUNS_DIR STUDY [dembpo plot options…]" >&2
  exit 2
fi
src="$1"
study="$2"
shift 2
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ ! -d "$src" ]]; then
  echo "error: $src is not a folder" >&2
  exit 2
fi
if [[ ! "$study" =~ ^[A-Za-z0-9._-]+$ ]]; then
  echo "error: STUDY must be a plain folder name (letters, digits, . _ -), got '$study'" >&2
  exit 2
fi
dest="${DEMBPO_RESULTS_DIR:-$root/results}/$study"

# every folder under $src that holds an eval.csv is a run
mapfile -t runs < <(find -L "$src" -name eval.csv -not -path '*/checkpoints/*' -printf '%h\n' | sort)
if [[ ${#runs[@]} -eq 0 ]]; then
  echo "error: no runs under $src (a run folder holds eval.csv)" >&2
  exit 2
fi
lines() { if [[ -f "$1" ]]; then wc -l < "$1"; else echo 0; fi; }
# same_prefix A B: the two files' complete lines agree as far as the shorter goes; otherwise
# prints the first line number where they differ
same_prefix() {
  local n a b
  a="$(lines "$1")"
  b="$(lines "$2")"
  n=$((a < b ? a : b))
  if ! cmp -s <(head -n "$n" "$1") <(head -n "$n" "$2"); then
    cmp <(head -n "$n" "$1") <(head -n "$n" "$2") 2>/dev/null | sed -n 's/.* line \([0-9]*\)$/\1/p'
    return 1
  fi
}
for run in "${runs[@]}"; do
  rel="${run#"$src"}"
  rel="${rel#/}"
  [[ -z "$rel" ]] && rel="$(basename "$run")"
  if [[ -z "$replace" && -f "$dest/$rel/eval.csv" ]]; then
    for f in eval.csv progress.csv model.csv; do
      [[ -f "$dest/$rel/$f" && -f "$run/$f" ]] || continue
      if ! line="$(same_prefix "$dest/$rel/$f" "$run/$f")"; then
        echo "error: $(readlink -f "$run")/$f and results/$study/$rel/$f differ at line $line: they are not the same run; collect with --replace to replace what results/ holds" >&2
        exit 3
      fi
    done
    kept="$(($(lines "$dest/$rel/eval.csv") - 1))"
    found="$(($(lines "$run/eval.csv") - 1))"
    if ((found < kept)); then
      echo "kept results/$study/$rel ($kept evaluations): $(readlink -f "$run") has $found so far, the same bytes as far as it goes"
      continue
    fi
  fi
  mkdir -p "$dest/$rel"
  for f in config.toml eval.csv progress.csv model.csv timing.csv provenance.csv; do
    if [[ -f "$run/$f" ]]; then
      cp "$run/$f" "$dest/$rel/$f"
    fi
  done
  echo "collected $run → results/$study/$rel ($(($(wc -l < "$run/eval.csv") - 1)) evaluations, last at step $(tail -1 "$run/eval.csv" | cut -d, -f1))"
done

bin="${DEMBPO_BIN:-$root/target/release/dembpo}"
if [[ ! -x "$bin" ]]; then
  cargo build --release --locked -p dembpo --manifest-path "$root/Cargo.toml"
fi
# the options, one per line, so that scripts/replot-results.sh regenerates the same tables
printf '%s\n' "$@" > "$dest/plot-args"
"$bin" plot "$dest" --out "$dest" "$@"
