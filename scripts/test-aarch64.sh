#!/usr/bin/env bash
# The tests that do not start the CLI, cross-built for aarch64 on an x86-64 machine and run under
# qemu-user: dembpo-core's tests, the workspace tests in tests/ (Gymnasium parity, golden values,
# thread invariance, no allocation on the portable kernel, the export round trip, the C ABI) and
# the shell's unit tests (gradient checks, SAC, the models, stage 2, rollouts, ...). The shell's
# CLI tests start the binary as a child process, which needs binfmt_misc, so they are left out.
#
#   scripts/test-aarch64.sh
#
# It needs rustup's aarch64-unknown-linux-gnu target and Debian's g++-aarch64-linux-gnu and
# qemu-user-static, and adds them when they are missing (apt-get as root). It works in a scratch
# worktree of HEAD with this checkout's uncommitted changes applied, with its own .deps (MuJoCo's
# aarch64 wheel, from scripts/setup-mujoco.sh) and target folder, so the checkout's x86-64 set-up
# is left alone. Under qemu it took 27 min (1 595 s) on a 2-core AMD EPYC beside niced runs.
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
cleanup() {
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
step "all passed on $target under $(qemu-aarch64-static --version | head -1)"
