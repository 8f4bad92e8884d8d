#!/usr/bin/env bash
# The main job on the bundled default: synthesize a maritime clip (sea, sky, swimmers,
# a boat, a drifting and rolling camera), run the C demo on it with the clip's attitude,
# and report where the rectangles and the overlay video went.
#   scripts/demo.sh [OUT_DIR] [extra demo options, e.g. --detector gmm --merge]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/demo}
shift || true
scripts/install-deps.sh demo

cargo build --release --workspace --locked --quiet
make -s -C c_examples LIBDIR=../target/release >/dev/null
target/release/mroi synth --out "$out"
focal=$(sed -E 's/.*"focal_length_px":([0-9.]+).*/\1/' "$out/clip.json")
c_examples/demo "$out/clip.y4m" --attitude "$out/attitude.csv" --focal "$focal" \
    --out "$out/rois.jsonl" --overlay "$out/overlay.y4m" "$@"
echo "rectangles: $out/rois.jsonl (one JSON line per frame: [x, y, width, height, score], best first)"
echo "overlay:    $out/overlay.y4m (play with: ffplay $out/overlay.y4m)"
echo "truth:      $out/truth.jsonl"
