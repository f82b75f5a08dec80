#!/usr/bin/env bash
# Fetches MuJoCo 3.17.0 and Gymnasium 1.4.0's MJCF models from their PyPI wheels (pinned, sha256
# checked) and unpacks what dembpo needs into .deps/ (ignored by git):
#   .deps/mujoco/lib/libmujoco.so.3.17.0 (+ libmujoco.so link)   — linked by mujoco-rs
#   .deps/gymnasium/assets/*.xml                                 — the benchmark models
# Idempotent: when everything is in place (checked by a stamp holding the wheel checksums) it does
# nothing and needs no network. Run it from anywhere; it works relative to the repository.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deps="$root/.deps"
wheels="$deps/wheels"

die() { echo "setup-mujoco: $*" >&2; exit 1; }

# Pinned wheels. The mujoco wheel is CPython-3.11 / manylinux_2_28 for this machine's architecture
# (`uname -m`; DEMBPO_MUJOCO_ARCH=x86_64|aarch64 picks another, for a cross build); pip is told
# exactly that platform, so the same file is fetched whatever Python runs this script.
arch="${DEMBPO_MUJOCO_ARCH:-$(uname -m)}"
case "$arch" in
  x86_64)
    MUJOCO_SHA256="d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874" ;;
  aarch64 | arm64)
    arch=aarch64
    MUJOCO_SHA256="91a70ed9979c383ff1f5c03f25cc2e1280a8254c1a8e558d5dd7f4184f01efc9" ;;
  *)
    die "no pinned MuJoCo 3.17.0 wheel for the architecture '$arch' (x86_64 and aarch64 have one); set DEMBPO_MUJOCO_ARCH to one of them for a cross build" ;;
esac
MUJOCO_WHEEL="mujoco-3.17.0-cp311-cp311-manylinux_2_27_${arch}.manylinux_2_28_${arch}.whl"
GYM_WHEEL="gymnasium-1.4.0-py3-none-any.whl"
GYM_SHA256="1cb947c59e7c72d8eabb2c2274c00cd20948e69f8452a9ef4092223be24fdf0e"
LIB="libmujoco.so.3.17.0"

stamp="$deps/.stamp"
want_stamp="$MUJOCO_SHA256 $GYM_SHA256 v1"

complete() {
  [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want_stamp" ] \
    && [ -f "$deps/mujoco/lib/$LIB" ] && [ -L "$deps/mujoco/lib/libmujoco.so" ] \
    && [ -f "$deps/gymnasium/assets/hopper.xml" ] && [ -f "$deps/gymnasium/assets/walker2d_v5.xml" ]
}

if complete; then
  exit 0
fi

command -v python3 >/dev/null || die "python3 is needed to fetch the wheels; install Python 3 with pip and re-run scripts/setup-mujoco.sh"
mkdir -p "$wheels"

check() { # file sha256 -> 0 when the file exists and matches
  [ -f "$1" ] && [ "$(sha256sum "$1" | cut -d' ' -f1)" = "$2" ]
}

fetch() { # wheel-file sha256 pip-args...
  local file="$1" sum="$2"; shift 2
  if check "$wheels/$file" "$sum"; then return 0; fi
  if [ -f "$wheels/$file" ]; then
    echo "setup-mujoco: checksum mismatch for $wheels/$file (corrupt download?); deleting it and downloading again" >&2
    rm -f "$wheels/$file"
  fi
  echo "setup-mujoco: downloading $file from PyPI" >&2
  python3 -m pip download --quiet --no-deps --disable-pip-version-check -d "$wheels" "$@" \
    || die "could not download $file from PyPI (network?); re-run scripts/setup-mujoco.sh when PyPI is reachable"
  [ -f "$wheels/$file" ] || die "pip did not produce $file; check the pinned name in scripts/setup-mujoco.sh"
  check "$wheels/$file" "$sum" \
    || { rm -f "$wheels/$file"; die "checksum mismatch for $file (corrupt download?); it was deleted, re-run scripts/setup-mujoco.sh"; }
}

fetch "$MUJOCO_WHEEL" "$MUJOCO_SHA256" --only-binary=:all: --python-version 3.11 \
  --implementation cp --abi cp311 --platform "manylinux_2_28_${arch}" "mujoco==3.17.0"
fetch "$GYM_WHEEL" "$GYM_SHA256" --only-binary=:all: "gymnasium==1.4.0"

rm -rf "$deps/mujoco" "$deps/gymnasium"
mkdir -p "$deps/mujoco/lib" "$deps/mujoco/include" "$deps/gymnasium/assets"
python3 - "$wheels/$MUJOCO_WHEEL" "$wheels/$GYM_WHEEL" "$deps" <<'PY' || die "unpacking the wheels failed; delete .deps/ and re-run scripts/setup-mujoco.sh"
import os, sys, zipfile, shutil
mj, gym, deps = sys.argv[1:4]
with zipfile.ZipFile(mj) as z:
    n = 0
    for name in z.namelist():
        if name == "mujoco/libmujoco.so.3.17.0":
            dst = os.path.join(deps, "mujoco/lib/libmujoco.so.3.17.0")
        elif name.startswith("mujoco/include/mujoco/") and name.endswith(".h"):
            dst = os.path.join(deps, "mujoco/include/mujoco", os.path.basename(name))
        else:
            continue
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        with z.open(name) as src, open(dst, "wb") as out:
            shutil.copyfileobj(src, out)
        n += 1
    if not os.path.exists(os.path.join(deps, "mujoco/lib/libmujoco.so.3.17.0")):
        sys.exit("libmujoco.so.3.17.0 not found in the mujoco wheel")
with zipfile.ZipFile(gym) as z:
    m = 0
    for name in z.namelist():
        if name.startswith("gymnasium/envs/mujoco/assets/") and name.endswith(".xml"):
            dst = os.path.join(deps, "gymnasium/assets", os.path.basename(name))
            with z.open(name) as src, open(dst, "wb") as out:
                shutil.copyfileobj(src, out)
            m += 1
    if m == 0:
        sys.exit("no MJCF assets found in the gymnasium wheel")
PY
ln -sf "$LIB" "$deps/mujoco/lib/libmujoco.so"
echo "$want_stamp" > "$stamp"
echo "setup-mujoco: MuJoCo 3.17.0 and Gymnasium 1.4.0 assets are in .deps/" >&2
