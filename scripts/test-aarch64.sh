#!/usr/bin/env bash
# The test suite cross-built for aarch64 on an x86-64 machine and run under qemu-user:
# dembpo-core's tests, the workspace tests in tests/ (Gymnasium parity, golden values, thread
# invariance, no allocation on the portable kernel, the export round trip, the C ABI), the shell's
# unit tests (gradient checks, SAC, the models, stage 2, rollouts, ...) and the shell's CLI tests
# that finish under emulation (below).
#
#   scripts/test-aarch64.sh
#
# The CLI tests start the aarch64 binary as a child process, which the kernel hands to qemu-user
# only through a binfmt_misc entry: as root the script adds Debian's entry for qemu-aarch64 when
# there is none and removes it again at the end; without root and without an entry it says so and
# leaves the CLI tests out. qemu-user runs the engine's arithmetic ~100× slower than hardware (the
# 400-step DEMBPO run of cli_eval.rs: 14 s natively, over 19 min emulated, AMD EPYC host), so the
# CLI tests with longer training runs or with deadlines on them are left to aarch64 hardware,
# where scripts/test.sh runs them all; the script names the ones it left out.
#
# It needs rustup's aarch64-unknown-linux-gnu target and Debian's g++-aarch64-linux-gnu and
# qemu-user-static, and adds them when they are missing (apt-get as root). It works in a scratch
# worktree of HEAD with this checkout's uncommitted changes applied, with its own .deps (MuJoCo's
# aarch64 wheel, from scripts/setup-mujoco.sh) and target folder, so the checkout's x86-64 set-up
# is left alone. Without the CLI tests it took 27 min (1 595 s) on a 2-core AMD EPYC beside niced
# runs; the CLI tests below add about 8 min.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target=aarch64-unknown-linux-gnu
die() { echo "test-aarch64: $*" >&2; exit 1; }

[[ "$(uname -m)" == x86_64 ]] || die "this script cross-builds from x86-64; on aarch64 run scripts/test.sh"
if ! rustup target list --installed | grep -qx "$target"; then
  rustup target add "$target" || die "rustup could not add $target"
fi
if ! command -v aarch64-linux-gnu-g++ >/dev/null || ! command -v qemu-aarch64-static >/dev/null; then
  [[ "$(id -u)" == 0 ]] || die "g++-aarch64-linux-gnu and qemu-user-static are missing; install them (apt-get) or run as root"
  apt-get install -y -q g++-aarch64-linux-gnu qemu-user-static >/dev/null \
    || { apt-get update -q >/dev/null && apt-get install -y -q g++-aarch64-linux-gnu qemu-user-static >/dev/null; } \
    || die "apt-get could not install g++-aarch64-linux-gnu and qemu-user-static"
fi

scratch="$(mktemp -d "${TMPDIR:-/tmp}/dembpo-aarch64.XXXXXX")"
binfmt=/proc/sys/fs/binfmt_misc
added_binfmt=
cleanup() {
  if [[ -n "$added_binfmt" ]]; then echo -1 > "$binfmt/qemu-aarch64" || true; fi
  git -C "$root" worktree remove --force "$scratch/src" >/dev/null 2>&1 || true
  rm -rf "$scratch"
}
trap cleanup EXIT
git -C "$root" worktree add --quiet --detach "$scratch/src" HEAD
git -C "$root" diff HEAD --binary | git -C "$scratch/src" apply --allow-empty
cd "$scratch/src"
DEMBPO_MUJOCO_ARCH=aarch64 scripts/setup-mujoco.sh

export CARGO_TARGET_DIR="$scratch/target"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64-static -L /usr/aarch64-linux-gnu"
start=$SECONDS
step() { echo "==> $* ($((SECONDS - start)) s)"; }
step "cargo clippy for $target (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --locked --target "$target" -- -D warnings
step "dembpo-core's tests"
cargo test --release --locked --target "$target" -p dembpo-core
step "the workspace tests in tests/"
cargo test --release --locked --target "$target" -p dembpo-tests
step "the shell's unit tests"
cargo test --release --locked --target "$target" -p dembpo --lib

# The CLI tests that finish under emulation: the kernel runs the aarch64 binary they start through
# binfmt_misc's qemu-aarch64 entry, qemu-user finds the aarch64 loader and libraries under
# QEMU_LD_PREFIX, and setup_script.rs's runs of scripts/setup-mujoco.sh (an x86-64 bash, whose
# `uname -m` says x86_64) pick the aarch64 wheels this worktree holds.
cli_tests=(cli_artifacts cli_bad_input cli_config cli_continue cli_env cli_plot sac_cli setup_script)
left_out=()
for f in shell/tests/*.rs; do
  t="$(basename "$f" .rs)"
  [[ " ${cli_tests[*]} " == *" $t "* ]] || left_out+=("$t")
done
cli_skipped=
if [[ ! -e "$binfmt/qemu-aarch64" ]]; then
  if [[ "$(id -u)" == 0 ]]; then
    [[ -e "$binfmt/register" ]] || mount -t binfmt_misc binfmt_misc "$binfmt" \
      || die "could not mount binfmt_misc at $binfmt"
    conf=/usr/lib/binfmt.d/qemu-aarch64.conf
    [[ -f "$conf" ]] || die "$conf is missing (Debian's qemu-user-static provides it)"
    grep -v '^#' "$conf" > "$binfmt/register" || die "could not register $conf with binfmt_misc"
    added_binfmt=1
  else
    cli_skipped="no binfmt_misc entry for qemu-aarch64, and adding one needs root"
  fi
fi
qemu="$(qemu-aarch64-static --version | head -1)"
if [[ -z "$cli_skipped" ]]; then
  step "the shell's CLI tests that finish under emulation: ${cli_tests[*]}"
  QEMU_LD_PREFIX=/usr/aarch64-linux-gnu DEMBPO_MUJOCO_ARCH=aarch64 \
    cargo test --release --locked --target "$target" -p dembpo "${cli_tests[@]/#/--test=}"
  step "all passed on $target under $qemu; left to aarch64 hardware: ${left_out[*]}"
else
  step "passed on $target under $qemu, except the CLI tests, which did not run: $cli_skipped"
fi
