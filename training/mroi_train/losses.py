"""Objectives (the paper's): plain L1; "naive" ignores the loss inside the annotated
boxes; "adversarial" also pushes the loss inside boxes up, through a hinge that stops at
`margin`, so it cannot diverge. An optional sea mask (below the horizon) restricts
everything to the sea."""
from __future__ import annotations

import torch


def _mean(values, weights):
    total = weights.sum()
    return (values * weights).sum() / total.clamp_min(1.0), total


def objective(prediction, target, boxes=None, sea=None, kind: str = "naive", margin: float = 0.1, weight: float = 1.0):
    """The training loss. `boxes` and `sea` are `[B, 1, H, W]` masks (1 = inside a box,
    1 = sea); `kind` is `l1`, `naive` or `adversarial`."""
    error = (prediction - target).abs()
    sea = torch.ones_like(error) if sea is None else sea
    if kind == "l1" or boxes is None:
        return _mean(error, sea)[0]
    normal = sea * (1.0 - boxes)
    loss, _ = _mean(error, normal)
    if kind == "naive":
        return loss
    if kind != "adversarial":
        raise ValueError(f"unknown objective {kind!r}")
    inside, count = _mean(error, sea * boxes)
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
