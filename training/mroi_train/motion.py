"""The library's camera-motion compensation (`src/motion.rs`), in numpy, so that a model
is trained on the frames it sees at run time: with `MROI_MOTION_ON` (the autoencoder's
default) every history frame has been moved into the newest frame's coordinates, and
the strip that entered the view was filled from the frame that arrived then.

The estimate is the library's: block matching of consecutive frames on 16x16 and 4x4
block means and on every second row of the frame, the same radii, overlap rule, ties
to the vector nearest (0, 0) and the same margin against standing still. It is checked
against the library in `training/tests` (`mroi motion`)."""
import numpy as np

LEVEL_FACTOR = 4
COARSE_RADIUS = 12
REFINE_RADIUS = 3
FINE_ROW_STEP = 2
MIN_OVERLAP = 0.5
STILL_MARGIN = 0.04


def block_means(plane: np.ndarray) -> np.ndarray:
    """Rounded means of the 4x4 blocks of `plane` (leftover rows and columns dropped)."""
    f = LEVEL_FACTOR
    h, w = plane.shape[0] // f, plane.shape[1] // f
    blocks = plane[: h * f, : w * f].astype(np.uint32).reshape(h, f, w, f).sum(axis=(1, 3))
    return ((blocks + f * f // 2) // (f * f)).astype(np.uint8)


def cost(current: np.ndarray, previous: np.ndarray, u: int, v: int, row_step: int):
    """Mean absolute difference of `current(x, y)` and `previous(x - u, y - v)` over the
    overlap, every `row_step`-th row; None below the minimum overlap."""
    h, w = current.shape
    x0, x1 = max(u, 0), min(w + u, w)
    y0, y1 = max(v, 0), min(h + v, h)
    if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) < MIN_OVERLAP * w * h:
        return None
    a = current[y0:y1:row_step, x0:x1].astype(np.int16)
    b = previous[y0 - v : y1 - v : row_step, x0 - u : x1 - u].astype(np.int16)
    return float(np.abs(a - b).sum()) / a.size


def search(current, previous, center, radius, row_step):
    """The vector of least cost within `radius` of `center` and its cost (ties: nearest
    (0, 0)); None when no candidate overlaps enough."""
    best = None
    for v in range(center[1] - radius[1], center[1] + radius[1] + 1):
        for u in range(center[0] - radius[0], center[0] + radius[0] + 1):
            c = cost(current, previous, u, v, row_step)
            if c is None:
                continue
            key = (c, abs(u) + abs(v))
            if best is None or key < best[0]:
                best = (key, (u, v))
    return None if best is None else (best[1], best[0][0])


def estimate(previous: np.ndarray, current: np.ndarray):
    """The translation `(dx, dy)` with `current(x, y) ~ previous(x - dx, y - dy)`, as
    `MotionEstimator::estimate` gives it for two consecutive analysis planes."""
    fine, previous_fine = block_means(current), block_means(previous)
    coarse, previous_coarse = block_means(fine), block_means(previous_fine)
    if coarse.shape[0] < 4 or coarse.shape[1] < 4:
        return (0, 0)
    radius = (min(COARSE_RADIUS, coarse.shape[1] // 4), min(COARSE_RADIUS, coarse.shape[0] // 4))
    f = LEVEL_FACTOR
    found = search(coarse, previous_coarse, (0, 0), radius, 1)
    if found is None:
        return (0, 0)
    (u, v), _ = found
    found = search(fine, previous_fine, (u * f, v * f), (REFINE_RADIUS, REFINE_RADIUS), 1)
    if found is None:
        return (0, 0)
    (u, v), _ = found
    found = search(current, previous, (u * f, v * f), (REFINE_RADIUS, REFINE_RADIUS), FINE_ROW_STEP)
    if found is None:
        return (0, 0)
    vector, moved = found
    still = cost(current, previous, 0, 0, FINE_ROW_STEP)
    return vector if still is not None and moved < still * (1.0 - STILL_MARGIN) else (0, 0)


def shift(plane: np.ndarray, d, fill: np.ndarray) -> np.ndarray:
    """`plane` moved by `d = (dx, dy)`: out(x, y) = plane(x - dx, y - dy), and `fill`
    where that lies outside the plane (the library's `shift_plane`). Works on the last
    two axes."""
    dx, dy = d
    h, w = plane.shape[-2:]
    out = fill.copy()
    if abs(dx) >= w or abs(dy) >= h:
        return out
    ys, yd = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
    xs, xd = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
    out[..., yd, xd] = plane[..., ys, xs]
    return out


def compensated(frames, shifts):
    """A window of consecutive frames as the detector's history holds them when the
    last one has arrived: `shifts[i]` is the estimate of frame i against frame i - 1
    (`shifts[0]` unused); every older frame moved by each later shift in turn, the
    entering strip filled from the frame that arrived."""
    held = [frames[0]]
    for frame, d in zip(frames[1:], shifts[1:]):
        held = [shift(old, d, frame) for old in held]
        held.append(frame)
    return held


def sequence_shifts(frames, plane=lambda f: f):
    """The estimate of every frame against the one before it ((0, 0) for the first);
    `plane` picks the plane the library estimates on (luma, or green of RGB)."""
    shifts = [(0, 0)]
    for before, after in zip(frames, frames[1:]):
        shifts.append(estimate(plane(before), plane(after)))
    return shifts
