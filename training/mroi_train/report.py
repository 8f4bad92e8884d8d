"""`python -m mroi_train.report`: the model card's numbers, through the library (`mroi
eval`) on the held-out validation frames: R@5% and AR of the default model (f32 and
int8) next to frame differencing, the mean filter and the mixture, and the paper's
ablation (plain reconstruction; + future frames; + noise remover; + momentum).

    PYTHONPATH=training python3 -m mroi_train.report --val runs/default/val \\
        --reconstruction runs/reconstruction/model.onnx
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile

from .cli import MROI, ROOT


def run_eval(dataset, detectors, model=None, momentum=None, noise_passes=None, warmup=4):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "e.json")
        cmd = [MROI, "eval", "--dataset", dataset, "--detectors", ",".join(detectors), "--warmup", str(warmup),
               "--json", out, "--plot", os.path.join(tmp, "e.svg"), "--progress", "false"]
        if model:
            cmd += ["--model", model]
        if momentum is not None:
            cmd += ["--momentum", str(momentum)]
        if noise_passes is not None:
            cmd += ["--noise-passes", str(noise_passes)]
        subprocess.run(cmd, check=True, capture_output=True)
        with open(out) as f:
            return json.load(f)["detectors"]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--val", required=True, help="validation COCO folder (written by --holdout-last)")
    p.add_argument("--model", default=os.path.join(ROOT, "models", "default.onnx"))
    p.add_argument("--int8", default=os.path.join(ROOT, "models", "default-int8.onnx"))
    p.add_argument("--reconstruction", help="a model trained with --reconstruct (ablation's first row)")
    p.add_argument("--json", help="write every number here")
    args = p.parse_args()
    results = {}
    rows = []
    classical = run_eval(args.val, ["frame_diff", "mean_filter", "gmm"])
    for name, r in classical.items():
        rows.append((name, r))
    for label, path in [("autoencoder (models/default.onnx)", args.model), ("autoencoder int8 (models/default-int8.onnx)", args.int8)]:
        rows.append((label, run_eval(args.val, ["autoencoder"], model=path)["autoencoder"]))
    lines = ["| detector | R@5 | R@15 | R@25 | AR | frames | objects |", "|---|---:|---:|---:|---:|---:|---:|"]
    for name, r in rows:
        lines.append(f"| {name} | {100 * r['R@5']:.1f} | {100 * r['R@15']:.1f} | {100 * r['R@25']:.1f} | {100 * r['AR']:.1f} | {r['frames_evaluated']} | {r['objects']} |")
        results[name] = r
    print("\n".join(lines))
    ablation = []
    if args.reconstruction:
        ablation.append(("plain reconstruction (no noise remover, momentum 1)", args.reconstruction, 1, 0))
    ablation += [
        ("+ future frames (predict the next frame)", args.model, 1, 0),
        ("+ noise remover (3 passes)", args.model, 1, 3),
        ("+ momentum (2 frames)", args.model, 2, 3),
    ]
    lines = ["| variant | R@5 | AR |", "|---|---:|---:|"]
    for label, path, momentum, passes in ablation:
        r = run_eval(args.val, ["autoencoder"], model=path, momentum=momentum, noise_passes=passes)["autoencoder"]
        lines.append(f"| {label} | {100 * r['R@5']:.1f} | {100 * r['AR']:.1f} |")
        results[label] = r
    print()
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
