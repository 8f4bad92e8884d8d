#!/usr/bin/env bash
# The Jetson Xavier's CPU (aarch64, ARMv8.2-A Carmel) in CI, under emulation (qemu-user):
#  1. the release library for aarch64, linked by GNU ld (BFD) through the cross gcc,
#     and for x86-64 linked by GNU ld too (rustup's default is rust-lld); both checked
#     to export exactly the mroi_* functions under the soname, and to stay lean (the
#     stripped library at most 2.5 MB, no tract in it);
#  2. the library's Rust tests for aarch64 (the cross-test profile: release without
#     LTO), built through Debian's clippy-driver so that the build also lints the
#     library, its tests and examples for aarch64 with -D warnings (what runs on the
#     drone; the tools are x86-64 workstation programs), and run under qemu, the C and
#     C++ tests among them built with the aarch64 cross compilers;
#  3. `make install` of the aarch64 build into a sysroot prefix, the C demo built
#     against it with pkg-config, and its rectangles (and overlay) compared with the
#     x86-64 build's for every detector, both simd settings, the int8 and f32 models:
#     they must be byte-identical;
#  4. the demo's guest instructions per frame (a TCG plugin, scripts/qemu-insn-count.c)
#     with the integer executor's SDOT and SMLAL kernels against its portable code.
# Emulation checks correctness, not speed (the instruction counts stand in for it). Installs what it needs
# (scripts/install-deps.sh cross). With --build-only it builds what steps 1-2 need and
# stops: .ci/run starts that beside scripts/test.sh, whose builds share nothing with
# these (a cold build of either runs one large crate at a time for long stretches,
# leaving the second core idle).
#   scripts/cross-aarch64.sh [OUT_DIR]
#   scripts/cross-aarch64.sh --build-only
set -euo pipefail
cd "$(dirname "$0")/.."
build_only=
if [ "${1:-}" = --build-only ]; then
    build_only=1
    shift
fi
out=${1:-out/cross-aarch64}
if [ -z "$build_only" ]; then
    rm -rf "$out"
    mkdir -p "$out"
    out=$(cd "$out" && pwd)
fi
scripts/install-deps.sh cross
# The release builds are plain; only cross_test and the x86-64 test build below lint
# (scripts/lint-env.sh), each with its own compiler's driver.
unset RUSTC_WORKSPACE_WRAPPER CLIPPY_ARGS
step() {
    echo "cross-aarch64: $* (at ${SECONDS} s)"
}

target=aarch64-unknown-linux-gnu
# Debian's Rust (rustc-web 1.96, with an aarch64 standard library; rustup cannot fetch
# one here), in a target folder of its own so that it never invalidates rustup's builds.
debian_cargo=/usr/bin/cargo
export RUSTC=/usr/bin/rustc RUSTDOC=/usr/bin/rustdoc
export CARGO_TARGET_DIR=target/cross
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
# No `-L /usr/aarch64-linux-gnu`: with qemu 7.2 that sysroot's libc makes every
# std::thread::spawn hang; the multiarch libc6:arm64 needs no -L.
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=qemu-aarch64
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export CXX_aarch64_unknown_linux_gnu=aarch64-linux-gnu-g++
release_dir=$CARGO_TARGET_DIR/$target/release

# Exactly the header's functions, under the soname; prints the linker that made it.
check_exports() {  # LIBRARY NAME
    local library=$1 name=$2
    local declared exported
    declared=$(grep -E '^[^ */#].*\bmroi_[a-z_]+\(' include/maritime_roi.h |
        grep -oE 'mroi_[a-z_]+\(' | tr -d '(' | sort -u)
    exported=$(readelf --dyn-syms -W "$library" |
        awk '$7 != "UND" && $7 != "Ndx" && ($5 == "GLOBAL" || $5 == "WEAK") { sub(/@.*/, "", $8); print $8 }' | sort)
    if [ "$declared" != "$exported" ]; then
        echo "cross-aarch64: $name exports other symbols than the header's functions:" >&2
        diff <(echo "$declared") <(echo "$exported") >&2 || true
        exit 1
    fi
    readelf -d "$library" | grep -q 'Library soname: \[libmaritime_roi.so.0\]' ||
        { echo "cross-aarch64: $name has no soname libmaritime_roi.so.0" >&2; exit 1; }
    local linker="GNU ld (BFD)"
    if readelf -p .comment "$library" 2>/dev/null | grep -q 'LLD'; then
        linker="LLD"
    fi
    echo "cross-aarch64: $name: $(echo "$exported" | wc -l) exported functions, all mroi_*, soname libmaritime_roi.so.0, linked by $linker"
    [ "$linker" = "GNU ld (BFD)" ] || { echo "cross-aarch64: $name was not linked by GNU ld" >&2; exit 1; }
}

