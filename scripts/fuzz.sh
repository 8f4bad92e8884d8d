#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 60) on the nightly toolchain, from the
# committed seeds, and prints libFuzzer's last status line (executions, corpus) per
# target. A crash stops the script with libFuzzer's report and the input in fuzz/artifacts.
#   scripts/fuzz.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds=${1:-60}
for target in c_api_sequence model_bytes readers klv; do
    corpus=corpus/$target
    mkdir -p "$corpus"
    seeds=()
    [ -d "seeds/$target" ] && seeds=("seeds/$target")
    log=$(mktemp)
    cargo +nightly fuzz run -O "$target" "$corpus" "${seeds[@]}" -- -max_total_time="$seconds" -rss_limit_mb=4096 \
        >"$log" 2>&1 || { tail -40 "$log"; exit 1; }
    echo "$target: $(grep -E '^(#[0-9]+|Done)' "$log" | tail -1)"
    rm -f "$log"
done
