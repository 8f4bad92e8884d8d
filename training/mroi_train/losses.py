"""Objectives (the paper's): plain L1; "naive" ignores the loss inside the annotated
boxes; "adversarial" also pushes the loss inside boxes up, through a hinge that stops at
`margin`, so it cannot diverge. An optional sea mask (below the horizon) restricts
everything to the sea.

A model that predicts its scale (`[B, 2C, H, W]`: prediction, expected absolute error)
is trained by the Laplace negative log-likelihood `|e| / b + log b` with
`b = SCALE_FLOOR + scale` (the library's error map is `|e| / b`); the box masks apply to
it the same way, and the adversarial hinge acts on `|e| / b`."""
from __future__ import annotations

import torch


def _mean(values, weights):
    """The weighted mean of `values`, with `weights` broadcast to their shape (a
    one-channel mask weighs every channel of an RGB error), and the total weight."""
    weights = weights.expand_as(values)
    total = weights.sum()
    return (values * weights).sum() / total.clamp_min(1.0), total


# The library's `SCALE_FLOOR` (src/model/network.rs): one grey level.
SCALE_FLOOR = 1.0 / 255.0


def split(output, channels: int):
    """(prediction, scale or None) of a model output with `channels` per frame."""
    if output.shape[1] == 2 * channels:
        return output[:, :channels], output[:, channels:]
    return output, None


def scaled_error(output, target):
    """The library's error map of `output` (`[B, C or 2C, H, W]`) against `target`."""
    prediction, scale = split(output, target.shape[1])
    error = (prediction - target).abs()
    return error if scale is None else error / (SCALE_FLOOR + scale)


def objective(prediction, target, boxes=None, sea=None, kind: str = "naive", margin: float = 0.1, weight: float = 1.0):
    """The training loss. `boxes` and `sea` are `[B, 1, H, W]` masks (1 = inside a box,
    1 = sea); `kind` is `l1`, `naive` or `adversarial`. `prediction` may carry its scale
    (see the module's doc)."""
    mean, scale = split(prediction, target.shape[1])
    if scale is None:
        error = (mean - target).abs()
    else:
        b = SCALE_FLOOR + scale
        error = (mean - target).abs() / b + torch.log(b)
    sea = torch.ones_like(error) if sea is None else sea
    if kind == "l1" or boxes is None:
        return _mean(error, sea)[0]
    normal = sea * (1.0 - boxes)
    loss, _ = _mean(error, normal)
    if kind == "naive":
        return loss
    if kind != "adversarial":
        raise ValueError(f"unknown objective {kind!r}")
    inside, count = _mean(error if scale is None else scaled_error(prediction, target), sea * boxes)
    if count > 0:
        loss = loss + weight * torch.relu(margin - inside)
    return loss


def baselines(inputs, target, boxes=None, history: int = 4, channels: int = 1):
    """L1 outside the boxes of copying the newest input frame, and of predicting 0.5."""
    newest = inputs[:, (history - 1) * channels : history * channels]
    weights = torch.ones_like(target) if boxes is None else 1.0 - boxes
    copy = _mean((newest - target).abs(), weights)[0]
    constant = _mean((0.5 - target).abs(), weights)[0]
    return float(copy), float(constant)
