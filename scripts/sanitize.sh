#!/usr/bin/env bash
# Memory checks of the C side: the C demo on a synthetic clip with every detector, run
# under Valgrind memcheck (no invalid access, no definite leak, in the C program and in
# the library) and built with AddressSanitizer + UndefinedBehaviorSanitizer (clang if
# installed, else gcc; the sanitizers instrument the C program, Valgrind sees both).
#   scripts/sanitize.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/sanitize}
mkdir -p "$out"

cargo build --workspace --locked --quiet   # the test build (the dev profile is optimised)
cc=$(command -v clang || command -v gcc)
target/debug/mroi synth --out "$out/clip" --width 320 --height 240 --frames 10 >/dev/null
plain="$out/demo"
asan="$out/demo-asan"
"$cc" -std=c99 -O1 -g -Wall -Wextra -Werror -Iinclude c_examples/demo.c -o "$plain" \
    -Ltarget/debug -lmaritime_roi -lm -Wl,-rpath,"$PWD/target/debug"
"$cc" -std=c99 -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer \
    -Iinclude c_examples/demo.c -o "$asan" -Ltarget/debug -lmaritime_roi -lm -Wl,-rpath,"$PWD/target/debug"
clip="$out/clip/clip.y4m"
for detector in frame_diff mean_filter gmm autoencoder; do
    args=("$clip" --attitude "$out/clip/attitude.csv" --focal 300 --detector "$detector" --merge
          --out "$out/rois-$detector.jsonl" --overlay "$out/overlay-$detector.y4m")
    ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 "$asan" "${args[@]}" >/dev/null
    echo "asan+ubsan: demo --detector $detector: clean"
    valgrind -q --error-exitcode=99 --leak-check=full --errors-for-leak-kinds=definite,indirect \
        "$plain" "${args[@]}" >/dev/null
    echo "valgrind memcheck: demo --detector $detector: clean"
done
