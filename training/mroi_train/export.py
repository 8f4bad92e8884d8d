"""ONNX export to the library's model contract (models/README.md): one input `frames`
`[1, n*C, H, W]`, one output `prediction` `[1, C, H, W]`, opset 17, one self-contained
file, `metadata_props` mroi.history / channels / color / width / height / target; and
an int8 QDQ version by onnxruntime's `quantize_static`, calibrated on real frames."""
from __future__ import annotations

import copy
import io

import numpy as np
import onnx
import onnx.numpy_helper
import torch

from .model import Autoencoder


def metadata(model: Autoencoder, height: int, width: int) -> dict:
    """The contract's metadata_props."""
    arch = model.arch
    return {
        "mroi.history": str(arch.history),
        "mroi.channels": str(arch.channels),
        "mroi.color": arch.color,
        "mroi.width": str(width),
        "mroi.height": str(height),
        "mroi.target": "newest" if arch.reconstruct else "next",
        "mroi.output": "prediction_scale" if arch.scale else "prediction",
    }


def set_metadata(proto: onnx.ModelProto, props: dict) -> None:
    """Replaces the model's metadata_props with `props`."""
    del proto.metadata_props[:]
    for key, value in props.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value


def to_onnx(model: Autoencoder, height: int, width: int) -> bytes:
    """The model at `height x width` as ONNX bytes."""
    fixed = copy.deepcopy(model).eval()
    fixed.set_size(height, width)
    if hasattr(fixed, "bake"):
        fixed.bake()
    arch = model.arch
    dummy = torch.zeros(1, arch.history * arch.channels, height, width)
    buffer = io.BytesIO()
    torch.onnx.export(
        fixed,
        (dummy,),
        buffer,
        input_names=["frames"],
        output_names=["prediction"],
        opset_version=17,
        dynamo=False,
        do_constant_folding=True,
    )
    proto = onnx.load_from_string(buffer.getvalue())
    trim_zero_taps(proto)
    set_metadata(proto, metadata(model, height, width))
    onnx.checker.check_model(proto)
    return proto.SerializeToString()


def trim_zero_taps(proto: onnx.ModelProto) -> None:
    """Cuts from every convolution's kernel the outer rows and columns whose weights are
    all zero (the blind-spot family's masked taps) as far as its padding on that side
    reaches, and that padding with them: the same output, read with fewer taps (a
    one-sided pad where the kernel was symmetric)."""
    weights = {t.name: t for t in proto.graph.initializer}
    for node in proto.graph.node:
        if node.op_type != "Conv" or node.input[1] not in weights:
            continue
        tensor = weights[node.input[1]]
        kernel = onnx.numpy_helper.to_array(tensor)
        attrs = {a.name: a for a in node.attribute}
        if "pads" not in attrs:
            continue
        top, left, bottom, right = attrs["pads"].ints
        zero_rows = ~kernel.any(axis=(0, 1, 3))
        zero_cols = ~kernel.any(axis=(0, 1, 2))

        def run(flags):  # leading zeros
            count = 0
            while count < len(flags) - 1 and flags[count]:
                count += 1
            return count

        cut_top, cut_bottom = min(run(zero_rows), top), min(run(zero_rows[::-1]), bottom)
        cut_left, cut_right = min(run(zero_cols), left), min(run(zero_cols[::-1]), right)
        if cut_top + cut_bottom + cut_left + cut_right == 0:
            continue
        kh, kw = kernel.shape[2:]
        kernel = kernel[:, :, cut_top : kh - cut_bottom, cut_left : kw - cut_right]
        tensor.CopyFrom(onnx.numpy_helper.from_array(np.ascontiguousarray(kernel), tensor.name))
        del attrs["pads"].ints[:]
        attrs["pads"].ints.extend([top - cut_top, left - cut_left, bottom - cut_bottom, right - cut_right])
        if "kernel_shape" in attrs:
            del attrs["kernel_shape"].ints[:]
            attrs["kernel_shape"].ints.extend(kernel.shape[2:])


def write_onnx(model: Autoencoder, path: str, height: int, width: int) -> None:
    """Writes the f32 model file."""
    with open(path, "wb") as f:
        f.write(to_onnx(model, height, width))


class _Calibration:
    """onnxruntime's CalibrationDataReader over input stacks."""

    def __init__(self, stacks):
        self.items = iter([{"frames": s[None].astype(np.float32)} for s in stacks])

    def get_next(self):
        return next(self.items, None)


def write_int8(f32_path: str, path: str, stacks) -> None:
    """Writes the QDQ int8 version of the f32 file at `f32_path`: int8 weights,
    uint8 activations per tensor, weights per output channel, scales from `stacks`
    (`[n*C, H, W]` float inputs)."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    quantize_static(
        f32_path,
        path,
        _Calibration(stacks),
        quant_format=QuantFormat.QDQ,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        per_channel=True,
        calibrate_method=CalibrationMethod.MinMax,
    )
    source = onnx.load(f32_path)
    proto = onnx.load(path)
    set_metadata(proto, {p.key: p.value for p in source.metadata_props})
    onnx.save(proto, path)