# The firmware's library is lean: the stripped release library at most 2.5 MB (tract,
# the reference the tests compare against, is a feature the release build leaves out).
check_lean() {  # LIBRARY NAME OBJCOPY
    local library=$1 name=$2 objcopy=$3 stripped size
    stripped=$(mktemp)
    "$objcopy" --strip-unneeded --remove-section=.comment "$library" "$stripped"
    size=$(stat -c %s "$stripped")
    rm -f "$stripped"
    echo "cross-aarch64: $name: $(stat -c %s "$library") bytes as built, $size stripped"
    [ "$size" -le 2621440 ] || { echo "cross-aarch64: $name stripped is over 2.5 MB" >&2; exit 1; }
    if strings "$library" | grep -q 'tract_core\|tract-core'; then
        echo "cross-aarch64: $name holds tract" >&2
        exit 1
    fi
}

step "release library for $target (GNU ld through aarch64-linux-gnu-gcc)"
$debian_cargo build --release --locked --target $target -p maritime-roi --quiet
check_exports "$release_dir/libmaritime_roi.so" "aarch64 release libmaritime_roi.so"
check_lean "$release_dir/libmaritime_roi.so" "aarch64 release libmaritime_roi.so" aarch64-linux-gnu-objcopy

step "release library for x86-64 with rustup's toolchain, linked by GNU ld instead of rust-lld"
(
    unset RUSTC RUSTDOC CARGO_TARGET_DIR
    cargo rustc --release --locked -p maritime-roi --lib --crate-type cdylib --quiet -- \
        -Clinker-features=-lld -Clink-self-contained=-linker
)
check_exports target/release/libmaritime_roi.so "x86-64 release libmaritime_roi.so"
check_lean target/release/libmaritime_roi.so "x86-64 release libmaritime_roi.so" objcopy

# The library's tests for aarch64: one command for --build-only (which builds them) and
# for the run (which then finds them built). The library and its tests are compiled
# through Debian's clippy-driver (scripts/lint-env.sh): the build is the aarch64 lint.
cross_test() {
    (
        . scripts/lint-env.sh   # Debian's clippy-driver, beside $RUSTC
        CC=aarch64-linux-gnu-gcc CXX=aarch64-linux-gnu-g++ \
            $debian_cargo "$@" --profile cross-test -p maritime-roi --locked --target $target
    )
}
if [ -n "$build_only" ]; then
    step "the test programs for $target (cross-test profile), linted with clippy -D warnings"
else
    step "Rust tests for $target under qemu"
fi
# The C tests link the cdylib beside the test programs: build it first.
cross_test build --quiet
if [ -n "$build_only" ]; then
    cross_test test --no-run --quiet
    step "built (--build-only)"
    exit 0
fi
# tests/no_alloc.rs natively: 40 rounds over its 31 contexts, then a soak of 100,000
# frames. Under emulation (about 30 times slower, its float arithmetic far more) the 40
# rounds took 500 s: 3 rounds still take every context through every attitude, frame
# slot and error path, and a soak of 3,000 frames takes under a minute. Everything else
# runs in full.
log="$out/tests.log"
MROI_NO_ALLOC_ROUNDS=3 MROI_SOAK_FRAMES=3000 cross_test test 2>&1 | tee "$log"
passed=$(grep -E '^test result:' "$log" | sed -E 's/.* ([0-9]+) passed.*/\1/' | paste -sd+ | bc)
failed=$(grep -E '^test result:' "$log" | sed -E 's/.* ([0-9]+) failed.*/\1/' | paste -sd+ | bc)
echo "cross-aarch64: Rust tests under qemu: ${passed} passed, ${failed} failed"
# qemu's default CPU (max) has the dot-product extension, so the integer executor took
# its SDOT kernel above; a Cortex-A72 (Armv8.0) has none: the int8 tests again, on the
# SMLAL kernel, each against the portable code and the f32 reference.
log="$out/tests-a72.log"
QEMU_CPU=cortex-a72 cross_test test --test autoencoder int8 2>&1 | tee "$log"
a72=$(grep -E '^test result:' "$log" | sed -E 's/.* ([0-9]+) passed.*/\1/' | paste -sd+ | bc)
a72_failed=$(grep -E '^test result:' "$log" | sed -E 's/.* ([0-9]+) failed.*/\1/' | paste -sd+ | bc)
echo "cross-aarch64: int8 tests on a Cortex-A72 (no SDOT, the SMLAL kernel): ${a72} passed, ${a72_failed} failed"
failed=$((failed + a72_failed))

step "install into an aarch64 sysroot prefix; the C demo built against it with pkg-config"
sysroot="$out/sysroot"
make -s install TARGET=$target PREFIX=/usr DESTDIR="$sysroot" BUILD_DIR="$release_dir"
PKG_CONFIG_SYSROOT_DIR="$sysroot" PKG_CONFIG_LIBDIR="$sysroot/usr/lib/pkgconfig" \
    make -s -B -C c_examples USE_PKG_CONFIG=1 WITH_LIBAV=0 CC=aarch64-linux-gnu-gcc CXX=aarch64-linux-gnu-g++ \
    DEMO="$out/demo-aarch64" EXAMPLE_CPP="$out/example-aarch64"
