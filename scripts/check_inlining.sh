#!/usr/bin/env sh
# Fails if a release example calls an out-of-line SIMD kernel.
#
# fearless_simd compiles each vector operation as a small function with its instruction
# set's target features; dispatched code inlines them. Code that the compiler does not
# inline into the dispatched walk (a closure passed to `array::map`, say) runs without those
# features, and each of its vector operations becomes a call: correct, but several times
# slower (the trilinear lookup's rows once did this, and ratio tracking through a voxel grid
# ran at a quarter of its speed). A call to a `__fearless_simd_kernel` symbol in the
# disassembly is that failure.
#
#   sh scripts/check_inlining.sh [BINARY ...]   # default: the examples CI runs
set -eu
cd "$(dirname "$0")/.."
if ! command -v objdump >/dev/null 2>&1; then
    echo "check_inlining: objdump not found (binutils); skipped"
    exit 0
fi
[ "$#" -gt 0 ] || set -- target/release/examples/curves target/release/examples/efficiency \
    target/release/examples/vdb_cloud
status=0
for bin in "$@"; do
    if [ ! -x "$bin" ]; then
        echo "check_inlining: $bin not built"
        status=1
        continue
    fi
    calls=$(objdump -d --no-show-raw-insn -C "$bin" | awk '
        /^[0-9a-f]+ <.*>:$/ { fn = $0 }
        /call.*__fearless_simd_kernel/ { print fn }' | sort | uniq -c)
    if [ -n "$calls" ]; then
        echo "check_inlining: $bin calls out-of-line SIMD kernels from:"
        echo "$calls"
        status=1
    else
        echo "check_inlining: $bin: every SIMD kernel inlined"
    fi
done
exit $status
