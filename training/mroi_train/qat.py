"""Quantisation-aware fine-tuning: the model's forward pass with the roundings that
onnxruntime's `quantize_static` puts into the int8 QDQ file (`export.write_int8`), so
that training sees what the int8 model computes.

The file rounds, per tensor to uint8 with MinMax ranges over the calibration stacks
(the range widened to hold 0, `scale = (max - min) / 255`), the input, every layer's
sum and every activation's output (the last layer's sigmoid included); the weights
are int8 with one symmetric scale per output channel (`scale = max|w| / 127`, codes
-127..127). Here each rounding is `torch.fake_quantize_*` (a straight-through gradient
inside the range), and the activation ranges are measured as the quantiser measures
them, on the same stacks, with the float weights of the moment (`ranges`, refreshed
every few hundred steps while the weights move)."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .model import Autoencoder


def _tensors(model: Autoencoder, x, visit, weight):
    """Runs the chain `model` on `x`: `visit(name, tensor)` returns each tensor the int8
    file rounds (the input, every layer's sum and activation output) as the pass goes
    on with it; `weight(w, axis)` gives the weights each layer uses (`axis`: their
    output channels)."""
    if model.arch.skips != "none":
        raise ValueError("quantisation-aware training supports the chain (no skips)")
    x = visit("input", x)
    for i, conv in enumerate(model.down):
        x = F.conv2d(x, weight(conv.weight, 0), conv.bias, stride=conv.stride, padding=conv.padding)
        x = visit(f"down{i}.sum", x)
        x = visit(f"down{i}.act", model.act(x))
    last = len(model.up) - 1
    for i, deconv in enumerate(model.up):
        x = F.conv_transpose2d(x, weight(deconv.weight, 1), deconv.bias, stride=deconv.stride,
                               padding=deconv.padding, output_padding=deconv.output_padding)
        x = visit(f"up{i}.sum", x)
        x = visit(f"up{i}.act", torch.sigmoid(x) if i == last else model.act(x))
    return x


@torch.no_grad()
def ranges(model: Autoencoder, stacks) -> dict:
    """Every rounded tensor's (min, max) over the input stacks `[n*C, H, W]`, 0
    included, as onnxruntime's MinMax calibration measures them (float weights), in
    graph order (the order of the file's `QuantizeLinear` nodes)."""
    found: dict[str, list] = {}

    def visit(name, t):
        bounds = found.setdefault(name, [0.0, 0.0])
        bounds[0] = min(bounds[0], float(t.min()))
        bounds[1] = max(bounds[1], float(t.max()))
        return t

    was = model.training
    model.eval()
    for stack in stacks:
        model.set_size(*stack.shape[-2:])
        _tensors(model, torch.from_numpy(np.ascontiguousarray(stack))[None], visit, lambda w, axis: w)
    model.train(was)
    return found


def _activation(t, bounds):
    """`t` rounded to the uint8 grid of the range `bounds`."""
    low, high = bounds
    scale = max((high - low) / 255.0, 1e-8)
    zero = int(round(-low / scale))
    return torch.fake_quantize_per_tensor_affine(t, scale, zero, 0, 255)


def _weight(w, axis):
    """`w` on its int8 grids, one symmetric scale per index of `axis`."""
    absmax = w.detach().abs().amax(dim=[d for d in range(w.dim()) if d != axis]).clamp_min(1e-8)
    scale = (absmax / 127.0).float()
    zero = torch.zeros_like(scale, dtype=torch.int32)
    return torch.fake_quantize_per_channel_affine(w, scale, zero, axis, -127, 127)


def forward(model: Autoencoder, x, bounds: dict):
    """The model's output on `x` with the int8 file's roundings (`bounds`: [`ranges`])."""
    return _tensors(model, x, lambda name, t: _activation(t, bounds[name]), _weight)
