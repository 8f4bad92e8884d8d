"""`python -m mroi_train`: trains the autoencoder on sea video and exports the library's
ONNX model (and its int8 QDQ version).

    PYTHONPATH=training python3 -m mroi_train --data ../shared/data/seadronessee \\
        --holdout-last 19 --steps 5000 --lr 1e-3 --objective naive --out runs/default \\
        --export models/default.onnx --int8 models/default-int8.onnx

Every `--val-every` steps the model is exported at the analysis size and scored through
the library itself (`mroi eval`) on the held-out frames: R@5% is what the checkpoint is
chosen by, not the loss.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

from . import data
from . import motion as mroi_motion
from . import qat
from .export import write_int8, write_onnx
from .losses import baselines, objective, split
from .model import Arch, BlindSpot, build

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
def _mroi_binary():
    """The `mroi` tool: $MROI_BIN, else the release build, else the debug build."""
    if os.environ.get("MROI_BIN"):
        return os.environ["MROI_BIN"]
    for profile in ("release", "debug"):
        path = os.path.join(ROOT, "target", profile, "mroi")
        if os.path.exists(path):
            return path
    return os.path.join(ROOT, "target", "release", "mroi")


MROI = _mroi_binary()


def holdout(root: str, last: int, out_dir: str):
    """Splits a COCO folder: the last `last` frames of its longest video become a
    validation folder `out_dir` (annotations subset, images linked); returns the ids of
    the held-out images."""
    with open(os.path.join(root, "annotations.json")) as f:
        coco = json.load(f)
    videos: dict[str, list] = {}
    for image in coco["images"]:
        video = (image.get("source") or {}).get("video")
        if video:
            videos.setdefault(video, []).append(image)
    longest = max(videos.values(), key=len)
    longest.sort(key=lambda im: im["source"]["frame_no"])
    held = longest[-last:]
    ids = {im["id"] for im in held}
    os.makedirs(os.path.join(out_dir, "images"), exist_ok=True)
    for image in held:
        link = os.path.join(out_dir, "images", image["file_name"])
        if not os.path.exists(link):
            os.symlink(os.path.abspath(os.path.join(root, "images", image["file_name"])), link)
    subset = dict(coco)
    subset["images"] = held
    subset["annotations"] = [a for a in coco["annotations"] if a["image_id"] in ids]
    with open(os.path.join(out_dir, "annotations.json"), "w") as f:
        json.dump(subset, f)
    return ids


def evaluate(dataset: str, detectors, model=None, momentum=None, noise_passes=None, warmup: int = 0) -> dict:
    """The library's evaluation (`mroi eval`) of `detectors` on `dataset`, the
    autoencoder with `model`, optionally other post-processing: the JSON report's
    results per detector."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "eval.json")
        cmd = [MROI, "eval", "--dataset", dataset, "--detectors", ",".join(detectors), "--warmup", str(warmup),
               "--json", out, "--plot", os.path.join(tmp, "eval.svg"), "--progress", "false"]
        if model:
            cmd += ["--model", model]
        if momentum is not None:
            cmd += ["--momentum", str(momentum)]
        if noise_passes is not None:
            cmd += ["--noise-passes", str(noise_passes)]
        subprocess.run(cmd, check=True, capture_output=True)
        with open(out) as f:
            return json.load(f)["detectors"]


def analysis_size(folder: str) -> tuple[int, int]:
    """The analysis (width, height) the library gives a labelled folder's frames: a clip's
    `clip.json` size, or a COCO folder's first image, over the automatic downscale."""
    clip = os.path.join(folder, "clip.json")
    if os.path.exists(clip):
        with open(clip) as f:
            meta = json.load(f)
        width, height = meta["width"], meta["height"]
    else:
        with open(os.path.join(folder, "annotations.json")) as f:
            image = json.load(f)["images"][0]
        width, height = image["width"], image["height"]
    factor = data.auto_factor(width)
    return width // factor, height // factor


