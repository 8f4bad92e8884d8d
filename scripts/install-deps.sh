#!/usr/bin/env bash
# Installs what the project's commands need on a fresh machine, and only what is
# missing (a second run does nothing). Called by scripts/demo.sh, scripts/test.sh,
# scripts/sanitize.sh and scripts/cross-aarch64.sh; safe to run by hand.
#   scripts/install-deps.sh demo     # C compiler and make (Rust comes with the machine)
#   scripts/install-deps.sh test     # + C++, pkg-config, CMake, binutils, bc, FFmpeg's
#                                    #   development files (roi_encode), clippy,
#                                    #   rustfmt, the trainer's Python packages,
#                                    #   Chromium and its WebDriver (the benchmark
#                                    #   server's browser test), PostgreSQL's server
#                                    #   (its HTTP tests against PostgreSQL)
#   scripts/install-deps.sh encode   # C compiler, make, pkg-config and FFmpeg's
#                                    #   development files (scripts/encode-bench.sh)
#   scripts/install-deps.sh sanitize # + Valgrind
#   scripts/install-deps.sh cross    # Debian's Rust with an aarch64 standard library, the
#                                    #   aarch64 cross compilers, qemu-user, binfmt, and
#                                    #   the host tools the tests use (make, CMake, ...)
# Debian packages come from apt-get (as root, or through sudo); Python packages from
# pip (training/requirements.txt: PyTorch for the CPU, onnx, onnxruntime, OpenCV,
# pytest; PyPI's torch wheel brings its CUDA libraries, about 2.8 GB).
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-test}

as_root() {
    if [ "$(id -u)" = 0 ]; then
        "$@"
    elif command -v sudo >/dev/null 2>&1; then
        sudo "$@"
    else
        echo "install-deps: need root (or sudo) for: $*" >&2
        exit 1
    fi
}

apt_updated=
apt_install() {  # PACKAGE...: installs those not installed yet
    local missing=()
    for package in "$@"; do
        dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q 'install ok installed' ||
            missing+=("$package")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    echo "install-deps: apt-get install ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    if [ -z "$apt_updated" ]; then
        as_root apt-get update -qq
        apt_updated=1
    fi
    as_root apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

case "$what" in
    demo)
        apt_install gcc libc6-dev make
        ;;
    encode)
        apt_install gcc libc6-dev make pkg-config libavcodec-dev libavformat-dev libavutil-dev
        ;;
    test)
        apt_install gcc g++ libc6-dev make bc pkg-config cmake binutils \
            libavcodec-dev libavformat-dev libavutil-dev chromium chromium-driver fonts-dejavu-core \
            postgresql
        if command -v rustup >/dev/null 2>&1; then
            rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
            rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt
        fi
        if ! python3 -c "import torch, onnx, onnxruntime, cv2, pytest" 2>/dev/null; then
            echo "install-deps: pip install -r training/requirements.txt" >&2
            python3 -m pip install -q --disable-pip-version-check -r training/requirements.txt
        fi
        ;;
    sanitize)
        apt_install gcc g++ libc6-dev make valgrind
        ;;
    cross)
        if ! dpkg --print-foreign-architectures | grep -qx arm64; then
            as_root dpkg --add-architecture arm64
            apt_updated=
        fi
        # Debian 12's plain rustc is too old (1.63); rustc-web is 1.96 with an arm64
        # standard library. clippy for the aarch64 target comes with it.
        apt_install rustc-web cargo-web libstd-rust-web-dev libstd-rust-web-dev:arm64 rust-web-clippy \
            gcc-aarch64-linux-gnu g++-aarch64-linux-gnu libc6-dev-arm64-cross libc6:arm64 libstdc++6:arm64 \
            libgcc-s1:arm64 qemu-user binfmt-support qemu-user-binfmt gcc g++ make bc pkg-config cmake binutils
        # Programs that the tests start (the C demo, `mroi`) are aarch64 too: the kernel
        # hands them to qemu through binfmt_misc.
        if [ ! -e /proc/sys/fs/binfmt_misc/register ]; then
            as_root mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc
        fi
        if [ ! -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ]; then
            as_root update-binfmts --enable qemu-aarch64
        fi
        ;;
    *)
        echo "usage: scripts/install-deps.sh demo|test|sanitize|cross" >&2
        exit 2
        ;;
esac
