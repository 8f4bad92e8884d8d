"""`python -m mroi_train.report`: the model card's numbers, through the library (`mroi
eval`) on the held-out validation frames: R@5% and AR of the default model (f32 and
int8) next to frame differencing, the mean filter and the mixture, and the paper's
ablation (plain reconstruction; + future frames; + noise remover; + momentum), plus
what the predicted scale adds (a model of the same architecture trained without it).

    PYTHONPATH=training python3 -m mroi_train.report --val runs/default/val \\
        --reconstruction runs/reconstruction/model.onnx --unscaled runs/plain/model.onnx
"""
from __future__ import annotations

import argparse
import json
import os

from .cli import ROOT, evaluate


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--val", required=True, help="validation COCO folder (written by --holdout-last)")
    p.add_argument("--model", default=os.path.join(ROOT, "models", "default.onnx"))
    p.add_argument("--int8", default=os.path.join(ROOT, "models", "default-int8.onnx"))
    p.add_argument("--reconstruction", help="a model trained with --reconstruct (ablation's first row)")
    p.add_argument("--unscaled", help="the same architecture trained without --scale (the ablation's last row)")
    p.add_argument("--json", help="write every number here")
    args = p.parse_args()
    results = {}
    rows = []
    classical = evaluate(args.val, ["frame_diff", "mean_filter", "gmm"], warmup=4)
    for name, r in classical.items():
        rows.append((name, r))
    for label, path in [("autoencoder (models/default.onnx)", args.model), ("autoencoder int8 (models/default-int8.onnx)", args.int8)]:
        rows.append((label, evaluate(args.val, ["autoencoder"], model=path, warmup=4)["autoencoder"]))
    lines = ["| detector | R@1 | R@2 | R@5 | R@15 | AR | frames | objects |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in rows:
        recalls = " | ".join(f"{100 * r[k]:.1f}" for k in ("R@1", "R@2", "R@5", "R@15", "AR"))
        lines.append(f"| {name} | {recalls} | {r['frames_evaluated']} | {r['objects']} |")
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
    if args.unscaled:
        ablation.append(("the same without the predicted scale", args.unscaled, 2, 3))
    lines = ["| variant | R@1 | R@2 | R@5 | AR |", "|---|---:|---:|---:|---:|"]
    for label, path, momentum, passes in ablation:
        r = evaluate(args.val, ["autoencoder"], model=path, momentum=momentum, noise_passes=passes, warmup=4)["autoencoder"]
        recalls = " | ".join(f"{100 * r[k]:.1f}" for k in ("R@1", "R@2", "R@5", "AR"))
        lines.append(f"| {label} | {recalls} |")
        results[label] = r
    print()
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