def file_size(model, width: int, height: int) -> tuple[int, int]:
    """The size to export `model` at for an analysis size: that size, or for the
    blind-spot family (sizes in whole cells) that rounded up to 64, which the library
    accepts and pads its frames to."""
    if isinstance(model, BlindSpot):
        return -(-width // 64) * 64, -(-height // 64) * 64
    return width, height


def evaluate_pooled(folders, model, path_prefix: str, warmup: int) -> dict:
    """The autoencoder's R@1, R@2, R@5 and AR over several labelled folders, pooled by
    object: `model` is exported at each folder's analysis size (a file serves one
    resolution), evaluated there through the library, and the counts summed."""
    by_size: dict[tuple[int, int], list[str]] = {}
    for folder in folders:
        by_size.setdefault(analysis_size(folder), []).append(folder)
    found = {"R@1": 0.0, "R@2": 0.0, "R@5": 0.0, "AR": 0.0}
    objects = 0
    for (width, height), group in sorted(by_size.items()):
        width, height = file_size(model, width, height)
        path = f"{path_prefix}-{width}x{height}.onnx"
        write_onnx(model, path, height, width)
        result = evaluate(",".join(group), ["autoencoder"], model=path, warmup=warmup)["autoencoder"]
        for key in found:
            found[key] += result[key] * result["objects"]
        objects += result["objects"]
    return {key: value / max(objects, 1) for key, value in found.items()}


def progress(step: int, steps: int, text: str):
    width = 30
    done = int(width * step / max(steps, 1))
    sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {step}/{steps} {text}")
    sys.stderr.flush()


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", action="append", required=True, help="COCO folder, image folder or .y4m (repeatable)")
    p.add_argument("--out", required=True, help="run folder (checkpoints, log)")
    p.add_argument("--holdout-last", type=int, default=0, help="hold out the last N frames of the longest video of the first --data")
    p.add_argument("--val", action="append", default=[],
                   help="a labelled folder the checkpoint is chosen on, besides the held-out frames (repeatable)")
    p.add_argument("--augment", action="store_true",
                   help="photometric (gain, offset, gamma, blur) and scale (half size) augmentation")
    p.add_argument("--downscale", type=int, default=0, help="analysis downscale (0 = the library's automatic one)")
    p.add_argument("--history", type=int, default=4)
    p.add_argument("--encoder", default="16,16,8,8,4,4", help="channels of the encoder's convolutions")
    p.add_argument("--leaky-slope", type=float, default=0.1)
    p.add_argument("--reconstruct", action="store_true", help="reconstruct the newest frame instead of predicting the next (ablation)")
    p.add_argument("--scale", action="store_true", help="also predict each pixel's expected error; the library divides the error by it")
    p.add_argument("--color", choices=["luma", "rgb"], default="luma",
                   help="what the model sees: luma (C = 1) or red, green and blue planes (C = 3)")
    p.add_argument("--skips", choices=["none", "add", "concat"], default="none",
                   help="U-Net skip connections from the encoder to the decoder")
    p.add_argument("--blind-spot", type=int, default=0,
                   help="> 0: the blind-spot family, the newest frame from its surroundings only, never from "
                        "the square of 2N-1 cells of 4x4 pixels around each cell (implies --reconstruct)")
    p.add_argument("--context", default="16,8,3",
                   help="--blind-spot: features per cell, features per direction, layers per direction")
    p.add_argument("--objective", choices=["l1", "naive", "adversarial"], default="naive")
    p.add_argument("--margin", type=float, default=0.1, help="adversarial: hinge margin of the in-box L1")
    p.add_argument("--adversarial-weight", type=float, default=1.0)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--from", dest="start",
                   help="start from this checkpoint (.pt) or exported f32 file (.onnx, the same --encoder); "
                        "with --steps 0, only export")
    p.add_argument("--qat", action="store_true",
                   help="quantisation-aware: train through the int8 file's roundings (qat.py), ranges measured "
                        "on the int8 calibration stacks at --export-size")
    p.add_argument("--qat-every", type=int, default=250, help="--qat: steps between two measurements of the ranges")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--crop", type=int, default=256)
    p.add_argument("--motion", action="store_true",
                   help="train on windows moved by the library's camera-motion compensation, as the "
                        "autoencoder sees them with MROI_MOTION_ON (its default)")
    p.add_argument("--odd-crops", action="store_true",
                   help="half of the batches cropped to 3/4..1 of --crop per side, so that the model "
                        "sees the right and bottom padding of sizes that are no multiple of 64")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (1: OpenMP busy-waits on shared machines)")
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--export", help="write the chosen model here (ONNX, f32)")
    p.add_argument("--int8", help="also write an int8 QDQ version here")
    p.add_argument("--export-size", default="960x540", help="analysis WxH of the exported file")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    os.makedirs(args.out, exist_ok=True)
    factor = args.downscale or None
    val_dir, held = None, set()
    if args.holdout_last:
        val_dir = os.path.join(args.out, "val")
        held = holdout(args.data[0], args.holdout_last, val_dir)
    # Every folder the checkpoint is chosen on, pooled by object.
    val_folders = ([val_dir] if val_dir else []) + args.val
    sequences = []
    for path in args.data:
        sequences += data.load(path, factor, keep=lambda im: im["id"] not in held, color=args.color)
    arch = Arch(history=args.history, channels=3 if args.color == "rgb" else 1,
                encoder=[int(c) for c in args.encoder.split(",")],
                leaky_slope=args.leaky_slope, reconstruct=args.reconstruct, scale=args.scale,
                skips=args.skips, blind_spot=args.blind_spot,
                context=[int(c) for c in args.context.split(",")])
    samples = data.Samples(sequences, arch.history, (args.crop, args.crop), args.seed, arch.reconstruct,
                           augment=args.augment, odd_crops=args.odd_crops, motion=args.motion)
    model = build(arch)
    if args.start:
        model.load_state_dict(load_state(args.start))
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, max(args.steps, 1))
    width, height = (int(v) for v in args.export_size.split("x"))
    log = open(os.path.join(args.out, "log.jsonl"), "a")
    best = ((-1.0,), None)
    started = time.time()
    qat_stacks = calibration_stacks(sequences, arch, height, width, motion=args.motion) if args.qat else None
    for step in range(1, args.steps + 1):
        if args.qat and (step - 1) % args.qat_every == 0:
            bounds = qat.ranges(model, qat_stacks)
        inputs, target, boxes = (torch.from_numpy(a) for a in samples.batch(args.batch))
        model.set_size(*inputs.shape[-2:])
        prediction = qat.forward(model, inputs, bounds) if args.qat else model(inputs)
        loss = objective(prediction, target, boxes, kind=args.objective, margin=args.margin, weight=args.adversarial_weight)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        if step % 25 == 0 or step == args.steps:
            with torch.no_grad():
                l1 = float(objective(split(prediction, arch.channels)[0], target, boxes, kind="naive"))
            copy, constant = baselines(inputs, target, boxes, arch.history, arch.channels)
            text = f"loss {float(loss):.4f} L1 {l1:.4f} (copy-last {copy:.4f}, 0.5 {constant:.4f})"
            progress(step, args.steps, text)
            log.write(json.dumps({"step": step, "loss": float(loss), "l1": l1, "copy_last": copy, "constant": constant}) + "\n")
        if val_folders and (step % args.val_every == 0 or step == args.steps):
            result = evaluate_pooled(val_folders, model, os.path.join(args.out, f"step{step}"), arch.history)
            r1, r2, r5 = result["R@1"], result["R@2"], result["R@5"]
            sys.stderr.write(f"\n  step {step}: validation R@5 {100 * r5:.1f}% (R@2 {100 * r2:.1f}%, "
                             f"R@1 {100 * r1:.1f}%; {time.time() - started:.0f} s)\n")
            log.write(json.dumps({"step": step, "val_R@5": r5, "val_R@2": r2, "val_R@1": r1, "val_AR": result["AR"]}) + "\n")
            torch.save({"arch": arch.to_dict(), "state": model.state_dict()}, os.path.join(args.out, f"step{step}.pt"))
            # R@2 and R@5 together (the budgets a radio link has); then R@1; then the
            # later step.
            key = (r2 + r5, r1)
            if best[1] is None or key >= best[0]:
                best = (key, step)
        log.flush()
    sys.stderr.write("\n")
    if val_folders and args.steps == 0:
        r5 = evaluate_pooled(val_folders, model, os.path.join(args.out, "model"), arch.history)["R@5"]
        print(f"validation R@5 {100 * r5:.1f}%")
    if best[1] is not None:
        state = torch.load(os.path.join(args.out, f"step{best[1]}.pt"))
        model.load_state_dict(state["state"])
        print(f"chosen: step {best[1]}, validation R@2 + R@5 {100 * best[0][0]:.1f} points")
    torch.save({"arch": arch.to_dict(), "state": model.state_dict()}, os.path.join(args.out, "model.pt"))
    if args.export:
        write_onnx(model, args.export, height, width)
        print(f"wrote {args.export} ({width}x{height}, {model.macs(height, width) / 1e6:.0f} M multiply-adds)")
    if args.int8:
        f32_path = args.export or os.path.join(args.out, "model.onnx")
        if not args.export:
            write_onnx(model, f32_path, height, width)
        stacks = calibration_stacks(sequences, arch, height, width, motion=args.motion)
        write_int8(f32_path, args.int8, stacks)
        print(f"wrote {args.int8} (int8 QDQ, calibrated on {len(stacks)} training stacks)")