# The x86-64 side: the test build (scripts/test.sh made it; rectangles do not depend on
# the optimisation level: the same operations in the same order). The whole workspace,
# as scripts/test.sh builds it: a subset of its members would unify other features
# (the server's) and compile the library, the tools and some of their crates again.
(unset RUSTC RUSTDOC CARGO_TARGET_DIR; . scripts/lint-env.sh; cargo build --workspace --all-targets --locked --quiet)
make -s -B -C c_examples LIBDIR="$PWD/target/debug" WITH_LIBAV=0 \
    DEMO="$out/demo-x86_64" EXAMPLE_CPP="$out/example-x86_64"
readelf -h "$out/demo-aarch64" | grep -q "AArch64" || { echo "demo-aarch64 is not an aarch64 program" >&2; exit 1; }

step "the demo's rectangles, aarch64 under qemu against x86-64"
target/debug/mroi synth --out "$out/clip" --width 960 --height 540 --frames 12 >/dev/null
clip="$out/clip/clip.y4m"
focal=$(sed -E 's/.*"focal_length_px":([0-9.]+).*/\1/' "$out/clip/clip.json")
differ=0
compared=0
for run in frame_diff mean_filter gmm autoencoder autoencoder-f32; do
    case "$run" in
        autoencoder-f32) args=(--detector autoencoder --model models/default.onnx) ;;
        *) args=(--detector "$run") ;;
    esac
    for simd in auto off; do
        for arch in x86_64 aarch64; do
            demo_args=("$clip" --attitude "$out/clip/attitude.csv" --focal "$focal" "${args[@]}" --simd "$simd"
                       --merge --out "$out/rois-$run-$simd-$arch.jsonl" --overlay "$out/overlay-$run-$simd-$arch.y4m")
            if [ "$arch" = aarch64 ]; then
                LD_LIBRARY_PATH="$sysroot/usr/lib" qemu-aarch64 "$out/demo-aarch64" "${demo_args[@]}" \
                    >/dev/null 2>"$out/demo.log" || { cat "$out/demo.log" >&2; exit 1; }
            else
                "$out/demo-x86_64" "${demo_args[@]}" >/dev/null 2>"$out/demo.log" ||
                    { cat "$out/demo.log" >&2; exit 1; }
            fi
        done
        compared=$((compared + 1))
        rects=$(grep -o '\[[0-9]*,[0-9]*,[0-9]*,[0-9]*,' "$out/rois-$run-$simd-x86_64.jsonl" | wc -l)
        if cmp -s "$out/rois-$run-$simd-x86_64.jsonl" "$out/rois-$run-$simd-aarch64.jsonl" &&
            cmp -s "$out/overlay-$run-$simd-x86_64.y4m" "$out/overlay-$run-$simd-aarch64.y4m"; then
            echo "cross-aarch64: demo --detector $run --simd $simd: aarch64 = x86-64 ($rects rectangles in 12 frames, overlay identical)"
        else
            echo "cross-aarch64: demo --detector $run --simd $simd: aarch64 DIFFERS from x86-64" >&2
            diff "$out/rois-$run-$simd-x86_64.jsonl" "$out/rois-$run-$simd-aarch64.jsonl" | head -n 6 >&2 || true
            differ=$((differ + 1))
        fi
    done
done
echo "cross-aarch64: demo comparison: $((compared - differ)) identical, $differ different"

step "instructions per frame under qemu: the integer executor's NEON kernels against its portable code"
# A TCG plugin counts the guest instructions the demo executes (the autoencoder with the
# built-in int8 model, one thread); the difference between a clip of 10 frames and one
# of 6 (the same first frames) is 4 frames' whole work, without the start and the
# history's first frames.
gcc -shared -fPIC -O2 -Wall -Wextra -Werror scripts/qemu-insn-count.c -o "$out/insn-count.so"
for frames in 6 10; do
    target/debug/mroi synth --out "$out/clip-$frames" --width 960 --height 540 --frames "$frames" >/dev/null
done
count() {  # FRAMES QEMU_CPU MROI_CPU_LEVEL
    LD_LIBRARY_PATH="$sysroot/usr/lib" QEMU_CPU=$2 MROI_CPU_LEVEL=$3 qemu-aarch64 \
        -plugin "$out/insn-count.so" -d plugin -D "$out/insn-$1-$2-$3.log" \
        "$out/demo-aarch64" "$out/clip-$1/clip.y4m" --detector autoencoder --out /dev/null >/dev/null 2>&1
    sed -nE 's/^instructions: ([0-9]+)$/\1/p' "$out/insn-$1-$2-$3.log"
}
per_frame() {  # QEMU_CPU MROI_CPU_LEVEL
    echo $(( ($(count 10 "$1" "$2") - $(count 6 "$1" "$2")) / 4 ))
}
portable=$(per_frame max portable)
sdot=$(per_frame max baseline)
smlal=$(per_frame cortex-a72 baseline)
ratio() { echo "scale=3; $1 / $portable" | bc; }
echo "cross-aarch64: instructions per 960x540 frame, whole pipeline: portable $portable," \
    "SDOT $sdot ($(ratio "$sdot") of portable), SMLAL (Cortex-A72) $smlal ($(ratio "$smlal"))"
step "done"
[ "$failed" = 0 ] && [ "$differ" = 0 ]
