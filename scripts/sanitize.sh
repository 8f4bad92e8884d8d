#!/usr/bin/env bash
# Memory checks of the C side: the C demo on a synthetic clip with every detector and
# every pixel format (the demo converts the clip into each, with padded strides), and
# the C++ example, run under Valgrind memcheck (no invalid access, no definite leak, in
# the C program and in the library) and built with AddressSanitizer +
# UndefinedBehaviorSanitizer (clang if installed, else gcc; the sanitizers instrument
# the C/C++ program, Valgrind sees both). One run per detector also uses --simd off.
# Then the C no-allocation test under UBSan and Valgrind.
#   scripts/sanitize.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/sanitize}
mkdir -p "$out"
scripts/install-deps.sh sanitize

. scripts/lint-env.sh   # the test build as scripts/test.sh makes it
cargo build --workspace --all-targets --locked --quiet   # the test build (scripts/test.sh)
cc=$(command -v clang || command -v gcc)
target/debug/mroi synth --out "$out/clip" --width 320 --height 240 --frames 10 >/dev/null
plain="$out/demo"
asan="$out/demo-asan"
"$cc" -std=c99 -O1 -g -Wall -Wextra -Werror -Iinclude c_examples/demo.c -o "$plain" \
    -Ltarget/debug -lmaritime_roi -lm -Wl,-rpath,"$PWD/target/debug"
"$cc" -std=c99 -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer \
    -Iinclude c_examples/demo.c -o "$asan" -Ltarget/debug -lmaritime_roi -lm -Wl,-rpath,"$PWD/target/debug"
clip="$out/clip/clip.y4m"
check() {  # NAME ARGS...: the demo under ASan+UBSan and under Valgrind
    local name=$1
    shift
    ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 "$asan" "$@" >/dev/null 2>&1 ||
        { echo "asan+ubsan: demo $name: FAILED"; ASAN_OPTIONS=detect_leaks=1 "$asan" "$@"; exit 1; }
    valgrind -q --error-exitcode=99 --leak-check=full --errors-for-leak-kinds=definite,indirect \
        "$plain" "$@" >/dev/null 2>"$out/valgrind.log" ||
        { echo "valgrind memcheck: demo $name: FAILED"; cat "$out/valgrind.log"; exit 1; }
    echo "asan+ubsan and valgrind memcheck: demo $name: clean"
}
for detector in frame_diff mean_filter gmm autoencoder; do
    for format in i420 nv12 gray8 rgb24 bgr24; do
        args=("$clip" --attitude "$out/clip/attitude.csv" --focal 300 --detector "$detector" --merge
              --format "$format" --out "$out/rois-$detector-$format.jsonl")
        check "--detector $detector --format $format" "${args[@]}"
    done
    check "--detector $detector --simd off --overlay" "$clip" --detector "$detector" --simd off \
        --overlay "$out/overlay-$detector.y4m" --out "$out/rois-$detector-portable.jsonl"
done
cxx=$(command -v clang++ || command -v g++)
"$cxx" -std=c++11 -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer \
    -Iinclude c_examples/example.cpp -o "$out/example-asan" -Ltarget/debug -lmaritime_roi -Wl,-rpath,"$PWD/target/debug"
"$cxx" -std=c++11 -O1 -g -Iinclude c_examples/example.cpp -o "$out/example" \
    -Ltarget/debug -lmaritime_roi -Wl,-rpath,"$PWD/target/debug"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 "$out/example-asan" >/dev/null
valgrind -q --error-exitcode=99 --leak-check=full --errors-for-leak-kinds=definite,indirect "$out/example" >/dev/null
echo "asan+ubsan and valgrind memcheck: C++ example: clean"
# The C no-allocation test (it defines malloc itself, so no AddressSanitizer: UBSan and
# Valgrind only), with the shipped model, on one and three threads.
"$cc" -std=c99 -O1 -g -Wall -Wextra -Werror -Iinclude tests/c/no_malloc.c -o "$out/no_malloc" \
    -Ltarget/debug -lmaritime_roi -Wl,-rpath,"$PWD/target/debug"
"$cc" -std=c99 -O1 -g -fsanitize=undefined -fno-sanitize-recover=all -Iinclude tests/c/no_malloc.c \
    -o "$out/no_malloc-ubsan" -Ltarget/debug -lmaritime_roi -Wl,-rpath,"$PWD/target/debug"
"$out/no_malloc-ubsan" models/default.onnx >/dev/null
valgrind -q --error-exitcode=99 --leak-check=full --errors-for-leak-kinds=definite,indirect \
    "$out/no_malloc" models/default.onnx >/dev/null
echo "ubsan and valgrind memcheck: tests/c/no_malloc.c: clean"