def load_state(path: str) -> dict:
    """A model's weights from a trainer checkpoint (.pt) or an exported f32 file
    (.onnx, whose initializers keep the module names)."""
    if not path.endswith(".onnx"):
        return torch.load(path)["state"]
    import onnx
    from onnx import numpy_helper

    proto = onnx.load(path)
    return {t.name: torch.from_numpy(numpy_helper.to_array(t).copy()) for t in proto.graph.initializer}


def calibration_stacks(sequences, arch, height, width, count: int | None = None, motion: bool = False):
    """Input stacks `[n*C, H, W]` of whole training frames at the export size: every
    window's, or `count` of them evenly spaced; with `motion`, as the compensation moved
    them when the frame after them arrived."""
    stacks = []
    for seq in sequences:
        if seq.frames and seq.frames[0].shape[-2:] != (height, width):
            continue
        shifts = data.motion_shifts(seq) if motion else None
        for start in seq.windows(arch.history + 1):
            frames = seq.frames[start : start + arch.history + 1]
            if shifts is not None:
                frames = mroi_motion.compensated(frames, shifts[start : start + arch.history + 1])
            frames = frames[: arch.history]
            planes = [f.reshape(arch.channels, height, width) for f in frames]
            stacks.append(np.concatenate(planes).astype(np.float32) / 255.0)
    if count is None:
        return stacks
    step = max(1, len(stacks) // count)
    return stacks[::step][:count]


if __name__ == "__main__":
    main()
