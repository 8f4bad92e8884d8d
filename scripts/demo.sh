#!/usr/bin/env bash
# The main job on the bundled default: synthesize a maritime clip (sea, sky, swimmers,
# a boat, a drifting and rolling camera), run the C demo on it with the clip's attitude,
# report where the rectangles and the overlay video went, and how many of the clip's
# objects the rectangles found (5% of the frame, the paper's rule).
#   scripts/demo.sh [OUT_DIR] [extra demo options, e.g. --detector gmm --merge]
# The detector is the C demo's default, the autoencoder with the built-in model: on this
# clip it finds all 280 objects of the frames it scores, as the mean filter does (the
# mixture 293 of 295, frame differencing 248 of 295).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/demo}
shift || true
scripts/install-deps.sh demo

# The library and the tools (not the benchmark server, a workspace member with a web
# stack the demo does not need; nor tract, the reference that only `mroi check-model`
# and `mroi model-bench` run).
cargo build --release -p maritime-roi -p mroi-tools --no-default-features --locked --quiet
make -s -C c_examples LIBDIR=../target/release demo >/dev/null
target/release/mroi synth --out "$out"
focal=$(sed -E 's/.*"focal_length_px":([0-9.]+).*/\1/' "$out/clip.json")
c_examples/demo "$out/clip.y4m" --attitude "$out/attitude.csv" --focal "$focal" \
    --out "$out/rois.jsonl" --overlay "$out/overlay.y4m" "$@"
echo "rectangles: $out/rois.jsonl (one JSON line per frame: [x, y, width, height, score], best first)"
echo "overlay:    $out/overlay.y4m (play with: ffplay $out/overlay.y4m)"
echo "truth:      $out/truth.jsonl"
target/release/mroi recall --truth "$out/truth.jsonl" --rois "$out/rois.jsonl"
