#!/usr/bin/env bash
# The rectangles of every detector, written to files that two builds can be compared
# by: a refactor must leave them byte-identical.
#   scripts/rois-snapshot.sh OUT_DIR          # this checkout's debug build
#   scripts/rois-snapshot.sh --compare A B    # byte-compares two snapshots, prints each file
# A snapshot holds, for frame_diff, mean_filter, gmm, the autoencoder (built-in int8
# model) and its f32 model, and both simd settings: the C demo's rectangles on the demo clip
# (`mroi synth`, 960x540, 24 frames, with attitude and merging), and, when
# ../shared/data exists beside the checkout, `mroi eval --dump-rois` on the labelled
# frames of seadronessee/ and seagull-jaieo1/, every detector with the built-in model and
# the autoencoder with the f32 model (the shared frames are not part of the repository).
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "${1:-}" = --compare ]; then
    a=$2 b=$3
    differ=0 same=0
    for file in "$a"/*; do
        name=$(basename "$file")
        if cmp -s "$file" "$b/$name"; then
            same=$((same + 1))
            echo "identical: $name ($(wc -l < "$file") lines)"
        else
            differ=$((differ + 1))
            echo "DIFFERENT: $name"
        fi
    done
    [ "$(ls "$a" | wc -l)" = "$(ls "$b" | wc -l)" ] || { echo "the snapshots hold different files"; differ=$((differ + 1)); }
    echo "rois-snapshot: $same identical, $differ different"
    [ "$differ" = 0 ]
    exit
fi

out=${1:?usage: scripts/rois-snapshot.sh OUT_DIR | --compare A B}
mkdir -p "$out"
out=$(cd "$out" && pwd)
. scripts/lint-env.sh   # the test build as scripts/test.sh makes it
cargo build --workspace --all-targets --locked --quiet
build=$(cd "${CARGO_TARGET_DIR:-target}/debug" && pwd)
make -s -B -C c_examples LIBDIR="$build" DEMO="$out/.demo" EXAMPLE_CPP="$out/.example"
clip=$(mktemp -d)
trap 'rm -rf "$clip"' EXIT
"$build/mroi" synth --out "$clip" --width 960 --height 540 --frames 24 >/dev/null
focal=$(sed -E 's/.*"focal_length_px":([0-9.]+).*/\1/' "$clip/clip.json")
for run in frame_diff mean_filter gmm autoencoder autoencoder-f32; do
    case "$run" in
        autoencoder-f32) args=(--detector autoencoder --model models/default.onnx) ;;
        *) args=(--detector "$run") ;;
    esac
    for simd in auto off; do
        "$out/.demo" "$clip/clip.y4m" --attitude "$clip/attitude.csv" --focal "$focal" "${args[@]}" \
            --simd "$simd" --merge --out "$out/demo-$run-$simd.jsonl" >/dev/null 2>&1
    done
done
rm -f "$out/.demo" "$out/.example"
for name in seadronessee seagull-jaieo1; do
    shared=../shared/data/$name
    [ -d "$shared" ] || continue
    "$build/mroi" eval --dataset "$shared" --detectors frame_diff,mean_filter,gmm,autoencoder \
        --dump-rois "$out/$name.jsonl" --json "$out/$name-metrics.json" \
        --plot /dev/null --progress false >/dev/null
    "$build/mroi" eval --dataset "$shared" --detectors autoencoder --model models/default.onnx \
        --dump-rois "$out/$name-f32.jsonl" --json "$out/$name-f32-metrics.json" \
        --plot /dev/null --progress false >/dev/null
done
echo "rois-snapshot: $(ls "$out" | wc -l) files in $out"
