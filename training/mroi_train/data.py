"""Training frames at the library's analysis scale.

Frames are turned into what the library's ingest gives its detectors: BT.601 luma with
the library's integer weights (77, 150, 29), or for an RGB model the red, green and blue
planes (`3 x H x W`), then the rounded mean of each d x d block.
A sequence is a list of consecutive frames of one video; a training sample is n + 1
consecutive frames (n inputs, the frame after them as the target) with a mask of the
annotated boxes at the same scale.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from . import motion

try:  # opencv reads JPEG and PNG; imported lazily so tests on arrays need none
    import cv2
except ImportError:  # pragma: no cover
    cv2 = None


def luma_bt601(rgb: np.ndarray) -> np.ndarray:
    """The library's luma of an `H x W x 3` RGB uint8 image: (77 R + 150 G + 29 B + 128) >> 8."""
    rgb = rgb.astype(np.uint32)
    return ((77 * rgb[..., 0] + 150 * rgb[..., 1] + 29 * rgb[..., 2] + 128) >> 8).astype(np.uint8)


def downscale(planes: np.ndarray, factor: int) -> np.ndarray:
    """The rounded mean of each `factor x factor` block of the last two axes (edge
    rows/columns that do not fill a block are dropped, as in the library's ingest)."""
    if factor == 1:
        return planes
    h, w = planes.shape[-2] // factor, planes.shape[-1] // factor
    lead = planes.shape[:-2]
    blocks = planes[..., : h * factor, : w * factor].astype(np.uint32).reshape(*lead, h, factor, w, factor)
    area = factor * factor
    return ((blocks.sum(axis=(-3, -1)) + area // 2) // area).astype(np.uint8)


def auto_factor(width: int) -> int:
    """The library's automatic downscale: the largest factor keeping >= 960 columns."""
    return max(1, min(width // 960, 8))


def read_image(path: str, color: str = "luma") -> np.ndarray:
    """An image file (JPEG, PNG) as the library's ingest sees it from RGB: its luma
    `H x W` (`color = "luma"`), or its red, green and blue planes `3 x H x W` ("rgb")."""
    if cv2 is None:
        raise RuntimeError("reading images needs opencv-python-headless")
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"cannot read image {path}")
    if color == "rgb":
        return np.ascontiguousarray(bgr[..., ::-1].transpose(2, 0, 1))
    return luma_bt601(bgr[..., ::-1])


@dataclass
class Sequence:
    """Consecutive analysis frames of one video, with box masks (1 inside a box)."""

    name: str
    frames: list = field(default_factory=list)  # uint8 H x W (luma) or 3 x H x W (RGB)
    masks: list = field(default_factory=list)  # uint8 H x W (0 where no boxes are known)
    ids: list = field(default_factory=list)  # image ids (COCO) or indices

    def windows(self, length: int):
        """Start indices of every run of `length` consecutive frames."""
        return list(range(0, len(self.frames) - length + 1))


def box_mask(shape, boxes, factor: int, grow: int = 2) -> np.ndarray:
    """1 inside each `[x, y, w, h]` box (input pixels), scaled by 1/factor, grown by
    `grow` analysis pixels (object edges, wakes)."""
    mask = np.zeros(shape, dtype=np.uint8)
    for x, y, w, h in boxes:
        x0 = max(0, int(np.floor(x / factor)) - grow)
        y0 = max(0, int(np.floor(y / factor)) - grow)
        x1 = min(shape[1], int(np.ceil((x + w) / factor)) + grow)
        y1 = min(shape[0], int(np.ceil((y + h) / factor)) + grow)
        mask[y0:y1, x0:x1] = 1
    return mask


def load_coco(root: str, factor: int | None = None, keep=None, color: str = "luma") -> list[Sequence]:
    """Sequences of a SeaDronesSee-format folder (`annotations.json` + `images/`): one
    per `source.video`, ordered by `source.frame_no`; images without a video are
    single-frame sequences. `keep(image)` filters images."""
    with open(os.path.join(root, "annotations.json")) as f:
        coco = json.load(f)
    boxes: dict[int, list] = {}
    for a in coco["annotations"]:
        if a.get("category_id", 1) != 0:
            boxes.setdefault(a["image_id"], []).append(a["bbox"])
    groups: dict[str, list] = {}
    for image in coco["images"]:
        if keep is not None and not keep(image):
            continue
        source = image.get("source") or {}
        video = source.get("video") or f"image-{image['id']}"
        groups.setdefault(video, []).append(image)
    sequences = []
    for video, images in sorted(groups.items()):
        images.sort(key=lambda im: ((im.get("source") or {}).get("frame_no", 0), im["id"]))
        seq = Sequence(video)
        for image in images:
            planes = read_image(os.path.join(root, "images", image["file_name"]), color)
            d = factor or auto_factor(planes.shape[-1])
            frame = downscale(planes, d)
            seq.frames.append(frame)
            seq.masks.append(box_mask(frame.shape[-2:], boxes.get(image["id"], []), d))
            seq.ids.append(image["id"])
        sequences.append(seq)
    return sequences


def unlabelled_sequence(name: str, frames, factor: int | None = None) -> Sequence:
    """A sequence of full-resolution frames (luma or RGB planes) without boxes, at the
    analysis scale."""
    seq = Sequence(name)
    for i, planes in enumerate(frames):
        frame = downscale(planes, factor or auto_factor(planes.shape[-1]))
        seq.frames.append(frame)
        seq.masks.append(np.zeros(frame.shape[-2:], np.uint8))
        seq.ids.append(i)
    return seq


def load_image_folder(root: str, factor: int | None = None, color: str = "luma") -> list[Sequence]:
    """One sequence of the folder's images in file-name order (no boxes)."""
    names = sorted(n for n in os.listdir(root) if n.lower().endswith((".jpg", ".jpeg", ".png")))
    frames = (read_image(os.path.join(root, name), color) for name in names)
    return [unlabelled_sequence(os.path.basename(os.path.normpath(root)), frames, factor)]


def read_y4m(path: str):
    """The planes of a Y4M file (4:2:0, 4:4:4 or mono, 8-bit), one `(Y, U, V)` tuple per
    frame (`H x W` luma; chroma at its own size, `None` for mono)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"\n")
    header = data[:end].split(b" ")
    if header[0] != b"YUV4MPEG2":
        raise ValueError(f"{path}: not a YUV4MPEG2 file")
    width = height = None
    chroma = b"420"
    for token in header[1:]:
        if token.startswith(b"W"):
            width = int(token[1:])
        elif token.startswith(b"H"):
            height = int(token[1:])
        elif token.startswith(b"C"):
            chroma = token[1:]
    if not width or not height:
        raise ValueError(f"{path}: header lacks W or H")
    if chroma.startswith(b"420"):
        chroma_shape = ((height + 1) // 2, (width + 1) // 2)
    elif chroma.startswith(b"mono"):
        chroma_shape = (0, 0)
    elif chroma.startswith(b"444"):
        chroma_shape = (height, width)
    else:
        raise ValueError(f"{path}: chroma {chroma.decode()} not supported")
    luma_len, chroma_len = width * height, chroma_shape[0] * chroma_shape[1]
    frame_len = luma_len + 2 * chroma_len
    frames = []
    pos = end + 1
    while pos < len(data):
        line_end = data.index(b"\n", pos)
        if not data[pos:line_end].startswith(b"FRAME"):
            raise ValueError(f"{path}: expected FRAME at byte {pos}")
        start = line_end + 1
        if start + frame_len > len(data):
            raise ValueError(f"{path}: truncated frame {len(frames)}")
        y = np.frombuffer(data, np.uint8, luma_len, start).reshape(height, width)
        u = v = None
        if chroma_len:
            u = np.frombuffer(data, np.uint8, chroma_len, start + luma_len).reshape(chroma_shape)
            v = np.frombuffer(data, np.uint8, chroma_len, start + luma_len + chroma_len).reshape(chroma_shape)
        frames.append((y, u, v))
        pos = start + frame_len
    return frames


def yuv_to_rgb(y: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The library's BT.601 full-range (JFIF) RGB of luma and chroma samples (8.8 fixed
    point, clamped: `ingest::yuv_to_rgb`), as `3 x ...` planes."""
    y = y.astype(np.int32) * 256 + 128
    u = u.astype(np.int32) - 128
    v = v.astype(np.int32) - 128
    planes = [y + 359 * v, y - 88 * u - 183 * v, y + 454 * u]
    return np.stack([np.clip(p >> 8, 0, 255) for p in planes]).astype(np.uint8)


def analysis_frame_of_yuv(planes, factor: int, color: str) -> np.ndarray:
    """What the library's ingest gives its detectors from an I420 frame: the luma's block
    means, and for `color = "rgb"` the RGB of those means with the chroma sample nearest
    each block's centre (a 4:4:4 frame's sample at the centre itself; mono: grey)."""
    y, u, v = planes
    luma = downscale(y, factor)
    if color == "luma":
        return luma
    if u is None:
        return np.stack([luma, luma, luma])
    sub_y = 2 if u.shape[0] < y.shape[0] else 1
    sub_x = 2 if u.shape[1] < y.shape[1] else 1
    rows = np.minimum((np.arange(luma.shape[0]) * factor + factor // 2) // sub_y, u.shape[0] - 1)
    cols = np.minimum((np.arange(luma.shape[1]) * factor + factor // 2) // sub_x, u.shape[1] - 1)
    return yuv_to_rgb(luma, u[np.ix_(rows, cols)], v[np.ix_(rows, cols)])


def load_y4m(path: str, factor: int | None = None, color: str = "luma") -> list[Sequence]:
    """One sequence of a Y4M clip's frames (no boxes)."""
    frames = read_y4m(path)
    d = factor or (auto_factor(frames[0][0].shape[-1]) if frames else 1)
    return [unlabelled_sequence(os.path.basename(path), (analysis_frame_of_yuv(p, d, color) for p in frames), 1)]


def load_clip(root: str, factor: int | None = None, color: str = "luma") -> list[Sequence]:
    """A labelled clip folder (`mroi synth`, `mroi composite`: `clip.y4m` and
    `truth.jsonl`), luma or RGB, with its boxes as masks."""
    frames = read_y4m(os.path.join(root, "clip.y4m"))
    boxes: dict[int, list] = {}
    with open(os.path.join(root, "truth.jsonl")) as f:
        for line in f:
            if line.strip():
                entry = json.loads(line)
                boxes[entry["frame"]] = [[b["x"], b["y"], b["w"], b["h"]] for b in entry["boxes"]
                                         if b.get("category", 1) != 0]
    seq = Sequence(os.path.basename(os.path.normpath(root)))
    for i, planes in enumerate(frames):
        d = factor or auto_factor(planes[0].shape[-1])
        frame = analysis_frame_of_yuv(planes, d, color)
        seq.frames.append(frame)
        seq.masks.append(box_mask(frame.shape[-2:], boxes.get(i, []), d))
        seq.ids.append(i)
    return [seq]


def load(path: str, factor: int | None = None, keep=None, color: str = "luma") -> list[Sequence]:
    """A COCO folder, a labelled clip folder, an image folder or a Y4M file, as luma or
    RGB."""
    if os.path.isdir(path) and os.path.exists(os.path.join(path, "annotations.json")):
        return load_coco(path, factor, keep, color)
    if os.path.isdir(path) and os.path.exists(os.path.join(path, "clip.y4m")):
        return load_clip(path, factor, color)
    if os.path.isdir(path):
        return load_image_folder(path, factor, color)
    if path.endswith(".y4m"):
        return load_y4m(path, factor, color)
    raise ValueError(f"{path}: not a COCO folder, an image folder or a .y4m file")


def photometric(stack: np.ndarray, rng) -> np.ndarray:
    """The same random change of light for every frame of a sample: gain, offset and
    gamma (other water, sky and sun), and with probability 1/4 a 3x3 box blur (focus,
    haze, compression); values stay in [0, 1]."""
    gain = rng.uniform(0.6, 1.4)
    offset = rng.uniform(-0.15, 0.15)
    gamma = np.exp(rng.uniform(-0.4, 0.4))
    out = np.clip(stack, 0.0, 1.0) ** gamma * gain + offset
    if rng.random() < 0.25:
        padded = np.pad(out, ((0, 0), (1, 1), (1, 1)), mode="edge")
        h, w = out.shape[1:]
        out = sum(padded[:, dy : dy + h, dx : dx + w] for dy in range(3) for dx in range(3)) / 9.0
    # Back on the 8-bit grid the library's frames are on.
    return (np.round(np.clip(out, 0.0, 1.0) * 255.0) / 255.0).astype(np.float32)


class Samples:
    """Random training samples: n + 1 consecutive frames cropped to `crop` (h, w),
    flipped left-right at random; inputs as float [0, 1] `(n*C, h, w)` (each frame's C
    channels adjacent, as the library packs them), the target `(C, h, w)` and the box
    mask `(1, h, w)`."""

    def __init__(self, sequences, history: int, crop, seed: int = 0, reconstruct: bool = False,
                 augment: bool = False, odd_crops: bool = False, motion: bool = False):
        self.history = history
        self.odd_crops = odd_crops
        # With `motion`, every window is the history as the library holds it with its
        # camera-motion compensation on: moved into the newest frame's coordinates.
        self.shifts = {id(s): motion_shifts(s) for s in sequences} if motion else None
        self.augment = augment
        self.reconstruct = reconstruct
        length = history if reconstruct else history + 1
        self.windows = [(s, i) for s in sequences for i in s.windows(length)]
        if not self.windows:
            raise ValueError(f"no run of {length} consecutive frames in the data")
        # A batch stacks crops of one size: a sequence smaller than the crop would give a
        # smaller one and fail deep inside the first batch that drew it.
        for s in sequences:
            if s.frames and (s.frames[0].shape[-2] < crop[0] or s.frames[0].shape[-1] < crop[1]):
                fh, fw = s.frames[0].shape[-2:]
                raise ValueError(f"sequence {s.name} is {fw}x{fh} analysis pixels, smaller than the "
                                 f"{crop[1]}x{crop[0]} crop: use a smaller --crop or leave it out")
        self.crop = crop
        self.rng = np.random.default_rng(seed)

    def sample(self, crop=None):
        seq, start = self.windows[self.rng.integers(len(self.windows))]
        n = self.history
        length = n + (0 if self.reconstruct else 1)
        # Time augmentation: a third of the samples take every second frame (twice the
        # motion between frames) where the sequence is long enough.
        stride = 1
        if self.augment and self.rng.random() < 1 / 3 and start + 2 * (length - 1) < len(seq.frames):
            stride = 2
        frames = seq.frames[start : start + stride * (length - 1) + 1 : stride]
        if self.shifts is not None:
            shifts = self.shifts[id(seq)]
            # A strided window's shifts: the sum of the skipped frames'.
            steps = [(0, 0)] + [
                tuple(np.sum(shifts[start + stride * (i - 1) + 1 : start + stride * i + 1], axis=0).astype(int))
                for i in range(1, len(frames))
            ]
            frames = motion.compensated(frames, steps)
        channels = 1 if frames[0].ndim == 2 else frames[0].shape[0]
        stack = np.concatenate([f.reshape(channels, *f.shape[-2:]) for f in frames])
        mask = seq.masks[start + stride * (n - (1 if self.reconstruct else 0))]
        h, w = crop or self.crop
        fh, fw = stack.shape[1:]
        # Scale augmentation: a third of the samples see the scene at half the scale
        # (a crop twice the size, 2x2 block means), as from twice the altitude.
        zoom = 2 if self.augment and self.rng.random() < 1 / 3 and fh >= 2 * h and fw >= 2 * w else 1
        h, w = min(h * zoom, fh), min(w * zoom, fw)
        y = self.rng.integers(fh - h + 1)
        x = self.rng.integers(fw - w + 1)
        stack = stack[:, y : y + h, x : x + w]
        mask = mask[y : y + h, x : x + w]
        if self.rng.random() < 0.5:
            stack, mask = stack[:, :, ::-1], mask[:, ::-1]
        stack = stack.astype(np.float32) / 255.0
        if zoom == 2:
            stack = stack.reshape(stack.shape[0], h // 2, 2, w // 2, 2).mean(axis=(2, 4))
            mask = mask.reshape(h // 2, 2, w // 2, 2).max(axis=(1, 3))
        if self.augment:
            stack = photometric(stack, self.rng)
        c = channels
        inputs = stack[: n * c]
        target = stack[(n - 1) * c : n * c] if self.reconstruct else stack[n * c : (n + 1) * c]
        return inputs, target, mask[None].astype(np.float32)

    def batch_crop(self):
        """The crop of the next batch: `crop`, or with `odd_crops` for half of the
        batches a height and width drawn from 3/4 of it to all of it. A frame whose size
        is no multiple of 64 has odd sizes somewhere down the encoder, where a stride-2
        convolution reads the zero padding past the right or bottom edge; crops of 256
        never do, and a model trained on them alone mispredicts a band along the right
        and bottom edges of such frames (960x540: the bottom 30 rows)."""
        h, w = self.crop
        if self.odd_crops and self.rng.random() < 0.5:
            h = int(self.rng.integers(3 * h // 4, h + 1))
            w = int(self.rng.integers(3 * w // 4, w + 1))
        return h, w

    def batch(self, size: int):
        crop = self.batch_crop()
        items = [self.sample(crop) for _ in range(size)]
        return tuple(np.ascontiguousarray(np.stack(parts)) for parts in zip(*items))


def motion_shifts(seq: Sequence):
    """The library's motion estimate of each of `seq`'s frames against the one before,
    on the plane it estimates on (luma, or the green plane of RGB)."""
    return motion.sequence_shifts(seq.frames, lambda f: f if f.ndim == 2 else f[1])


def horizon_mask(height: int, width: int, pitch_deg: float, altitude_m: float, focal_px: float) -> np.ndarray:
    """1 below the horizon (sea), 0 above, for a camera without roll pitched
    `pitch_deg` below the horizontal (90 = nadir) at `altitude_m`, focal length
    `focal_px` in the frame's pixels: the horizon lies `dip` below the horizontal,
    dip = acos(R / (R + h)), at row cy - f tan(pitch - dip)."""
    earth = 6_371_000.0
    dip = np.arccos(earth / (earth + max(altitude_m, 0.0)))
    angle = np.radians(pitch_deg) - dip
    mask = np.ones((height, width), dtype=np.uint8)
    if angle >= np.pi / 2:
        return mask
    row = (height - 1) / 2.0 - focal_px * np.tan(angle)
    rows = np.arange(height)[:, None]
    return np.broadcast_to(rows > row, (height, width)).astype(np.uint8)
