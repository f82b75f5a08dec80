#!/usr/bin/env bash
# Regenerates the tables and curves of every study in results/ (or of the studies named) from
# the files committed there, with the `dembpo plot` options its collection recorded in
# results/<study>/plot-args (one argument per line, written by scripts/collect-results.sh):
#
#   scripts/replot-results.sh [--check] [STUDY…]
#
# Without --check it rewrites results/<study>/{results.md,curves.png,equal-steps.png} and the
# runs' model figures. With --check it plots a copy in a temporary folder and fails, showing
# the difference, where a committed results.md is not what its files give: the test suite runs
# it so, so that every committed table is one anyone can regenerate.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
check=
if [[ "${1:-}" == "--check" ]]; then
  check=1
  shift
fi
if [[ $# -gt 0 ]]; then
  studies=("$@")
else
  mapfile -t studies < <(find results -mindepth 2 -maxdepth 2 -name plot-args -printf '%h\n' | sed 's|^results/||' | sort)
fi
if [[ ${#studies[@]} -eq 0 ]]; then
  echo "error: no study in results/ has a plot-args file" >&2
  exit 2
fi
bin="${DEMBPO_BIN:-$root/target/release/dembpo}"
if [[ ! -x "$bin" ]]; then
  cargo build --release --locked -p dembpo
  bin="$root/target/release/dembpo"
fi
tmp=
if [[ -n "$check" ]]; then
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
fi
failed=0
for study in "${studies[@]}"; do
  dir="results/$study"
  if [[ ! -f "$dir/plot-args" ]]; then
    echo "error: $dir/plot-args is missing (collect the study with scripts/collect-results.sh)" >&2
    exit 2
  fi
  mapfile -t args < "$dir/plot-args"
  if [[ -n "$check" ]]; then
    cp -r "$dir" "$tmp/$study"
    "$bin" plot "$tmp/$study" --out "$tmp/$study" "${args[@]}" > "$tmp/$study.log"
    if diff -u "$dir/results.md" "$tmp/$study/results.md"; then
      echo "$study: results.md regenerates from its files"
    else
      echo "error: $dir/results.md is not what its files give (above: committed → regenerated); run scripts/replot-results.sh $study" >&2
      failed=1
    fi
  else
    "$bin" plot "$dir" --out "$dir" "${args[@]}" > /dev/null
    echo "$study: wrote $dir/results.md and $dir/curves.png"
  fi
done
exit "$failed"
