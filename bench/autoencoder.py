"""The autoencoder's time per frame at 960x544 and 1920x1088, side by side in one run:
the library's executor and tract's plain `run` (through `mroi model-bench`), onnxruntime
with 2 threads on the same ONNX file, and the library's whole pipeline with the
autoencoder detector through the C API (ctypes); then each runtime's multiply-adds per
second as a share of the cores' peak (`core_peak`: f32 lanes x 2 FMA ports x the clock
in /proc/cpuinfo). Then the shipped model, f32 and int8 QDQ (`models/default*.onnx`,
re-targeted to each size): ours (the int8 file on the integer path) and onnxruntime
(its own QDQ kernels on the int8 file) on 1 and 2 threads, tract on 1, and shares of
the f32 and of the int8 peak; that measurement `--rounds` times, every runtime once per
round, with the speed ratios round by round and their medians (on a shared
machine the load drifts over minutes, so ratios are taken inside a round).

    cargo build --release --workspace
    pip install -r bench/requirements.txt
    python3 bench/autoencoder.py [--runs 10] [--rounds 3]

The model is the paper's base architecture on luma (`mroi export-model`, random weights:
the time does not depend on the weights).
"""
import argparse
import ctypes
import os
import statistics
import subprocess
import tempfile
import time

import numpy as np
import onnxruntime as ort

import mroi_ctypes as mroi

MROI = os.path.join(mroi.ROOT, "target", "release", "mroi")


def cpuinfo():
    """(model name, flags, clock in MHz or None) of the first CPU in /proc/cpuinfo."""
    name, flags, mhz = "unknown CPU", set(), None
    try:
        for line in open("/proc/cpuinfo"):
            key, _, value = line.partition(":")
            key = key.strip()
            if key == "model name" and name == "unknown CPU":
                name = value.strip()
            if key in ("flags", "Features") and not flags:
                flags = set(value.split())
            if key == "cpu MHz" and mhz is None:
                mhz = float(value)
    except OSError:
        pass
    return name, flags, mhz


def core_peak():
    """(multiply-adds per second of one core with fused multiply-adds, how it was
    computed), from /proc/cpuinfo: vector lanes of f32 (16 with AVX-512F, 8 with AVX2,
    4 otherwise) x 2 FMA ports (what Skylake-SP and later Xeons and the Xavier's Carmel
    cores issue per cycle) x the clock /proc/cpuinfo reports. The library's executor adds
    a separate product and sum (bit-identical across levels), so its own limit is half."""
    _, flags, mhz = cpuinfo()
    if mhz is None:
        return None, "the clock is not in /proc/cpuinfo: no peak"
    lanes = 16 if "avx512f" in flags else 8 if "avx2" in flags else 4
    peak = lanes * 2 * mhz * 1e6
    return peak, f"{lanes} f32 lanes x 2 FMA ports x {mhz / 1000:.2f} GHz = {peak / 1e9:.1f} G multiply-adds/s per core"


def int8_peak(flags_peak):
    """(multiply-adds per second of one core in int8, how): VNNI `vpdpbusd` adds 4 byte
    products per 32-bit lane, on 2 ports: 4 times the f32 peak where the CPU has
    AVX-512 VNNI or AVX-VNNI; without it, AVX2's `vpmaddwd` route gives 2 products per
    lane (2 times)."""
    peak, _ = flags_peak
    if peak is None:
        return None, "no clock: no peak"
    _, flags, _ = cpuinfo()
    factor = 4 if ("avx512_vnni" in flags or "avx_vnni" in flags) else 2
    return peak * factor, f"{factor} x the f32 peak = {peak * factor / 1e9:.1f} G multiply-adds/s per core"


