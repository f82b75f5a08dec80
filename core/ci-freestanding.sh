#!/usr/bin/env bash
# Proves dembpo-core is freestanding (issue 3 acceptance):
#  1. dembpo-core (with the C ABI) builds for a bare-metal target with no std at all
#     (thumbv7em-none-eabihf; installed with `rustup target add` if missing);
#  2. its direct dependencies are only libm, heapless, nalgebra, rand_core, rand_xoshiro;
#  3. the C ABI builds as a staticlib with panic = "abort" (core/capi-staticlib);
#  4. that library defines/references no allocator or libc heap symbol (__rust_alloc, malloc,
#     free, ...) and no std symbol;
#  5. a C program compiled against include/dembpo.h links it with gcc and runs on the host.
# Usage: core/ci-freestanding.sh   (env: DEMBPO_FREESTANDING_DIR = build dir,
#        DEMBPO_REQUIRE_BARE_METAL=1 makes a missing bare-metal target an error)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${DEMBPO_FREESTANDING_DIR:-${CARGO_TARGET_DIR:-$ROOT/target}/freestanding}"
BARE=thumbv7em-none-eabihf
mkdir -p "$OUT"
cd "$ROOT"

echo "== 1. bare-metal build ($BARE, no std)"
if ! rustup target list --installed 2>/dev/null | grep -qx "$BARE"; then
    rustup target add "$BARE" >/dev/null 2>&1 || true
fi
if rustup target list --installed 2>/dev/null | grep -qx "$BARE"; then
    cargo build --quiet -p dembpo-core --features capi --target "$BARE" \
        --target-dir "$OUT/bare"
    echo "ok: dembpo-core builds for $BARE"
elif [ "${DEMBPO_REQUIRE_BARE_METAL:-0}" = 1 ]; then
    echo "FAIL: target $BARE not installed and cannot be added" >&2
    exit 1
else
    echo "SKIP: target $BARE unavailable (no network?); steps 3-5 still prove the claim"
fi

echo "== 2. direct dependencies"
allowed=" libm heapless nalgebra rand_core rand_xoshiro "
deps=$(cargo tree --quiet -p dembpo-core -e normal --depth 1 --prefix none \
        --format '{lib}' | tail -n +2 | sort -u)
for d in $deps; do
    case "$allowed" in *" $d "*) ;; *) echo "FAIL: unexpected core dependency $d" >&2; exit 1;; esac
done
echo "ok: $(echo $deps)"

echo "== 3. staticlib with panic = abort"
cargo build --quiet --locked --release --manifest-path core/capi-staticlib/Cargo.toml \
    --target-dir "$OUT/capi"
LIB="$OUT/capi/release/libdembpo_capi.a"
echo "ok: $LIB ($(stat -c %s "$LIB") bytes)"

echo "== 4. symbol check"
bad=$(nm -A "$LIB" 2>/dev/null | awk '{print $NF}' |
      grep -E '^(__rust_alloc|__rust_dealloc|__rust_realloc|__rust_alloc_zeroed|__rg_alloc|malloc|calloc|realloc|free|posix_memalign|aligned_alloc)$' |
      sort -u || true)
if [ -n "$bad" ]; then
    echo "FAIL: heap symbols in $LIB: $bad" >&2
    exit 1
fi
stds=$(nm -C "$LIB" 2>/dev/null | grep -c 'std::' || true)
if [ "$stds" != 0 ]; then
    echo "FAIL: $stds std symbols in $LIB" >&2
    exit 1
fi
echo "ok: no allocator/heap/std symbols; undefined: $(nm -u "$LIB" 2>/dev/null | awk 'NF==2{print $2}' | sort -u | tr '\n' ' ')"

echo "== 5. C program against include/dembpo.h"
gcc -std=c11 -Wall -Wextra -Werror -pedantic -O2 -Iinclude core/capi-staticlib/c/smoke.c \
    "$LIB" -lm -o "$OUT/smoke"
"$OUT/smoke" fixtures/core
echo "freestanding check passed"
