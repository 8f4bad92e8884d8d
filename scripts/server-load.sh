#!/usr/bin/env bash
# The benchmark server's load test (server/examples/load.rs) in rounds, each round
# running a build of BASELINE (a commit, optional) and then this checkout, so that both
# meet the machine in the same state; writes results/server-load.json, then
# `mroi figures` (BENCHMARKS.md, "The benchmark server under load"). About 40 s a run.
#   scripts/server-load.sh [--rounds 3] [--baseline COMMIT]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=3
baseline=
while [ $# -gt 0 ]; do
    case "$1" in
        --rounds) rounds=$2; shift 2 ;;
        --baseline) baseline=$2; shift 2 ;;
        *) echo "usage: scripts/server-load.sh [--rounds N] [--baseline COMMIT]" >&2; exit 1 ;;
    esac
done
work=$(mktemp -d)
cleanup() {
    if [ -n "$baseline" ]; then
        git worktree remove --force "$work/baseline" 2>/dev/null || true
    fi
    rm -rf "$work"
}
trap cleanup EXIT
main=$PWD
if [ -n "$baseline" ]; then
    label=$(git rev-parse --short=12 "$baseline")
    git worktree add --detach --quiet "$work/baseline" "$baseline"
    # Built in this checkout's target folder, so that the registry crates build once.
    # Cargo names the workspace's own crates by their path inside the workspace, so
    # the baseline's artifacts take the same names as this checkout's: the example is
    # copied out and the workspace's crates cleaned before this checkout is built.
    (cd "$work/baseline" && CARGO_TARGET_DIR="$main/target" \
        cargo build --release -p mroi-server --example load --locked --quiet)
    cp target/release/examples/load "$work/load-baseline"
    cargo clean --release --quiet -p maritime-roi -p mroi-tools -p mroi-server
fi
cargo build --release -p mroi-server --example load --locked --quiet
cp target/release/examples/load "$work/load"
cargo build --release -p mroi-tools --bin mroi --locked --quiet
export MROI_LOAD_COMMAND="scripts/server-load.sh --rounds $rounds${baseline:+ --baseline $baseline}"
out=results/server-load.json
rm -f "$out"
for round in $(seq "$rounds"); do
    if [ -n "$baseline" ]; then
        "$work/load-baseline" | tee "$work/baseline.txt"
        "$work/load" --import-output "$work/baseline.txt" --json "$out" --label "commit $label"
    fi
    "$work/load" --json "$out" --label "this build"
    echo "server-load: round $round of $rounds done"
done
target/release/mroi figures
