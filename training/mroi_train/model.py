"""The autoencoder in the family the library's executor runs: stride-2 3x3 convolutions
down, stride-2 3x3 transposed convolutions back, LeakyReLU between layers (plain ReLUs
in the narrow layers die, see issue C), a sigmoid on the output. Optionally the model
also predicts each pixel's expected absolute error (a Laplace scale): the library then
divides the error map by it, as the mixture of Gaussians divides by its standard
deviation, so restless water (wave crests, glitter) stops outranking objects."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn


@dataclass
class Arch:
    """What the model is: its contract (history, channels) and its layers."""

    history: int = 4
    channels: int = 1
    encoder: list = field(default_factory=lambda: [16, 16, 8, 8, 4, 4])
    leaky_slope: float = 0.1
    reconstruct: bool = False  # True: reconstruct the newest input (ablation baseline)
    # True: also predict every pixel's expected absolute error (the output's second half,
    # `mroi.output = prediction_scale`); the library divides the error by it.
    scale: bool = False
    # Skip connections from the encoder to the decoder (U-Net style, in the library's
    # executor family): "none" (the paper's chain), "add" (a decoder layer adds the
    # encoder output of its size after its activation) or "concat" (the next decoder
    # layer reads both, joined on channels).
    skips: str = "none"

    @property
    def color(self) -> str:
        """The frames' colour as the trainer's data and the file's `mroi.color` name it."""
        return "luma" if self.channels == 1 else "rgb"

    @property
    def outputs(self) -> int:
        return self.channels * (2 if self.scale else 1)

    def to_dict(self):
        return asdict(self)


def encoder_sizes(height: int, width: int, depth: int):
    """(h, w) at every level: the input, then ceil(/2) per stride-2 convolution."""
    sizes = [(height, width)]
    for _ in range(depth):
        h, w = sizes[-1]
        sizes.append(((h + 1) // 2, (w + 1) // 2))
    return sizes


class Autoencoder(nn.Module):
    """Frames `[B, n*C, H, W]` in [0, 1], oldest first -> prediction `[B, C, H, W]`
    (with `arch.scale`, `[B, 2C, H, W]`: the prediction, then its expected error)."""

    def __init__(self, arch: Arch):
        super().__init__()
        self.arch = arch
        widths = [arch.history * arch.channels] + list(arch.encoder)
        self.down = nn.ModuleList(
            nn.Conv2d(widths[i], widths[i + 1], 3, stride=2, padding=1) for i in range(len(arch.encoder))
        )
        if arch.skips not in ("none", "add", "concat"):
            raise ValueError(f"skips must be none, add or concat, not {arch.skips!r}")
        back = list(reversed(arch.encoder)) + [arch.outputs]
        joined = [2 if arch.skips == "concat" and i > 0 else 1 for i in range(len(back) - 1)]
        self.up = nn.ModuleList(
            nn.ConvTranspose2d(joined[i] * back[i], back[i + 1], 3, stride=2, padding=1, output_padding=1)
            for i in range(len(arch.encoder))
        )
        self.act = nn.LeakyReLU(arch.leaky_slope)
        with torch.no_grad():  # start near mid-grey, not at a saturated sigmoid
            self.up[-1].bias.zero_()

    def set_size(self, height: int, width: int):
        """Fixes every transposed convolution's output_padding so the output is exactly
        `height x width` (ONNX files have one fixed size)."""
        sizes = encoder_sizes(height, width, len(self.down))
        for k, layer in enumerate(self.up):
            (ih, iw), (th, tw) = sizes[-1 - k], sizes[-2 - k]
            layer.output_padding = (th - (2 * ih - 1), tw - (2 * iw - 1))

    def forward(self, x):
        encoded = []
        for conv in self.down:
            x = self.act(conv(x))
            encoded.append(x)
        depth = len(self.up)
        for i, deconv in enumerate(self.up):
            if self.arch.skips == "concat" and i > 0:
                x = torch.cat([x, encoded[depth - 1 - i]], dim=1)
            x = deconv(x)
            if i + 1 == depth:
                return torch.sigmoid(x)
            x = self.act(x)
            if self.arch.skips == "add":
                x = x + encoded[depth - 2 - i]
        return x

    def macs(self, height: int, width: int) -> int:
        """Multiply-adds per frame at `height x width`."""
        sizes = encoder_sizes(height, width, len(self.down))
        total = 0
        for k, conv in enumerate(self.down):
            h, w = sizes[k + 1]
            total += h * w * conv.in_channels * conv.out_channels * 9
        for k, deconv in enumerate(self.up):
            h, w = sizes[-1 - k]
            total += h * w * deconv.in_channels * deconv.out_channels * 9
        return total
