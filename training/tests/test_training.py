"""The trainer's tests: training beats the constant baseline on synthetic sea, the
exported file loads in the library and matches PyTorch, the masks and the adversarial
loss do what they claim, and the readers read what they should."""
import os
import subprocess
import sys

import numpy as np
import onnx
import onnx.numpy_helper
import pytest
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mroi_train import data, motion  # noqa: E402
from mroi_train.cli import MROI  # noqa: E402
from mroi_train.export import to_onnx, write_int8, write_onnx  # noqa: E402
from mroi_train.losses import SCALE_FLOOR, baselines, objective, scaled_error  # noqa: E402
from mroi_train.model import Arch, Autoencoder, BlindSpot  # noqa: E402

torch.set_num_threads(1)


def synthetic_sequence(frames=24, h=64, w=64, seed=0):
    """Drifting sinusoidal waves (a learnable motion) with a bright square swimmer."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    seq = data.Sequence("synthetic")
    for t in range(frames):
        sea = 110 + 25 * np.sin(0.35 * x + 0.6 * t) * np.cos(0.2 * y - 0.3 * t)
        frame = np.clip(sea + rng.normal(0, 1.0, (h, w)), 0, 255).astype(np.uint8)
        mask = np.zeros((h, w), np.uint8)
        sx, sy = 8 + t % 40, 20
        frame[sy : sy + 5, sx : sx + 5] = 240
        mask[sy : sy + 5, sx : sx + 5] = 1
        seq.frames.append(frame)
        seq.masks.append(mask)
        seq.ids.append(t)
    return seq


def small_arch():
    return Arch(history=4, encoder=[8, 8, 4])


def test_training_beats_the_constant_baseline():
    torch.manual_seed(0)
    samples = data.Samples([synthetic_sequence()], 4, (64, 64), seed=1)
    model = Autoencoder(small_arch())
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    held_out = [torch.from_numpy(a) for a in data.Samples([synthetic_sequence(seed=5)], 4, (64, 64), seed=9).batch(8)]
    with torch.no_grad():
        before = float(objective(model(held_out[0]), held_out[1], held_out[2], kind="naive"))
    for _ in range(300):
        inputs, target, boxes = (torch.from_numpy(a) for a in samples.batch(4))
        loss = objective(model(inputs), target, boxes, kind="naive")
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        after = float(objective(model(held_out[0]), held_out[1], held_out[2], kind="naive"))
    copy, constant = baselines(*held_out, history=4)
    print(f"held-out L1 {before:.4f} -> {after:.4f}; copy-last {copy:.4f}; constant 0.5 {constant:.4f}")
    assert after < before
    assert after < 0.6 * constant, "no better than predicting a constant: the model learned nothing"


def test_box_mask_and_naive_loss_ignore_the_boxes():
    mask = data.box_mask((10, 10), [[4, 4, 4, 4]], factor=2, grow=0)
    assert mask.sum() == 4 and mask[2:4, 2:4].all()
    target = torch.zeros(1, 1, 10, 10)
    prediction = torch.zeros(1, 1, 10, 10)
    boxes = torch.from_numpy(mask[None, None].astype(np.float32))
    prediction[boxes > 0] = 1.0  # wrong only inside the box
    assert float(objective(prediction, target, boxes, kind="naive")) == 0.0
    assert float(objective(prediction, target, boxes, kind="l1")) == pytest.approx(0.04)


def test_adversarial_loss_rewards_error_in_boxes_and_is_bounded():
    target = torch.zeros(1, 1, 8, 8)
    boxes = torch.zeros(1, 1, 8, 8)
    boxes[..., 2:4, 2:4] = 1
    exact = torch.zeros(1, 1, 8, 8)
    wrong_inside = exact.clone()
    wrong_inside[boxes > 0] = 0.5
    loss = lambda p: float(objective(p, target, boxes, kind="adversarial", margin=0.1))  # noqa: E731
    assert loss(exact) == pytest.approx(0.1)  # missing the margin costs it
    assert loss(wrong_inside) == 0.0  # error inside boxes beyond the margin is free
    huge = exact.clone()
    huge[boxes > 0] = 1e6
    assert loss(huge) == 0.0  # bounded below: no reward for diverging
    wrong_outside = exact.clone()
    wrong_outside[0, 0, 7, 7] = 0.6
    assert loss(wrong_outside) > loss(exact)


def test_horizon_mask_keeps_the_sea():
    mask = data.horizon_mask(100, 10, pitch_deg=0.0, altitude_m=0.0, focal_px=100.0)
    assert mask[:50].sum() == 0 and mask[50:].all()  # level camera: the horizon mid-frame
    assert data.horizon_mask(100, 10, 90.0, 100.0, 100.0).all()  # nadir: all sea
    low = data.horizon_mask(100, 10, 10.0, 100.0, 100.0)
    assert low.sum() == 0 or low[0].sum() == 0  # looking down: the horizon moves up
    assert low.sum() > mask.sum()


def test_luma_and_downscale_match_the_library():
    rgb = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    assert data.luma_bt601(rgb).tolist() == [[77, 149], [29, 255]]
    assert data.downscale(np.array([[0, 1], [1, 1]], np.uint8), 2).tolist() == [[1]]  # (3 + 2) // 4


def test_y4m_reader(tmp_path):
    w, h = 6, 4
    frames = [np.full((h, w), v, np.uint8) for v in (10, 20)]
    raw = b"YUV4MPEG2 W6 H4 F25:1 C420jpeg\n"
    for f in frames:
        raw += b"FRAME\n" + f.tobytes() + bytes(2 * 3 * 2)
    path = tmp_path / "clip.y4m"
    path.write_bytes(raw)
    read = data.read_y4m(str(path))
    assert [y[0, 0] for y, _, _ in read] == [10, 20]
    path.write_bytes(raw[:-3])
    with pytest.raises(ValueError, match="truncated"):
        data.read_y4m(str(path))


def test_rgb_of_i420_is_what_the_library_ingest_gives():
    # The library's fixed point (`ingest::yuv_to_rgb`): Y 100, U 128, V 200 is
    # R = (100 * 256 + 128 + 359 * 72) >> 8 = 201, G = (25728 - 183 * 72) >> 8 = 49, B = 100;
    # Y 250, U = V = 255: G = (64128 - 88 * 127 - 183 * 127) >> 8 = 116;
    # clamped at both ends.
    rgb = data.yuv_to_rgb(np.array([100, 250, 5]), np.array([128, 255, 0]), np.array([200, 255, 0]))
    assert rgb.tolist() == [[201, 255, 0], [49, 116, 141], [100, 255, 0]]
    # The chroma sample nearest each block's centre: column (x * d + d // 2) // 2.
    w, h, d = 12, 6, 3
    y = np.full((h, w), 100, np.uint8)
    u = np.full((h // 2, w // 2), 128, np.uint8)
    v = (np.arange(w // 2, dtype=np.uint8)[None, :] * 10 + 128 + 20 * np.arange(h // 2, dtype=np.uint8)[:, None])
    frame = data.analysis_frame_of_yuv((y, u, v), d, "rgb")
    assert frame.shape == (3, 2, 4)
    want_v = [[128 + 20 * ((r * d + 1) // 2) + 10 * ((c * d + 1) // 2) for c in range(4)] for r in range(2)]
    assert frame[0].tolist() == data.yuv_to_rgb(np.full((2, 4), 100), np.full((2, 4), 128), np.array(want_v))[0].tolist()
    assert data.analysis_frame_of_yuv((y, u, v), d, "luma").tolist() == [[100] * 4] * 2
    assert data.analysis_frame_of_yuv((y, None, None), d, "rgb").tolist() == [[[100] * 4] * 2] * 3


def test_labelled_clip_folders_load_with_their_boxes_as_masks(tmp_path):
    w, h = 8, 4
    raw = b"YUV4MPEG2 W8 H4 F30:1 C420jpeg\n"
    for v in (10, 20):
        raw += b"FRAME\n" + bytes([v]) * (w * h) + bytes(2 * 4 * 2)
    (tmp_path / "clip.y4m").write_bytes(raw)
    (tmp_path / "truth.jsonl").write_text(
        '{"frame":0,"boxes":[{"x":4,"y":0,"w":2,"h":2,"category":1},{"x":0,"y":0,"w":1,"h":1,"category":0}]}\n'
        '{"frame":1,"boxes":[]}\n')
    [seq] = data.load(str(tmp_path))
    assert seq.name == tmp_path.name
    assert [f[0, 0] for f in seq.frames] == [10, 20]
    # The box grown by 2 pixels; the ignored one (category 0) left out.
    assert seq.masks[0][:, 2:8].all() and not seq.masks[0][:, :2].any()
    assert not seq.masks[1].any()


def test_augmented_samples_stay_on_the_8_bit_grid_and_keep_their_shapes():
    seq = synthetic_sequence(frames=24, h=96, w=96)
    samples = data.Samples([seq], 4, (32, 32), seed=3, augment=True)
    plain = data.Samples([seq], 4, (32, 32), seed=3)
    for _ in range(20):
        inputs, target, mask = samples.sample()
        assert inputs.shape == (4, 32, 32) and target.shape == (1, 32, 32) and mask.shape == (1, 32, 32)
        assert inputs.min() >= 0.0 and inputs.max() <= 1.0
        assert np.allclose(inputs * 255.0, np.round(inputs * 255.0), atol=1e-3)
    # The augmentation changes the light: the samples differ from the plain ones.
    a, _, _ = samples.sample()
    b, _, _ = plain.sample()
    assert not np.array_equal(a, b)


def test_a_sequence_smaller_than_the_crop_is_refused_by_name():
    # Batches stack crops of one size: a 40-pixel-wide sequence cannot give a 64-wide crop.
    wide = synthetic_sequence(frames=8, h=96, w=96)
    narrow = synthetic_sequence(frames=8, h=96, w=40)
    narrow.name = "narrow-one"
    with pytest.raises(ValueError, match="narrow-one is 40x96"):
        data.Samples([wide, narrow], 4, (64, 64), seed=1)
    assert data.Samples([wide, narrow], 4, (32, 32), seed=1).batch(4)[0].shape == (4, 4, 32, 32)


def test_odd_crops_vary_per_batch_and_the_model_keeps_their_size():
    # Half of the batches get sizes that are no multiple of 8, down to 3/4 of the crop,
    # every sample of a batch the same size, and the model's output matches each size
    # (its transposed convolutions follow the batch).
    seq = synthetic_sequence(frames=24, h=96, w=96)
    samples = data.Samples([seq], 4, (64, 64), seed=5, odd_crops=True)
    model = Autoencoder(small_arch())
    sizes = set()
    for _ in range(16):
        inputs, target, mask = samples.batch(2)
        h, w = inputs.shape[-2:]
        assert 48 <= h <= 64 and 48 <= w <= 64
        assert target.shape == (2, 1, h, w) and mask.shape == (2, 1, h, w)
        sizes.add((h, w))
        model.set_size(h, w)
        with torch.no_grad():
            assert model(torch.from_numpy(inputs)).shape[-2:] == (h, w)
    assert (64, 64) in sizes
    assert any(h % 8 or w % 8 for h, w in sizes)
    plain = data.Samples([seq], 4, (64, 64), seed=5)
    assert all(plain.batch(2)[0].shape[-2:] == (64, 64) for _ in range(8))


needs_mroi = pytest.mark.skipif(not os.path.exists(MROI), reason="build the workspace first (cargo build --release --workspace)")


def run_in_library(tmp_path, model_path, x):
    """The library's output for the float input `x` (`[n*C, H, W]`), by `mroi model-run`."""
    x.astype("<f4").tofile(tmp_path / "in.f32")
    result = subprocess.run([MROI, "model-run", "--model", str(model_path), "--input", str(tmp_path / "in.f32"),
                             "--output", str(tmp_path / "out.f32")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return np.fromfile(tmp_path / "out.f32", "<f4"), result.stdout


def exported_with_reference(tmp_path, arch, h, w, seed, name="model.onnx"):
    """`arch` with weights drawn from `seed`, written at `h x w`; a random input
    (`[n*C, H, W]`) and PyTorch's output for it."""
    torch.manual_seed(seed)
    model = Autoencoder(arch).eval()
    path = tmp_path / name
    write_onnx(model, str(path), h, w)
    x = torch.rand(1, arch.history * arch.channels, h, w)
    with torch.no_grad():
        model.set_size(h, w)
        reference = model(x)[0].numpy()
    return path, x[0].numpy(), reference


@needs_mroi
@pytest.mark.parametrize("size", [(64, 96), (54, 75)])
def test_export_loads_in_the_library_and_matches_pytorch(tmp_path, size):
    h, w = size
    path, x, reference = exported_with_reference(tmp_path, small_arch(), h, w, seed=3)
    ours, stdout = run_in_library(tmp_path, path, x)
    assert f"{w}x{h}" in stdout
    ours = ours.reshape(reference.shape)
    diff = float(np.abs(ours - reference).max())
    print(f"{w}x{h}: max |library - PyTorch| = {diff:.2e}")
    assert diff < 1e-4


@needs_mroi
def test_int8_export_loads_in_the_library(tmp_path):
    h, w = 64, 64
    model = Autoencoder(small_arch())
    f32 = tmp_path / "m.onnx"
    write_onnx(model, str(f32), h, w)
    stacks = [np.random.default_rng(i).random((4, h, w), dtype=np.float32) for i in range(4)]
    write_int8(str(f32), str(tmp_path / "m8.onnx"), stacks)
    with torch.no_grad():
        model.set_size(h, w)
        reference = model(torch.from_numpy(stacks[0][None]))[0].numpy()
    ours = run_in_library(tmp_path, tmp_path / "m8.onnx", stacks[0])[0].reshape(reference.shape)
    assert float(np.abs(ours - reference).max()) < 0.05  # int8 rounding, not a different model


def test_quantisation_aware_forward_computes_what_the_int8_file_computes(tmp_path):
    # The fake-quantised forward of qat.py, with ranges measured on the calibration
    # stacks, against onnxruntime running the QDQ file that quantize_static wrote from
    # the same stacks: within a step of the output grid where the f32 model is not.
    import onnxruntime as ort

    from mroi_train import qat

    h, w = 64, 96
    torch.manual_seed(5)
    model = Autoencoder(Arch(history=4, encoder=[8, 8, 4], scale=True))
    f32 = tmp_path / "m.onnx"
    write_onnx(model, str(f32), h, w)
    stacks = [np.random.default_rng(i).random((4, h, w), dtype=np.float32) for i in range(6)]
    write_int8(str(f32), str(tmp_path / "m8.onnx"), stacks)
    bounds = qat.ranges(model, stacks)
    proto = onnx.load(str(tmp_path / "m8.onnx"))
    constants = {t.name: onnx.numpy_helper.to_array(t) for t in proto.graph.initializer}
    # Every rounding of an activation on the file's grid, in graph order.
    grids = [(float(constants[n.input[1]]), int(constants[n.input[2]]))
             for n in proto.graph.node if n.op_type == "QuantizeLinear"]
    assert len(grids) == len(bounds)
    for (name, (low, high)), (scale, zero) in zip(bounds.items(), grids):
        assert abs((high - low) / 255.0 - scale) <= 1e-6 * scale, name
        assert round(-low / ((high - low) / 255.0)) == zero, name
    # Every layer's weights on the file's int8 grid.
    layers = list(model.down) + list(model.up)
    dequantised = [n for n in proto.graph.node if n.op_type == "DequantizeLinear"
                   and constants.get(n.input[0], np.zeros(0, np.uint8)).dtype == np.int8]
    assert len(dequantised) == len(layers)
    for k, (layer, node) in enumerate(zip(layers, dequantised)):
        axis = 0 if k < len(model.down) else 1
        shape = [1] * 4
        shape[axis] = -1
        expected = constants[node.input[0]] * constants[node.input[1]].reshape(shape)
        simulated = qat._weight(layer.weight, axis).detach().numpy()
        assert np.allclose(simulated, expected, rtol=1e-6, atol=1e-9), f"layer {k}"
    low, high = bounds["up2.act"]
    step = (high - low) / 255.0
    session = ort.InferenceSession(str(tmp_path / "m8.onnx"), providers=["CPUExecutionProvider"])
    model.set_size(h, w)
    for stack in stacks[:2]:
        x = torch.from_numpy(stack[None])
        int8 = session.run(None, {"frames": stack[None]})[0]
        with torch.no_grad():
            simulated = qat.forward(model, x, bounds).numpy()
            plain = model(x).numpy()
        simulated_error = float(np.abs(simulated - int8).mean())
        plain_error = float(np.abs(plain - int8).mean())
        print(f"mean |simulated - int8| {simulated_error / step:.3f} steps, |f32 - int8| {plain_error / step:.3f}")
        assert simulated_error < 0.1 * step
        assert simulated_error < 0.5 * plain_error


@needs_mroi
def assert_f32_and_int8_match(tmp_path, f32, stack, reference, label):
    """The library's output on `stack` from the f32 file `f32` and from its int8 version
    `m8.onnx` beside it: within 1e-4 and 0.05 of PyTorch's `reference`."""
    for path, tolerance in ((f32, 1e-4), (tmp_path / "m8.onnx", 0.05)):
        ours = run_in_library(tmp_path, path, stack)[0].reshape(reference.shape)
        diff = float(np.abs(ours - reference).max())
        print(f"{label} {path.name}: max |library - PyTorch| = {diff:.2e}")
        assert diff < tolerance


@pytest.mark.parametrize("skips", ["add", "concat"])
def test_skip_models_and_their_int8_versions_run_in_the_library(tmp_path, skips):
    # U-Net skips as PyTorch exports them, and as onnxruntime's quantize_static wraps
    # Add and Concat in QDQ pairs: both parse into the executor's family and agree.
    h, w = 54, 75
    torch.manual_seed(5)
    arch = small_arch()
    arch.skips = skips
    model = Autoencoder(arch).eval()
    f32 = tmp_path / "m.onnx"
    write_onnx(model, str(f32), h, w)
    import onnx

    ops = {n.op_type for n in onnx.load(str(f32)).graph.node}
    assert ("Add" if skips == "add" else "Concat") in ops
    stacks = [np.random.default_rng(i).random((4, h, w), dtype=np.float32) for i in range(4)]
    write_int8(str(f32), str(tmp_path / "m8.onnx"), stacks)
    with torch.no_grad():
        model.set_size(h, w)
        reference = model(torch.from_numpy(stacks[0][None]))[0].numpy()
    assert_f32_and_int8_match(tmp_path, f32, stacks[0], reference, skips)


@pytest.mark.parametrize("hole", [1, 2, 3])
def test_the_blind_spot_model_never_reads_the_square_around_a_cell(hole):
    # Change every frame of the history in one cell of 4x4 pixels: only the outputs
    # outside the square of 2 * hole - 1 cells around it may move, and all of those
    # that the four directions reach do (the model reads its surroundings).
    torch.manual_seed(hole)
    model = BlindSpot(Arch(history=4, blind_spot=hole, scale=True, reconstruct=True)).eval()
    x = torch.rand(1, 4, 64, 64)
    changed = x.clone()
    changed[:, :, 32:36, 32:36] = 1.0 - changed[:, :, 32:36, 32:36]
    with torch.no_grad():
        moved = (model(changed) - model(x)).abs().sum(dim=(0, 1)).reshape(16, 4, 16, 4).sum(dim=(1, 3)) > 0
    near = [8 + d for d in range(1 - hole, hole)]
    assert not moved[near[0] : near[-1] + 1, near[0] : near[-1] + 1].any()
    for cell in [(8 - hole, 8), (8 + hole, 8), (8, 8 - hole), (8, 8 + hole), (8 - hole - 4, 9)]:
        assert moved[cell], cell


@needs_mroi
def test_the_blind_spot_model_and_its_int8_version_run_in_the_library(tmp_path):
    # Its stride-4 cells, the shifted directional convolutions (symmetric kernels, the
    # masked taps zero), one layer read by four and the four joined by a Concat: all in
    # the executor's family; it reconstructs the newest input (`mroi.target = newest`).
    h, w = 64, 128
    torch.manual_seed(7)
    model = BlindSpot(Arch(history=4, blind_spot=2, scale=True, reconstruct=True)).eval()
    f32 = tmp_path / "m.onnx"
    write_onnx(model, str(f32), h, w)
    meta = {p.key: p.value for p in onnx.load(str(f32)).metadata_props}
    assert meta["mroi.target"] == "newest" and meta["mroi.output"] == "prediction_scale"
    stacks = [np.random.default_rng(i).random((4, h, w), dtype=np.float32) for i in range(4)]
    write_int8(str(f32), str(tmp_path / "m8.onnx"), stacks)
    with torch.no_grad():
        reference = model(torch.from_numpy(stacks[0][None]))[0].numpy()
    assert_f32_and_int8_match(tmp_path, f32, stacks[0], reference, "blind spot")
    # Re-targeted to another size as the library re-targets the built-in model (and
    # `mroi eval --model` a file), it computes what PyTorch computes at that size: the
    # stride-1 layers between the cells and the painting keep their sizes.
    h2, w2 = 128, 192
    moved = tmp_path / "m-moved.onnx"
    subprocess.run([MROI, "retarget-model", "--model", str(f32), "--out", str(moved), "--width", str(w2),
                    "--height", str(h2)], check=True, capture_output=True)
    x = np.random.default_rng(9).random((4, h2, w2), dtype=np.float32)
    with torch.no_grad():
        reference = model(torch.from_numpy(x[None]))[0].numpy()
    ours = run_in_library(tmp_path, moved, x)[0].reshape(reference.shape)
    assert float(np.abs(ours - reference).max()) < 1e-4


def test_rgb_samples_stack_each_frames_channels_as_the_library_packs_them():
    seq = synthetic_sequence(frames=6, h=16, w=16)
    # Colour frames: red = the luma, green and blue other functions of it.
    seq.frames = [np.stack([f, f // 2 + 60, 255 - f // 3]) for f in seq.frames]
    assert data.downscale(seq.frames[0], 2).shape == (3, 8, 8)
    assert (data.downscale(seq.frames[0], 2)[1] == data.downscale(seq.frames[0][1], 2)).all()
    samples = data.Samples([seq], 4, (16, 16), seed=1)
    inputs, target, mask = samples.sample()
    assert inputs.shape == (12, 16, 16) and target.shape == (3, 16, 16) and mask.shape == (1, 16, 16)
    # Channel c of frame k is plane 3k + c; the target is the frame after the inputs.
    assert np.allclose(inputs[4], inputs[3] / 2 + 60 / 255, atol=1 / 255)
    assert np.allclose(target[2], 1 - target[0] / 3, atol=1 / 255)
    # A one-channel box mask weighs every channel: the loss is the per-pixel mean.
    target = torch.zeros(1, 3, 4, 4)
    boxes = torch.zeros(1, 1, 4, 4)
    boxes[..., :2, :] = 1
    loss = objective(torch.full((1, 3, 4, 4), 0.1), target, boxes, kind="naive")
    assert float(loss) == pytest.approx(0.1)
    assert baselines(torch.full((1, 12, 4, 4), 0.3), target, boxes, 4, 3)[0] == pytest.approx(0.3)


@needs_mroi
def test_rgb_model_export_matches_pytorch_in_the_library(tmp_path):
    h, w = 40, 56
    arch = small_arch()
    arch.channels = 3
    path, x, reference = exported_with_reference(tmp_path, arch, h, w, seed=6, name="rgb.onnx")
    assert x.shape == (12, h, w) and reference.shape == (3, h, w)
    ours = run_in_library(tmp_path, path, x)[0].reshape(reference.shape)
    assert float(np.abs(ours - reference).max()) < 1e-4


def test_scale_objective_is_lowest_at_the_true_error_and_scales_the_error_map():
    target = torch.zeros(1, 1, 4, 4)
    losses = {}
    for scale in (0.02, 0.1 - SCALE_FLOOR, 0.3):
        output = torch.cat([torch.full((1, 1, 4, 4), 0.1), torch.full((1, 1, 4, 4), scale)], dim=1)
        losses[scale] = float(objective(output, target, kind="l1"))
    # Laplace likelihood: |e| / b + log b is smallest where b equals the error (0.1).
    assert losses[0.1 - SCALE_FLOOR] < losses[0.02] and losses[0.1 - SCALE_FLOOR] < losses[0.3]
    output = torch.cat([torch.full((1, 1, 4, 4), 0.3), torch.full((1, 1, 4, 4), 0.2 - SCALE_FLOOR)], dim=1)
    assert torch.allclose(scaled_error(output, target), torch.full((1, 1, 4, 4), 1.5))
    # The naive mask ignores the boxes for a scaled model too.
    boxes = torch.zeros(1, 1, 4, 4)
    boxes[..., :2, :2] = 1
    wrong_in_box = output.clone()
    wrong_in_box[:, :1, :2, :2] = 1.0
    assert float(objective(wrong_in_box, target, boxes, kind="naive")) == pytest.approx(float(objective(output, target, boxes, kind="naive")))


@needs_mroi
def test_scale_model_export_matches_pytorch_in_the_library(tmp_path):
    import onnx

    h, w = 40, 56
    arch = small_arch()
    arch.scale = True
    path, x, reference = exported_with_reference(tmp_path, arch, h, w, seed=4, name="scale.onnx")
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props["mroi.output"] == "prediction_scale"
    assert reference.shape == (2, h, w)
    ours = run_in_library(tmp_path, path, x)[0].reshape(reference.shape)
    assert float(np.abs(ours - reference).max()) < 1e-4


def test_onnx_metadata_follows_the_contract():
    import onnx

    arch = small_arch()
    arch.reconstruct = True
    proto = onnx.load_from_string(to_onnx(Autoencoder(arch), 32, 48))
    props = {p.key: p.value for p in proto.metadata_props}
    assert props == {"mroi.history": "4", "mroi.channels": "1", "mroi.color": "luma", "mroi.width": "48",
                     "mroi.height": "32", "mroi.target": "newest", "mroi.output": "prediction"}
    assert [i.name for i in proto.graph.input] == ["frames"]
    assert [o.name for o in proto.graph.output] == ["prediction"]


def textured(h, w, offset, seed):
    """Blocky value noise at two scales, moved by `offset`, plus fresh ripples."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    gx, gy = x - offset[0], y - offset[1]
    base = np.random.default_rng(99).integers(0, 120, (64, 64))
    fine = np.random.default_rng(98).integers(0, 60, (256, 256))
    frame = 40 + base[(gy // 16) % 64, (gx // 16) % 64] + fine[(gy // 4) % 256, (gx // 4) % 256]
    return np.clip(frame + rng.integers(0, 12, (h, w)), 0, 255).astype(np.uint8)


@needs_mroi
def test_the_motion_port_estimates_what_the_library_does(tmp_path):
    # A camera that pans, jumps, holds still over changing ripples and drifts back:
    # the trainer's estimate of every frame equals `mroi motion`'s (the library's).
    h, w = 136, 240
    path = [(0, 0), (3, -2), (3, -2), (40, 11), (40, 11), (39, 12), (10, 20), (9, 20)]
    frames = [textured(h, w, offset, seed) for seed, offset in enumerate(path)]
    clip = tmp_path / "clip.y4m"
    with open(clip, "wb") as out:
        out.write(f"YUV4MPEG2 W{w} H{h} F2:1 Ip A1:1 C420jpeg\n".encode())
        for frame in frames:
            out.write(b"FRAME\n" + frame.tobytes() + bytes([128]) * (2 * (h // 2) * (w // 2)))
    result = subprocess.run([MROI, "motion", "--input", str(clip)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    library = [tuple(int(v) for v in line.split()) for line in result.stdout.splitlines()]
    ours = motion.sequence_shifts(frames)
    assert ours == library
    # And it is the camera's motion, to a pixel (the ripples change between frames).
    moves = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(path, path[1:])]
    assert all(abs(o[0] - m[0]) <= 1 and abs(o[1] - m[1]) <= 1 for o, m in zip(ours[1:], moves)), (ours, moves)


def test_compensated_windows_hold_the_history_as_the_library_moves_it():
    # Frame i is the scene moved by i * (2, 1): after compensation every older frame
    # lines up with the newest where it has a past, and the strips that entered the
    # view hold the pixels of the frame that arrived then.
    h, w = 40, 60
    scene = np.random.default_rng(1).integers(0, 255, (h + 20, w + 20)).astype(np.uint8)
    frames = [scene[10 - i : 10 - i + h, 10 - 2 * i : 10 - 2 * i + w].copy() for i in range(4)]
    held = motion.compensated(frames, [(0, 0)] + [(2, 1)] * 3)
    newest = frames[-1]
    for age, frame in enumerate(reversed(held)):
        dx, dy = 2 * age, age
        assert np.array_equal(frame[dy:, dx:], newest[dy:, dx:]), age
    # Frame 0 moved by (2, 1) three times: its first column came from frame 1's first
    # two columns moved twice, i.e. from frame 1 then shifted.
    assert np.array_equal(held[0][:, :2], motion.shift(motion.shift(frames[1], (2, 1), frames[2]), (2, 1), frames[3])[:, :2])


def cpu_has_vnni():
    """Whether this CPU has AVX-512 VNNI or AVX-VNNI (/proc/cpuinfo flags)."""
    try:
        flags = next(line for line in open("/proc/cpuinfo") if line.startswith("flags")).split()
    except (OSError, StopIteration):
        return False
    return "avx512_vnni" in flags or "avx_vnni" in flags


@needs_mroi
def test_int8_kernels_agree_with_onnxruntime_on_the_shipped_int8_file(tmp_path):
    # The library's integer path (the default for this file) and onnxruntime on the
    # shipped int8 model, re-targeted to a small size, from frame-like input (values on
    # the 8-bit grid). Two onnxruntime references: the QDQ graph as written (no graph
    # optimisation: DequantizeLinear, a float Conv, QuantizeLinear), and onnxruntime's
    # own fused int8 kernels (QLinearConv). Measured: every value equal to the first on
    # an AVX2-only AMD EPYC, and to the second on a Xeon with AVX-512 VNNI; on the EPYC onnxruntime's fused kernels give only 74% of the values
    # equal (max 0.028; its u8 x s8 kernels without VNNI are not exact), so they are
    # compared only where the CPU has VNNI. The bound allows one step of the output grid
    # where a sum falls on a rounding boundary.
    import onnxruntime as ort

    h, w = 96, 160
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = tmp_path / "m8.onnx"
    subprocess.run([MROI, "retarget-model", "--model", os.path.join(root, "models", "default-int8.onnx"),
                    "--width", str(w), "--height", str(h), "--out", str(path)], check=True, capture_output=True)
    rng = np.random.default_rng(3)
    base = rng.integers(60, 200, (h, w))
    x = np.stack([np.clip(base + rng.integers(-20, 21, (h, w)), 0, 255) for _ in range(4)]).astype(np.float32) / 255
    ours = run_in_library(tmp_path, path, x)[0]

    def onnxruntime(level):
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.graph_optimization_level = level
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        return session.run(None, {"frames": x[None]})[0].ravel()

    references = [("the QDQ graph as written", onnxruntime(ort.GraphOptimizationLevel.ORT_DISABLE_ALL), True),
                  ("onnxruntime's int8 kernels", onnxruntime(ort.GraphOptimizationLevel.ORT_ENABLE_ALL), cpu_has_vnni())]
    for name, theirs, exact in references:
        diff = np.abs(ours - theirs)
        step = float(np.diff(np.unique(theirs)).min())
        print(f"int8: {100 * (diff == 0).mean():.3f}% of values equal to {name}, max |diff| {diff.max():.2e}")
        if exact:
            assert (diff == 0).mean() > 0.999, name
            assert diff.max() <= step * 1.001, name
