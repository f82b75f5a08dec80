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
set -euo pipefail

if [[ $# -lt 2 ]]; then
  echo "usage: $0 RUNS_DIR STUDY [dembpo plot options…]" >&2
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
dest="$root/results/$study"

# every folder under $src that holds an eval.csv is a run
mapfile -t runs < <(find -L "$src" -name eval.csv -not -path '*/checkpoints/*' -printf '%h\n' | sort)
if [[ ${#runs[@]} -eq 0 ]]; then
  echo "error: no runs under $src (a run folder holds eval.csv)" >&2
  exit 2
fi
for run in "${runs[@]}"; do
  rel="${run#"$src"}"
  rel="${rel#/}"
  [[ -z "$rel" ]] && rel="$(basename "$run")"
  mkdir -p "$dest/$rel"
  for f in config.toml eval.csv progress.csv model.csv timing.csv provenance.csv; do
    if [[ -f "$run/$f" ]]; then
      cp "$run/$f" "$dest/$rel/$f"
    fi
  done
  echo "collected $run → results/$study/$rel ($(($(wc -l < "$run/eval.csv") - 1)) evaluations, last at step $(tail -1 "$run/eval.csv" | cut -d, -f1))"
done

bin="$root/target/release/dembpo"
if [[ ! -x "$bin" ]]; then
  cargo build --release --locked -p dembpo --manifest-path "$root/Cargo.toml"
fi
# the options, one per line, so that scripts/replot-results.sh regenerates the same tables
printf '%s\n' "$@" > "$dest/plot-args"
"$bin" plot "$dest" --out "$dest" "$@"
