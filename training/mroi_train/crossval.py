"""`python -m mroi_train.crossval`: a trained model (`.pt`) next to the classical
detectors on several labelled folders, through the library (`mroi eval`), one table row
per sequence and detector. The model is exported at each folder's analysis size (a file
serves one resolution), in f32 and, with `--int8`, also as int8 QDQ calibrated on
`--calibrate-on` folders (training data, never the folders evaluated).

    PYTHONPATH=training python3 -m mroi_train.crossval --model runs/x/model.pt \\
        --data runs/x/val --data out/seq/val-852-left --warmup 4 [--calibrate 1] [--int8]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import torch

from . import data
import numpy as np

from .cli import MROI, analysis_size, file_size
from .export import write_int8, write_onnx
from .model import Arch, build


def fitted_stacks(sequences, arch, height: int, width: int, count: int = 16):
    """Input stacks `[n*C, H, W]` of training frames at `height x width`: the frames'
    top-left corner, mirrored at the edges where a frame is smaller."""
    stacks = []
    for seq in sequences:
        for start in seq.windows(arch.history + 1):
            frames = [f.reshape(arch.channels, *f.shape[-2:]) for f in seq.frames[start : start + arch.history]]
            stack = np.concatenate(frames).astype(np.float32) / 255.0
            fh, fw = stack.shape[1:]
            stack = np.pad(stack, ((0, 0), (0, max(0, height - fh)), (0, max(0, width - fw))), mode="reflect")
            stacks.append(stack[:, :height, :width])
    step = max(1, len(stacks) // count)
    return stacks[::step][:count]


def run_eval(folder: str, detectors, model: str | None, warmup: int, calibrate: int) -> dict:
    """`mroi eval` of `detectors` on one folder: per detector, per sequence, R@1/R@2/R@5/AR."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "eval.json")
        cmd = [MROI, "eval", "--dataset", folder, "--detectors", ",".join(detectors), "--warmup", str(warmup),
               "--json", out, "--plot", os.path.join(tmp, "eval.svg"), "--progress", "false",
               "--calibrate", str(calibrate)]
        if model:
            cmd += ["--model", model]
        subprocess.run(cmd, check=True, capture_output=True)
        with open(out) as f:
            return json.load(f)["detectors"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="a trainer checkpoint (.pt)")
    p.add_argument("--data", action="append", required=True, help="labelled folder (repeatable)")
    p.add_argument("--detectors", default="frame_diff,mean_filter,gmm", help="classical detectors beside it")
    p.add_argument("--warmup", type=int, default=4)
    p.add_argument("--calibrate", type=int, default=0, help="the grid's row calibration (0 or 1)")
    p.add_argument("--int8", action="store_true", help="also the int8 version")
    p.add_argument("--calibrate-on", action="append", default=[], help="int8 calibration folders")
    p.add_argument("--json", help="write the rows here")
    args = p.parse_args(argv)
    state = torch.load(args.model)
    model = build(Arch(**state["arch"]))
    model.load_state_dict(state["state"])
    sequences = [s for folder in args.calibrate_on for s in data.load(folder, color=model.arch.color)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for folder in args.data:
            width, height = file_size(model, *analysis_size(folder))
            f32 = os.path.join(tmp, f"model-{width}x{height}.onnx")
            write_onnx(model, f32, height, width)
            runs = [("autoencoder", f32)]
            if args.int8:
                int8 = os.path.join(tmp, f"model-{width}x{height}-int8.onnx")
                write_int8(f32, int8, fitted_stacks(sequences, model.arch, height, width))
                runs.append(("autoencoder int8", int8))
            results = {}
            if args.detectors:
                results.update(run_eval(folder, args.detectors.split(","), None, args.warmup, args.calibrate))
            for name, path in runs:
                results[name] = run_eval(folder, ["autoencoder"], path, args.warmup, args.calibrate)["autoencoder"]
            for detector, result in results.items():
                for sequence, r in result["sequences"].items():
                    rows.append({"sequence": sequence, "detector": detector, "R@1": r["R@1"], "R@2": r["R@2"],
                                 "R@5": r["R@5"], "AR": r["AR"], "objects": r["objects"]})
    print("| sequence | detector | R@1 | R@2 | R@5 | AR | objects |\n|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['sequence']} | {r['detector']} | {100 * r['R@1']:.1f} | {100 * r['R@2']:.1f} | "
              f"{100 * r['R@5']:.1f} | {100 * r['AR']:.1f} | {r['objects']} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
