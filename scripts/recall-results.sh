#!/usr/bin/env bash
# Regenerates the recall result files that the documents' tables are made from
# (results/recall/ and results/regions/, then `mroi figures`): every detector at the
# library's defaults on the three real scenes, the autoencoder with the f32 model, the
# Seagull sequence by its light, and the built-in autoencoder under rectangle limits.
# Needs ../shared/data; makes the Lake Constance sequences first if out/sequences lacks
# them. Takes about 10 minutes on 2 cores.
#   scripts/recall-results.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p maritime-roi -p mroi-tools --no-default-features --locked --quiet
mroi=target/release/mroi
shared=${MROI_SHARED:-../shared/data}
[ -d out/sequences/real-852 ] || scripts/composite-sequences.sh out/sequences "$mroi" 'real-[0-9]*' >/dev/null
all=frame_diff,mean_filter,gmm,autoencoder
eval() { "$mroi" eval --warmup 4 --progress false "$@" >/dev/null; }
north_sea=(--dataset "$shared/seadronessee" --holdout-last 19)
lake=(--dataset out/sequences/real-852,out/sequences/real-16372,out/sequences/real-18218)
seagull=(--dataset "$shared/seagull-jaieo1")
for scene in north-sea-holdout lake-constance-real seagull-jaieo1; do
    case $scene in
        north-sea-holdout) data=("${north_sea[@]}") ;;
        lake-constance-real) data=("${lake[@]}") ;;
        seagull-jaieo1) data=("${seagull[@]}") ;;
    esac
    eval "${data[@]}" --detectors $all --json results/recall/$scene.json
    eval "${data[@]}" --detectors autoencoder --model models/default.onnx --json results/recall/$scene-f32.json
    eval "${data[@]}" --detectors autoencoder --merge 1 --max-rois 8 --json results/regions/$scene-max-rois-8.json
    for n in 4 8 16; do
        eval "${data[@]}" --detectors autoencoder --max-regions $n --json results/regions/$scene-max-regions-$n.json
    done
done
eval "${seagull[@]}" --video-frames 1..380 --detectors $all --json results/recall/seagull-jaieo1-dark.json
eval "${seagull[@]}" --video-frames 380..460 --detectors $all --json results/recall/seagull-jaieo1-glitter-spreading.json
eval "${seagull[@]}" --video-frames 460..521 --detectors $all --json results/recall/seagull-jaieo1-glitter-half.json
"$mroi" figures
