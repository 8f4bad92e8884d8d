"""Per-frame time of the classical detectors' whole pipeline (push + get ROIs) at 1080p
and 4K, next to one memcpy of the same NV12 frame and OpenCV's BackgroundSubtractorMOG2
(nmixtures 3, no shadows) on the same frames, all in one process and one run.

    python3 bench/classical.py [--frames N] [--data ../shared/data]

Frames: ../shared/data/lake-constance-4k (3840x2160) and seadronessee (1920x1080), read
with OpenCV and converted to NV12 once; without the data folder, synthetic noise frames.
Prints a Markdown table (median ms per frame over N frames after warm-up).
"""
import argparse
import ctypes
import glob
import os
import platform
import statistics
import time

import cv2
import numpy as np

import mroi_ctypes as mroi


def load_frames(folder, width, height, limit):
    paths = sorted(glob.glob(os.path.join(folder, "*.jpg")))[:limit]
    frames = []
    for path in paths:
        bgr = cv2.imread(path)
        if bgr is None or bgr.shape[1] != width or bgr.shape[0] != height:
            continue
        frames.append(bgr)
    return frames


def synthetic_frames(width, height, count):
    rng = np.random.default_rng(1)
    return [rng.integers(40, 120, size=(height, width, 3), dtype=np.uint8) for _ in range(count)]


def to_nv12(bgr):
    h, w = bgr.shape[:2]
    i420 = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)
    y = np.ascontiguousarray(i420[:h])
    u = i420[h:h + h // 4].reshape(h // 2, w // 2)
    v = i420[h + h // 4:].reshape(h // 2, w // 2)
    uv = np.empty((h // 2, w), dtype=np.uint8)
    uv[:, 0::2] = u
    uv[:, 1::2] = v
    return y, uv


def median_ms(samples):
    return statistics.median(samples) * 1e3


def time_calls(call, inputs, frames, warmup):
    samples = []
    for i in range(warmup + frames):
        item = inputs[i % len(inputs)]
        start = time.perf_counter()
        call(item)
        elapsed = time.perf_counter() - start
        if i >= warmup:
            samples.append(elapsed)
    return median_ms(samples)


def bench_resolution(lib, label, bgr_frames, frames, warmup, downscales):
    h, w = bgr_frames[0].shape[:2]
    nv12 = [to_nv12(f) for f in bgr_frames]
    descriptors = [mroi.nv12_frame(y, uv) for y, uv in nv12]
    gray = [y for y, _ in nv12]
    rows = []

    # One memcpy of the whole NV12 frame (Y + UV), the yardstick.
    dst = np.empty(w * h * 3 // 2, dtype=np.uint8)
    src = [np.concatenate([y.ravel(), uv.ravel()]) for y, uv in nv12]
    memcpy_ms = time_calls(lambda s: ctypes.memmove(dst.ctypes.data, s.ctypes.data, s.nbytes), src, frames, warmup)
    rows.append((label, "memcpy of one NV12 frame", memcpy_ms, 1.0))

    for detector in ("frame_diff", "mean_filter", "gmm"):
        for downscale in downscales:
            ctx = mroi.Context(lib, w, h, "nv12", detector, downscale=downscale)
            ms = time_calls(ctx.push, descriptors, frames, warmup)
            ctx.close()
            aw = w // downscale
            rows.append((label, f"maritime-roi {detector}, analysis {aw}x{h // downscale}", ms, ms / memcpy_ms))

    for threads in (1, 0):
        cv2.setNumThreads(threads if threads else os.cpu_count())
        name = f"{threads or os.cpu_count()} thread{'s' if threads != 1 else ''}"
        for kind, inputs in (("BGR", bgr_frames), ("luma", gray)):
            mog = cv2.createBackgroundSubtractorMOG2(history=500, varThreshold=16, detectShadows=False)
            mog.setNMixtures(3)
            ms = time_calls(lambda f: mog.apply(f), inputs, frames, warmup)
            rows.append((label, f"OpenCV MOG2 nmixtures=3 on {kind} {w}x{h}, {name}", ms, ms / memcpy_ms))
        small = [cv2.resize(g, (w // downscales[-1], h // downscales[-1]), interpolation=cv2.INTER_AREA) for g in gray]
        mog = cv2.createBackgroundSubtractorMOG2(history=500, varThreshold=16, detectShadows=False)
        mog.setNMixtures(3)
        ms = time_calls(lambda f: mog.apply(f), small, frames, warmup)
        rows.append((label, f"OpenCV MOG2 nmixtures=3 on luma {w // downscales[-1]}x{h // downscales[-1]}, {name}", ms, ms / memcpy_ms))
    cv2.setNumThreads(os.cpu_count())
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--data", default=os.path.join(mroi.ROOT, "..", "shared", "data"))
    parser.add_argument("--lib", default=None)
    args = parser.parse_args()
    lib = mroi.load(args.lib)

    hd = load_frames(os.path.join(args.data, "seadronessee", "images"), 1920, 1080, 30) or synthetic_frames(1920, 1080, 8)
    uhd = load_frames(os.path.join(args.data, "lake-constance-4k"), 3840, 2160, 17) or synthetic_frames(3840, 2160, 8)
    rows = bench_resolution(lib, "1080p", hd, args.frames, args.warmup, (1, 2))
    rows += bench_resolution(lib, "4K", uhd, args.frames, args.warmup, (1, 4))

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"OpenCV {cv2.__version__}, frames {len(hd)} x 1080p and {len(uhd)} x 4K, median of {args.frames} after {args.warmup} warm-up")
    print()
    print("| frame | what | ms per frame | x memcpy |")
    print("|---|---|---:|---:|")
    for label, what, ms, ratio in rows:
        print(f"| {label} | {what} | {ms:.2f} | {ratio:.1f} |")


if __name__ == "__main__":
    main()
