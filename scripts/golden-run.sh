#!/usr/bin/env bash
# Records the golden run that shell/tests/golden_run.rs replays: a short DEMBPO run on Hopper-v5
# with the presets' network sizes (fixtures/runs/hopper-dembpo/args, one argument per line),
# whose outputs must repeat byte for byte on every x86-64 CPU and at every commit that does not
# mean to change training.
#
#   scripts/golden-run.sh            train the run with this checkout and rewrite the fixture
#   scripts/golden-run.sh --check    train it and compare with the fixture (exit 1 if it differs):
#                                    does this machine (a new cluster's nodes, say) give the
#                                    recorded bytes?
#
# Rewrite it only when a commit changes training's arithmetic on purpose, and say so in that
# commit: every study binary switch (results/README.md) relies on the fixture not having moved.
# The fixture keeps the run's CSV logs and config.toml as they are (so that a failing test can
# show the first line that differs), `sha256` of every output the test compares (the CSVs,
# config.toml and the weight files of weights/, weights/latest/ and weights/best/), and
# `made-on`: the commit (and the files changed since it), the date, the CPU and the GEMM kernel
# that made it.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
fixture=fixtures/runs/hopper-dembpo
check=
case "${1:-}" in
  "") ;;
  --check) check=1 ;;
  *) echo "usage: scripts/golden-run.sh [--check]" >&2; exit 2 ;;
esac
[[ -f $fixture/args ]] || { echo "error: $fixture/args is missing" >&2; exit 2; }

scripts/setup-mujoco.sh
cargo build --release --locked -p dembpo
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mapfile -t args < "$fixture/args"
echo "==> target/release/dembpo train ${args[*]}"
target/release/dembpo train "${args[@]}" --out "$work/run" --quiet

run="$work/run"
# the files shell/tests/common's run_outputs compares, by the names it gives them
hashes() {
  for f in config.toml eval.csv model.csv progress.csv; do
    printf '%s  %s\n' "$(sha256sum < "$run/$f" | cut -d' ' -f1)" "$f"
  done
  for sub in "" latest best; do
    dir="$run/weights${sub:+/$sub}"
    for path in $(find -L "$dir" -maxdepth 1 -type f ! -name '.*' | sort); do
      printf '%s  weights/%s%s\n' "$(sha256sum < "$path" | cut -d' ' -f1)" "${sub:+$sub/}" \
        "$(basename "$path")"
    done
  done
}
cpu="$(lscpu | sed -n 's/^Model name:[[:space:]]*//p' | head -n 1)"
kernel="$(tail -n 1 "$run/provenance.csv" | awk -F, '{print $8}')"
if [[ -n $check ]]; then
  hashes | LC_ALL=C sort -k2 > "$work/sha256"
  if cmp -s "$work/sha256" "$fixture/sha256"; then
    echo "==> the golden run repeats all $(wc -l < "$fixture/sha256") recorded outputs on $cpu ($kernel)"
    exit 0
  fi
  echo "error: the golden run's outputs on $cpu ($kernel) differ from $fixture, made with:" >&2
  sed 's/^/  /' "$fixture/made-on" >&2
  diff "$fixture/sha256" "$work/sha256" >&2 || true
  exit 1
fi
for f in eval.csv progress.csv model.csv config.toml; do
  cp "$run/$f" "$fixture/$f"
done
hashes | LC_ALL=C sort -k2 > "$fixture/sha256"

changed="$(git status --porcelain --untracked-files=no -- . ":!$fixture" | awk '{print $2}' | tr '\n' ' ')"
cat > "$fixture/made-on" <<EOF
commit $(git rev-parse --short=12 HEAD)${changed:+ with uncommitted changes to ${changed% }}
date $(date -u +%FT%TZ)
cpu $cpu
gemm $kernel
EOF
echo "==> wrote $fixture: $(wc -l < "$fixture/sha256") outputs hashed, made on $cpu ($kernel)"
