"""The autoencoder in the family the library's executor runs: stride-2 3x3 convolutions
down, stride-2 3x3 transposed convolutions back, LeakyReLU between layers (plain ReLUs
in the narrow layers die; docs/decisions.md), a sigmoid on the output. Optionally the model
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
    # > 0: the blind-spot family instead (`BlindSpot`): the newest frame reconstructed from
    # its surroundings only, never from the square of 2 * blind_spot - 1 cells of 4x4
    # pixels around each cell, in no frame of the history; `context` gives its widths:
    # [features per cell, features per direction, layers per direction after the shift].
    blind_spot: int = 0
    context: list = field(default_factory=lambda: [16, 8, 3])

    def __post_init__(self):
        if self.blind_spot > 0:
            self.reconstruct = True  # it reconstructs the newest frame, whose own cell it never reads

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


class _Masked(nn.Conv2d):
    """A stride-1 convolution that reads only the offsets `rows` x `cols` (inclusive
    ranges, relative to the output cell) of its input: a symmetric kernel padded to keep
    the size, the taps outside those offsets held at zero (`bake` writes them into the
    weights for export)."""

    def __init__(self, inputs: int, outputs: int, rows, cols):
        ry, rx = max(abs(rows[0]), abs(rows[1])), max(abs(cols[0]), abs(cols[1]))
        super().__init__(inputs, outputs, (2 * ry + 1, 2 * rx + 1), padding=(ry, rx))
        mask = torch.zeros(1, 1, 2 * ry + 1, 2 * rx + 1)
        mask[..., ry + rows[0] : ry + rows[1] + 1, rx + cols[0] : rx + cols[1] + 1] = 1.0
        self.register_buffer("mask", mask)
        self.baked = False

    def bake(self):
        with torch.no_grad():
            self.weight.mul_(self.mask)
        self.baked = True

    def forward(self, x):
        weight = self.weight if self.baked else self.weight * self.mask
        return nn.functional.conv2d(x, weight, self.bias, padding=self.padding)

    def taps(self, executed: bool = True) -> int:
        """Taps per input and output channel: as the exported file runs them (the kernel
        trimmed to its padding, `export.trim_zero_taps`), or only the non-zero ones."""
        if not executed:
            return int(self.mask.sum())
        extent = 1
        for axis, pad in ((2, self.padding[0]), (3, self.padding[1])):
            used = self.mask.sum(dim=tuple(a for a in range(4) if a != axis)).nonzero().flatten()
            size = self.mask.shape[axis]
            extent *= size - min(int(used[0]), pad) - min(size - 1 - int(used[-1]), pad)
        return extent


def _offsets(direction: str, near: int, far: int):
    """(rows, cols) of a `direction` ("up", "down", "left", "right") read from `near` to
    `far` cells away, three cells wide across it."""
    along = (-far, -near) if direction in ("up", "left") else (near, far)
    return (along, (-1, 1)) if direction in ("up", "down") else ((-1, 1), along)


class BlindSpot(nn.Module):
    """Frames `[B, n*C, H, W]` (oldest first, ending with the newest, H and W multiples
    of 4) -> the newest frame as its surroundings predict it `[B, C or 2C, H, W]`.

    The frames are cut into cells of 4x4 pixels (one stride-4 convolution); four
    branches read the cells above, below, left and right of each cell, each first
    `blind_spot` cells away (a shifted convolution), then further along its direction
    only (convolutions that read their own row or column and the ones before it); 1x1
    convolutions join the four, and a stride-4 transposed convolution paints each cell's
    4x4 pixels. No output pixel depends on the frames inside the square of 2 * blind_spot
    - 1 cells around its own cell: an object smaller than that cannot predict itself, and
    a drifting one is not copied from its past as a next-frame predictor copies it."""

    CELL = 4
    DIRECTIONS = ("up", "down", "left", "right")

    def __init__(self, arch: Arch):
        super().__init__()
        self.arch = arch
        features, branch, depth = arch.context
        hole = arch.blind_spot
        self.patch = nn.Conv2d(arch.history * arch.channels, features, self.CELL, stride=self.CELL)
        self.branches = nn.ModuleList()
        for direction in self.DIRECTIONS:
            layers = [_Masked(features, branch, *_offsets(direction, hole, hole + 2))]
            layers += [_Masked(branch, branch, *_offsets(direction, 0, 2)) for _ in range(depth)]
            self.branches.append(nn.ModuleList(layers))
        self.join = nn.Conv2d(len(self.DIRECTIONS) * branch, features, 1)
        self.mix = nn.Conv2d(features, features, 1)
        self.paint = nn.ConvTranspose2d(features, arch.outputs, self.CELL, stride=self.CELL)
        self.act = nn.LeakyReLU(arch.leaky_slope)
        with torch.no_grad():
            self.paint.bias.zero_()

    def set_size(self, height: int, width: int):
        if height % self.CELL or width % self.CELL:
            raise ValueError(f"the blind-spot model needs sizes that are multiples of {self.CELL}, not {width}x{height}")

    def bake(self):
        """Writes the masks into the weights (for export)."""
        for layers in self.branches:
            for layer in layers:
                layer.bake()

    def forward(self, x):
        cells = self.act(self.patch(x))
        seen = []
        for layers in self.branches:
            y = cells
            for layer in layers:
                y = self.act(layer(y))
            seen.append(y)
        y = self.act(self.join(torch.cat(seen, dim=1)))
        y = self.act(self.mix(y))
        return torch.sigmoid(self.paint(y))

    def macs(self, height: int, width: int, executed: bool = True) -> int:
        """Multiply-adds per frame at `height x width` (`executed`: every tap of the
        exported kernels, the zeros the trim leaves included; else the non-zero ones)."""
        cells = (height // self.CELL) * (width // self.CELL)
        total = self.patch.in_channels * self.patch.out_channels * self.CELL**2
        for layers in self.branches:
            for layer in layers:
                total += layer.in_channels * layer.out_channels * layer.taps(executed)
        total += self.join.in_channels * self.join.out_channels + self.mix.in_channels * self.mix.out_channels
        total += self.paint.in_channels * self.paint.out_channels * self.CELL**2
        return total * cells


def build(arch: Arch) -> nn.Module:
    """The model `arch` describes: `BlindSpot` where it has a blind spot, else `Autoencoder`."""
    return BlindSpot(arch) if arch.blind_spot > 0 else Autoencoder(arch)
