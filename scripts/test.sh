#!/usr/bin/env bash
# The project's whole test command: formatting, lints, and every test of the workspace
# (Rust unit and integration tests, the header check, the C demo and the C++ example
# built with -Werror and run, the no-allocation proof, the synthetic end-to-end test)
# and the trainer's pytest suite; the benchmark server's tests against SQLite and a
# PostgreSQL server started for them. Installs what it needs first (scripts/install-deps.sh
# test: Debian packages and the trainer's Python packages), so it runs on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh test

cargo fmt --all -- --check
# Documentation and comments describe the product, not its development: no file names a
# development session or an issue by its letter, which a reader cannot look up (history
# is in `git log` and CHANGELOG.md).
if mentions=$(git grep -n -E '[Ss][Ee][Ss][Ss][Ii][Oo][Nn][Ss]? [0-9]|\b[Ii]ssues? [A-Z]\b' 2>/dev/null); then
    echo "these lines name development sessions or issues; say what the product does instead:" >&2
    echo "$mentions" >&2
    exit 1
fi
# The lint (clippy -D warnings on every target of the workspace) runs inside the build:
# scripts/lint-env.sh compiles the workspace's crates through clippy-driver.
. scripts/lint-env.sh
# The C tests link target/debug/libmaritime_roi.so: a plain build makes sure the cdylib
# exists (`cargo test` alone may build the library as an rlib only). With --all-targets,
# because the tests' dev-dependencies change the features of shared crates (syn's, and
# through the derive macros most of the tree): a build without them would compile the
# whole tree a second time. sanitize.sh, cross-aarch64.sh and rois-snapshot.sh build
# the same way, so that they find it built.
cargo build --workspace --all-targets --locked
# The library and tools as scripts/demo.sh builds them, without the `tract` feature
# (checked and linted only: their code without the feature's items).
cargo check -p maritime-roi -p mroi-tools --no-default-features --locked
log=$(mktemp)
# The benchmark server's tests run against SQLite and against a PostgreSQL server
# started here for them (scripts/postgres.sh: a throwaway cluster on loopback).
pg_dir=$(mktemp -d /tmp/mroi-pg.XXXXXX)
trap 'rm -f "$log"; scripts/postgres.sh stop "$pg_dir"' EXIT
MROI_TEST_POSTGRES_URL=$(scripts/postgres.sh start "$pg_dir")
export MROI_TEST_POSTGRES_URL
echo "test.sh: PostgreSQL for the server's tests at $MROI_TEST_POSTGRES_URL"
cargo test --workspace --locked 2>&1 | tee "$log"
passed=$(grep -E '^test result:' "$log" | sed -E 's/.* ([0-9]+) passed.*/\1/' | paste -sd+ | bc)
failed=$(grep -E '^test result:' "$log" | sed -E 's/.* ([0-9]+) failed.*/\1/' | paste -sd+ | bc)
# The trainer's tests (pytest): they run the library's debug build of `mroi`.
if python3 -c "import torch, onnx, onnxruntime, cv2, pytest" 2>/dev/null; then
    MROI_BIN=target/debug/mroi python3 -m pytest -q -p no:cacheprovider -W ignore::DeprecationWarning training/tests 2>&1 | tee -a "$log"
    # pytest's last line: "16 passed in 9.2s" or "1 failed, 15 passed in 9.4s".
    py_passed=$(tail -n 1 "$log" | sed -nE 's/(^|.* )([0-9]+) passed.*/\2/p')
    py_failed=$(tail -n 1 "$log" | sed -nE 's/(^|.* )([0-9]+) failed.*/\2/p')
    passed=$((passed + ${py_passed:-0}))
    failed=$((failed + ${py_failed:-0}))
else
    echo "the trainer's Python packages did not import after scripts/install-deps.sh test:" >&2
    python3 -c "import torch, onnx, onnxruntime, cv2, pytest" >&2 || true
    exit 1
fi
echo "all tests: ${passed} passed, ${failed} failed"
