"""The whole pipeline's time per frame through the C API at 1080p NV12, with the
autoencoder at the library's defaults (its built-in int8 model), on 1 and 2 threads
(`cfg.threads`), in the same run as onnxruntime's CPU session of the f32 model alone
(`models/default.onnx`, 2 threads; what the int8 model was quantized from). Rounds
alternate the three, each round taking the median of `--runs` calls of each; the table
gives each one's minimum over the rounds (the machine's load drifts over minutes and
only ever slows a run) and the ratios of those minima.

    cargo build --release --workspace
    pip install -r bench/requirements.txt
    python3 bench/pipeline.py [--rounds 6] [--runs 30] [--json results/pipeline-speed.json]

Frames: `mroi synth` at 1920x1080 (the synthetic sea with its objects and camera
motion), converted to NV12, pushed in a loop after the history is filled.
"""
import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import onnxruntime as ort

import mroi_ctypes as mroi

MROI = os.path.join(mroi.ROOT, "target", "release", "mroi")
WIDTH, HEIGHT = 1920, 1080


def synth_nv12(count):
    """`count` frames of `mroi synth` at 1080p as (y, uv) NV12 planes."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([MROI, "synth", "--out", tmp, "--width", str(WIDTH), "--height", str(HEIGHT),
                        "--frames", str(count)], check=True, capture_output=True)
        data = open(os.path.join(tmp, "clip.y4m"), "rb").read()
    frames = []
    at = data.index(b"\n") + 1
    size = WIDTH * HEIGHT * 3 // 2
    while at < len(data):
        at = data.index(b"\n", at) + 1  # the FRAME line
        i420 = np.frombuffer(data, np.uint8, size, at)
        at += size
        y = np.ascontiguousarray(i420[:WIDTH * HEIGHT].reshape(HEIGHT, WIDTH))
        quarter = WIDTH * HEIGHT // 4
        u = i420[WIDTH * HEIGHT:WIDTH * HEIGHT + quarter].reshape(HEIGHT // 2, WIDTH // 2)
        v = i420[WIDTH * HEIGHT + quarter:].reshape(HEIGHT // 2, WIDTH // 2)
        uv = np.empty((HEIGHT // 2, WIDTH), np.uint8)
        uv[:, 0::2], uv[:, 1::2] = u, v
        frames.append((y, uv))
    return frames


def pipeline(lib, frames, threads):
    """A function pushing the next frame through a context of the built-in default
    autoencoder on `threads` threads (history already filled), and the context."""
    ctx = mroi.Context(lib, WIDTH, HEIGHT, "nv12", "autoencoder", threads=threads)
    descriptors = [mroi.nv12_frame(y, uv) for y, uv in frames]
    state = {"i": 0}

    def push():
        ctx.push(descriptors[state["i"] % len(descriptors)])
        state["i"] += 1

    for _ in range(6):
        push()
    return push, ctx


def onnxruntime_f32(threads):
    """A function running the f32 model once in onnxruntime (CPU, `threads` threads)."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    path = os.path.join(mroi.ROOT, "models", "default.onnx")
    session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    shape = [d if isinstance(d, int) else 1 for d in session.get_inputs()[0].shape]
    frames = np.random.default_rng(1).random(shape, dtype=np.float32)
    name = session.get_inputs()[0].name
    return lambda: session.run(None, {name: frames}), "x".join(map(str, shape))


def median_ms(call, runs):
    samples = []
    for _ in range(runs):
        start = time.perf_counter()
        call()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples) * 1e3


def provenance(argv):
    """The record a result file carries (as `mroi`'s result files do): the command, the
    commit (with "+changes" for a tree with uncommitted changes), the CPU, its cores and
    the date."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=mroi.ROOT, capture_output=True, text=True).stdout.strip()
    commit = git("rev-parse", "--short=12", "HEAD") or "unknown"
    if git("status", "--porcelain", "--untracked-files=no"):
        commit += "+changes"
    return {"command": " ".join(["python3", "bench/pipeline.py", *argv]), "commit": commit,
            "cpu": cpu_name(), "threads": os.cpu_count(), "date": time.strftime("%Y-%m-%d", time.gmtime())}


def cpu_name():
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--json", help="write the rounds and minima here")
    args = parser.parse_args()
    lib = mroi.load()
    frames = synth_nv12(16)
    one, ctx_one = pipeline(lib, frames, 1)
    two, ctx_two = pipeline(lib, frames, 2)
    peer, peer_shape = onnxruntime_f32(2)
    runners = [("pipeline, 1 thread", one), ("pipeline, 2 threads", two),
               ("onnxruntime f32 model alone, 2 threads", peer)]
    for _, call in runners:
        median_ms(call, 3)  # warm caches and the threads
    rounds = []
    for _ in range(args.rounds):
        rounds.append({name: median_ms(call, args.runs) for name, call in runners})
    ctx_one.close()
    ctx_two.close()
    best = {name: min(r[name] for r in rounds) for name, _ in runners}
    ratios = {
        "threads=2 / onnxruntime": best["pipeline, 2 threads"] / best["onnxruntime f32 model alone, 2 threads"],
        "threads=1 / onnxruntime": best["pipeline, 1 thread"] / best["onnxruntime f32 model alone, 2 threads"],
        "scaling, 1 thread / 2 threads": best["pipeline, 1 thread"] / best["pipeline, 2 threads"],
    }
    machine = f"{cpu_name()}, {os.cpu_count()} cores; onnxruntime {ort.__version__} on {peer_shape}"
    print(machine)
    print(f"minimum over {args.rounds} rounds of the median of {args.runs} calls, ms:")
    for name, value in best.items():
        print(f"  {name}: {value:.2f}")
    for name, value in ratios.items():
        print(f"  {name}: {value:.2f}x")
    if args.json:
        with open(args.json, "w") as out:
            json.dump({"provenance": provenance(sys.argv[1:]), "machine": machine,
                       "size": f"{WIDTH}x{HEIGHT} NV12", "rounds": rounds,
                       "runs": args.runs, "minimum_ms": best, "ratios": ratios}, out, indent=1)
            out.write("\n")


if __name__ == "__main__":
    main()
