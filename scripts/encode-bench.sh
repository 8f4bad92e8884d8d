#!/usr/bin/env bash
# The encoder benchmark in one command: builds the library, the tools and
# c_examples/roi_encode (release), and runs `mroi encode-bench` on a labelled sequence
# (default: the North Sea video of ../shared/data/seadronessee, 60 frames of 1920x1080
# taken 0.5 s apart, so encoded at 2 fps): libx264 CBR without ROI over a bitrate
# ladder, with each detector's rectangles and with the truth boxes (the oracle) at 200,
# 400 and 800 kbit/s. The table goes to standard output and OUT_DIR/encode-bench.md; the
# rate-quality plot to OUT_DIR/rate-quality.svg. The default run (no arguments) also
# writes results/encode-north-sea.json and docs/encode-rate-quality.svg, which
# README.md and BENCHMARKS.md show (`mroi figures`).
#   scripts/encode-bench.sh [DATASET_DIR [OUT_DIR [mroi encode-bench options...]]]
set -euo pipefail
cd "$(dirname "$0")/.."
default=../shared/data/seadronessee
dataset=${1:-$default}
out=${2:-out/encode-bench}
shift $(($# < 2 ? $# : 2))
scripts/install-deps.sh encode

cargo build --release --workspace --locked --quiet
make -s -C c_examples LIBDIR=../target/release roi_encode
if [ "$dataset" = "$default" ] && [ $# -eq 0 ]; then
    # The default run is the one the documents' tables are made from (`mroi figures`).
    target/release/mroi encode-bench --dataset "$dataset" --roi-encode c_examples/roi_encode \
        --out "$out" --json results/encode-north-sea.json
    cp "$out/rate-quality.svg" docs/encode-rate-quality.svg
else
    target/release/mroi encode-bench --dataset "$dataset" --roi-encode c_examples/roi_encode --out "$out" "$@"
fi