def cpu_name():
    """The CPU's model name and the vector extensions the kernels use."""
    name, flags, _ = cpuinfo()
    used = [f for f in ("avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "asimddp") if f in flags]
    return f"{name} ({', '.join(used) or 'no AVX2'})"


def share(macs, ms, peak, threads):
    """`macs` in `ms` as a percentage of `threads` cores' peak."""
    return "–" if peak is None else f"{100 * macs / (ms * 1e-3) / (peak * threads):.0f}%"


def median_ms(call, runs, warmup=2):
    samples = []
    for i in range(warmup + runs):
        start = time.perf_counter()
        call()
        if i >= warmup:
            samples.append(time.perf_counter() - start)
    return statistics.median(samples) * 1e3


def onnxruntime_ms(path, w, h, runs, threads=2):
    """onnxruntime with `threads` threads on the file."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    planes = session.get_inputs()[0].shape[1]  # n * C
    frames = np.random.default_rng(1).random((1, planes, h, w), dtype=np.float32)
    return median_ms(lambda: session.run(None, {"frames": frames}), runs)


def library_pipeline_ms(lib, model, w, h, runs, threads=1, rgb=False):
    """The whole pipeline through the C API (analysis = input size), model from memory;
    GRAY8 frames, or RGB24 for an RGB model (`rgb`)."""
    buffer = ctypes.create_string_buffer(model, len(model))
    format = "rgb24" if rgb else "gray8"
    ctx = mroi.Context(lib, w, h, format, "autoencoder", downscale=1, threads=threads,
                       model_data=ctypes.addressof(buffer), model_size=len(model))
    rng = np.random.default_rng(2)
    shape = (h, w, 3) if rgb else (h, w)
    planes = [np.ascontiguousarray(rng.integers(90, 140, shape, dtype=np.uint8)) for _ in range(8)]
    descriptors = []
    for plane in planes:
        frame = mroi.Frame()
        frame.format = mroi.PIXEL[format]
        frame.width, frame.height = w, h
        frame.planes[0] = plane.ctypes.data
        frame.strides[0] = w * (3 if rgb else 1)
        descriptors.append(frame)
    state = {"i": 0}

    def push():
        ctx.push(descriptors[state["i"] % len(descriptors)])
        state["i"] += 1

    for _ in range(5):
        push()  # fill the history
    result = median_ms(push, runs)
    ctx.close()
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=3,
                        help="rounds of the shipped models' measurement; their tables show the medians")
    parser.add_argument("--sizes", default="960x544,1920x1088")
    parser.add_argument("--models", nargs="*", default=[],
                        help="more 960x540 model files to time beside the shipped ones (RGB ones on RGB24 frames)")
    args = parser.parse_args()
    lib = mroi.load()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes.split(","):
            w, h = map(int, size.split("x"))
            path = os.path.join(tmp, f"base-{w}x{h}.onnx")
            subprocess.run([MROI, "export-model", "--width", str(w), "--height", str(h), "--out", path], check=True, capture_output=True)
            # The library's executor and tract, in the mroi binary.
            out = subprocess.run([MROI, "model-bench", "--sizes", size, "--runs", str(args.runs)], check=True, capture_output=True, text=True).stdout
            cells = [c.strip() for c in out.strip().splitlines()[-1].strip("|").split("|")]
            macs = float(cells[1].split()[0]) * 1e6
            ours, ours_2, tract = float(cells[3]), float(cells[4]), float(cells[5])
            onnx_ms = onnxruntime_ms(path, w, h, args.runs)
            model = open(path, "rb").read()
            pipeline_ms = library_pipeline_ms(lib, model, w, h, args.runs)
            pipeline_2_ms = library_pipeline_ms(lib, model, w, h, args.runs, threads=2)
            rows.append((size, macs, ours, ours_2, tract, onnx_ms, pipeline_ms, pipeline_2_ms))
    print(f"{cpu_name()}; onnxruntime {ort.__version__} (2 threads), {os.cpu_count()} cores; median of {args.runs} runs")
    print()
    print("| size | maritime-roi executor ms (1 thread) | (2 threads) | tract run ms | onnxruntime ms (2 threads) | whole pipeline ms (C API, 1 thread) | (2 threads) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for size, _, ours, ours_2, tract, onnx_ms, pipeline_ms, pipeline_2_ms in rows:
        print(f"| {size} | {ours:.1f} | {ours_2:.1f} | {tract:.1f} | {onnx_ms:.1f} | {pipeline_ms:.1f} | {pipeline_2_ms:.1f} |")
    peak, how = core_peak()
    print()
    print(f"Share of the cores' peak ({how}; 2 threads: twice that):")
    print()
    print("| size | multiply-adds | ours, 1 thread | ours, 2 threads | tract, 1 thread | onnxruntime, 2 threads |")
    print("|---|---:|---:|---:|---:|---:|")
    for size, macs, ours, ours_2, tract, onnx_ms, _, _ in rows:
        cells = [share(macs, ours, peak, 1), share(macs, ours_2, peak, 2), share(macs, tract, peak, 1),
                 share(macs, onnx_ms, peak, 2)]
        print(f"| {size} | {macs / 1e6:.0f} M | " + " | ".join(cells) + " |")
    # The shipped model, f32 and int8 QDQ, re-targeted to each size: the executor
    # alone (the int8 file on the integer path), onnxruntime, tract; `--rounds` times,
    # each round measuring every runtime once, so that each round's ratios compare
    # runtimes measured seconds apart (a shared machine's load drifts over minutes).
    i8_peak, i8_how = int8_peak((peak, how))
    shipped = {name: os.path.join(mroi.ROOT, "models", f"{name}.onnx") for name in ("default", "default-int8")}
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        sized = {}
        for size in args.sizes.split(","):
            w, h = map(int, size.split("x"))
            for name, path in shipped.items():
                sized[size, name] = os.path.join(tmp, f"{name}-{w}x{h}.onnx")
                subprocess.run([MROI, "retarget-model", "--model", path, "--width", str(w), "--height", str(h), "--out", sized[size, name]], check=True, capture_output=True)
        for _ in range(args.rounds):
            rounds.append(shipped_round(sized, args.sizes.split(","), shipped, args.runs))
    # Each cell the median over the rounds.
    table = [tuple(statistics.median(r[i][k] for r in rounds) if isinstance(rounds[0][i][k], float) else rounds[0][i][k]
                   for k in range(len(rounds[0][i]))) for i in range(len(rounds[0]))]
    print()
    print(f"The shipped model (`models/<name>.onnx`, re-targeted), the executor alone (frames in, error map out; medians of {len(rounds)} rounds):")
    print()
    print("| size | model | ours | ours ms (1 thread) | (2 threads) | onnxruntime ms (1 thread) | (2 threads) | tract ms (1 thread) | ours / onnxruntime, 1 thread | 2 threads |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for size, name, arithmetic, _, ours, ours_2, ort_1, ort_2, tract in table:
        print(f"| {size} | {name} | {arithmetic} | {ours:.1f} | {ours_2:.1f} | {ort_1:.1f} | {ort_2:.1f} | {tract:.1f} | {ort_1 / ours:.2f}x | {ort_2 / ours_2:.2f}x |")
    print()
    print(f"Shares of the peak (f32: {how}; int8: {i8_how}):")
    print()
    print("| size | model | ours, 1 thread | ours, 2 threads | onnxruntime, 1 thread | 2 threads | tract, 1 thread |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for size, name, arithmetic, macs, ours, ours_2, ort_1, ort_2, tract in table:
        p = i8_peak if name.endswith("int8") else peak
        mine = i8_peak if arithmetic == "int8" else peak
        cells = [share(macs, ours, mine, 1), share(macs, ours_2, mine, 2), share(macs, ort_1, p, 1),
                 share(macs, ort_2, p, 2), share(macs, tract, p, 1)]
        print(f"| {size} | {name} | " + " | ".join(cells) + " |")
    print_ratios(rounds)
    # The whole pipeline through the C API on the shipped files at their 960x540.
    print()
    print("| shipped model (960x540) | whole pipeline ms (C API, 1 thread) | (2 threads) |")
    print("|---|---:|---:|")
    for path in list(shipped.values()) + args.models:
        model = open(path, "rb").read()
        rgb = onnx_channels(path) == 3
        ours = library_pipeline_ms(lib, model, 960, 540, args.runs, rgb=rgb)
        ours_2 = library_pipeline_ms(lib, model, 960, 540, args.runs, threads=2, rgb=rgb)
        name = os.path.relpath(path, mroi.ROOT)
        print(f"| {name} | {ours:.1f} | {ours_2:.1f} |")


def shipped_round(sized, sizes, shipped, runs):
    """One round over the shipped models at every size: rows (size, name, arithmetic,
    multiply-adds, ours 1 thread, ours 2 threads, onnxruntime 1 thread, 2 threads,
    tract 1 thread), ms."""
    table = []
    for size in sizes:
        w, h = map(int, size.split("x"))
        for name in shipped:
            out = subprocess.run([MROI, "model-bench", "--sizes", size, "--runs", str(runs), "--model", sized[size, name]], check=True, capture_output=True, text=True).stdout
            cells = [c.strip() for c in out.strip().splitlines()[-1].strip("|").split("|")]
            macs, arithmetic = float(cells[1].split()[0]) * 1e6, cells[2]
            ours, ours_2, tract = float(cells[3]), float(cells[4]), float(cells[5])
            ort_1, ort_2 = onnxruntime_ms(sized[size, name], w, h, runs, 1), onnxruntime_ms(sized[size, name], w, h, runs, 2)
            table.append((size, name, arithmetic, macs, ours, ours_2, ort_1, ort_2, tract))
    return table


def print_ratios(rounds):
    """The speed ratios in every round and their medians: our int8 against our f32 (one
    thread, each size), ours against onnxruntime on the same file (int8 on one thread;
    f32 on two)."""
    sizes = list(dict.fromkeys(row[0] for row in rounds[0]))
    columns, values = [], []
    for size in sizes:
        columns += [f"int8 / f32, {size}, 1 thread", f"int8 ours / onnxruntime, {size}, 1 thread",
                    f"f32 ours / onnxruntime, {size}, 2 threads"]
    for table in rounds:
        row = {(r[0], r[1]): r for r in table}
        cells = []
        for size in sizes:
            f32, int8 = row[size, "default"], row[size, "default-int8"]
            cells += [f32[4] / int8[4], int8[6] / int8[4], f32[7] / f32[5]]
        values.append(cells)
    print()
    print(f"Speed ratios, round by round (each round: every runtime measured once, {len(rounds)} rounds):")
    print()
    print("| round | " + " | ".join(columns) + " |")
    print("|---|" + "---:|" * len(columns))
    for i, cells in enumerate(values):
        print(f"| {i + 1} | " + " | ".join(f"{c:.2f}x" for c in cells) + " |")
    medians = [statistics.median(v[k] for v in values) for k in range(len(columns))]
    print("| median | " + " | ".join(f"**{c:.2f}x**" for c in medians) + " |")


def onnx_channels(path):
    """The model's `mroi.channels`."""
    import onnx

    props = {p.key: p.value for p in onnx.load(path).metadata_props}
    return int(props.get("mroi.channels", "1"))


if __name__ == "__main__":
    main()
