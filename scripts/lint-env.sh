# Sourced by the scripts that make or use the workspace's test build (scripts/test.sh,
# scripts/sanitize.sh, scripts/cross-aarch64.sh, scripts/rois-snapshot.sh). The
# workspace's own crates are compiled through clippy-driver, which lints them as
# `cargo clippy -- -D warnings` does (a lint fails the build) and compiles them as rustc
# does. So one build of the dependency tree serves both the lint and the tests:
# `cargo clippy` would check the whole tree once more, in check mode, which shares no
# artefact with a build. cargo keys the workspace's crates on the wrapper, so every
# script that uses the test build sources this, or they would be compiled again.
# The driver is the one of the compiler cargo runs ($RUSTC, else rustc on PATH: rustup's
# toolchain, or Debian's for the aarch64 build), which must be the same version.
#   . scripts/lint-env.sh     (CLIPPY_DRIVER overrides the driver)
lint_driver=${CLIPPY_DRIVER:-$("${RUSTC:-rustc}" --print sysroot)/bin/clippy-driver}
if [ ! -x "$lint_driver" ]; then
    echo "lint-env: no $lint_driver (rustup component add clippy)" >&2
    exit 1
fi
export RUSTC_WORKSPACE_WRAPPER=$lint_driver
export CLIPPY_ARGS=-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__
unset lint_driver
