//! Camera-motion compensation: the global translation of the newest analysis frame
//! against the one before it, and the in-place shift that moves a detector's history
//! (frames, running sums, mixtures, error maps) into the newest frame's coordinates.
//!
//! A drone's camera pans, yaws and drifts: between frames 0.5 s apart the North Sea
//! video of SeaDronesSee moves by up to 140 analysis pixels (960x540), and every
//! detector that compares a pixel with its own past then sees the whole frame change
//! and ranks objects below the water. Over open water a translation is most of that
//! motion (the attitude's rotation at a distance), so one vector per frame is estimated
//! by coarse-to-fine block matching: the mean absolute difference over the frames'
//! overlap, searched exhaustively on 16x16 block means, refined on 4x4 block means and
//! on the analysis pixels, and kept only where it beats standing still by a margin.
//! Where the view moved, the strip that entered it has no past;
//! the history there is filled from the newest frame, so it reads as "unchanged" (no
//! alarm for new content) until the detector has seen it for a while, and the error
//! there counts for less ([`MotionEstimator::discount_unseen`]) until every frame the
//! detector compares has seen it.

use crate::config::MAX_THREADS;
use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};
use crate::threads::{at_level, share, Disjoint, Pool};

/// Factor between the pyramid's levels (block means of `LEVEL_FACTOR` x `LEVEL_FACTOR`).
const LEVEL_FACTOR: usize = 4;
/// Search radius on the coarsest level (16x16 block means), in its pixels: up to a
/// quarter of its width (horizontally) and of its height (vertically), at most this
/// many (192 analysis pixels).
const COARSE_RADIUS: i32 = 12;
/// Search radius of each refinement around the previous level's vector.
const REFINE_RADIUS: i32 = 3;
/// Row step of the samples compared on the analysis pixels (every column).
const FINE_ROW_STEP: usize = 2;
/// A candidate's overlap with the frame must hold at least this share of its pixels.
const MIN_OVERLAP: f32 = 0.5;
/// A vector other than (0, 0) is taken only when its cost on the analysis pixels is at
/// least this share below that of (0, 0), so that a still camera over moving water is
/// not moved by the waves. Chosen on the tuning sequences (`docs/decisions.md`, "Camera
/// motion"):
/// 0.04 against 0, 0.08 and 0.15 on the North Sea frames 0-40; the composites' pans
/// beat (0, 0) by more than half.
const STILL_MARGIN: f32 = 0.04;
/// What the error of a pixel counts for while the detector's history there is a copy of
/// the newest frame ([`MotionEstimator::discount_unseen`]). Chosen on the tuning
/// sequences (`docs/decisions.md`, "Camera motion"): on the North Sea frames 0-40 (R@1 /
/// R@2 / R@5,
/// AR) 1 (no discount) 19.8 / 34.8 / 70.9, 96.7; 0.5 28.7 / 43.3 / 80.2, 97.5;
/// 0.25 32.0 / 49.8 / 79.4, 96.7; 0.1 32.8 / 50.2 / 80.6, 94.0; 0 32.8 / 50.2 / 80.2,
/// 90.4 (the objects that entered the view then rank last).
pub const UNSEEN_WEIGHT: f32 = 0.25;

/// One level of the pyramid: block means of the level below, `width` x `height`.
struct Level {
    pixels: Vec<u8>,
    width: usize,
    height: usize,
}

impl Level {
    fn new(width: usize, height: usize) -> Result<Self> {
        Ok(Self {
            pixels: try_alloc(width * height, "motion pyramid")?,
            width,
            height,
        })
    }

    /// Fills this level with the `LEVEL_FACTOR` x `LEVEL_FACTOR` block means of `source`
    /// (`source_width` wide; blocks past this level's size are left out).
    fn downsample(&mut self, source: &[u8], source_width: usize) {
        let f = LEVEL_FACTOR;
        let area = (f * f) as u32;
        for y in 0..self.height {
            let out = &mut self.pixels[y * self.width..(y + 1) * self.width];
            for (x, value) in out.iter_mut().enumerate() {
                let mut sum = 0u32;
                for row in 0..f {
                    let start = (y * f + row) * source_width + x * f;
                    sum += source[start..start + f]
                        .iter()
                        .map(|&p| p as u32)
                        .sum::<u32>();
                }
                *value = ((sum + area / 2) / area) as u8;
            }
        }
    }
}

/// The mean absolute difference between `current(x, y)` and `previous(x - u, y - v)`
/// over their overlap, on every `row_step`-th row (every column: a row is one
/// contiguous run, which the compiler vectorises); `None` when the overlap is below
/// [`MIN_OVERLAP`] of the frame.
fn cost(
    current: &[u8],
    previous: &[u8],
    width: usize,
    height: usize,
    (u, v): (i32, i32),
    row_step: usize,
) -> Option<f32> {
    let (w, h) = (width as i32, height as i32);
    let (x0, x1) = (u.max(0), (w + u).min(w));
    let (y0, y1) = (v.max(0), (h + v).min(h));
    if x1 <= x0 || y1 <= y0 {
        return None;
    }
    let overlap = ((x1 - x0) * (y1 - y0)) as f32;
    if overlap < MIN_OVERLAP * (w * h) as f32 {
        return None;
    }
    let mut sum = 0u64;
    let mut count = 0u64;
    for y in (y0 as usize..y1 as usize).step_by(row_step) {
        let row = &current[y * width + x0 as usize..y * width + x1 as usize];
        let shifted_y = (y as i32 - v) as usize;
        let start = shifted_y * width + (x0 - u) as usize;
        let before = &previous[start..start + row.len()];
        sum += row_sad(row, before) as u64;
        count += row.len() as u64;
    }
    Some(sum as f32 / count.max(1) as f32)
}

/// The sum of absolute differences of two rows of equal length (at most 2^24 pixels),
/// 16 pixels at a time: a block's sum fits 16 bits, and the compiler makes each block
/// one `psadbw` of 16 bytes on x86-64 (summed in 32 bits from the start, the row took
/// one `psadbw` per 4 bytes; blocks of 64 were widened to 16-bit lanes instead).
#[inline]
fn row_sad(a: &[u8], b: &[u8]) -> u32 {
    let (blocks_a, tail_a) = a.as_chunks::<16>();
    let (blocks_b, tail_b) = b.as_chunks::<16>();
    let mut total = 0u32;
    for (x, y) in blocks_a.iter().zip(blocks_b) {
        let mut block = 0u16;
        for (&p, &q) in x.iter().zip(y) {
            block += u16::from(p.abs_diff(q));
        }
        total += u32::from(block);
    }
    let tail: u32 = tail_a
        .iter()
        .zip(tail_b)
        .map(|(&p, &q)| u32::from(p.abs_diff(q)))
        .sum();
    total + tail
}

/// A candidate vector's cost and distance from (0, 0).
type Candidate = (f32, i32, (i32, i32));

/// Whether `candidate` beats `best`: a smaller cost, or the same cost nearer (0, 0).
fn beats(candidate: Candidate, best: Option<Candidate>) -> bool {
    match best {
        None => true,
        Some((best_cost, best_distance, _)) => {
            candidate.0 < best_cost || (candidate.0 == best_cost && candidate.1 < best_distance)
        }
    }
}

/// The vector of smallest cost within `radius` of `center`, with its cost; ties go to
/// the vector nearest (0, 0), so a still camera keeps (0, 0), then to the first in
/// rows of `v`. The candidates are shared by `pool`'s threads in that order, and the
/// parts' best are compared in it too: the same vector whatever their number.
#[allow(clippy::too_many_arguments)]
fn search(
    current: &[u8],
    previous: &[u8],
    (width, height): (usize, usize),
    center: (i32, i32),
    (radius_x, radius_y): (i32, i32),
    row_step: usize,
    pool: &mut Pool,
    cpu: CpuLevel,
) -> Option<((i32, i32), f32)> {
    let columns = (2 * radius_x + 1) as usize;
    let candidates = columns * (2 * radius_y + 1) as usize;
    let parts = pool.threads().min(candidates);
    let mut bests: [Option<Candidate>; MAX_THREADS as usize] = [None; MAX_THREADS as usize];
    let slots = Disjoint::new(&mut bests);
    pool.run(parts, &|part| {
        at_level(
            cpu,
            #[inline(always)]
            || {
                let mut best = None;
                for index in share(candidates, parts, part) {
                    let u = center.0 - radius_x + (index % columns) as i32;
                    let v = center.1 - radius_y + (index / columns) as i32;
                    let Some(c) = cost(current, previous, width, height, (u, v), row_step) else {
                        continue;
                    };
                    let candidate = (c, u.abs() + v.abs(), (u, v));
                    if beats(candidate, best) {
                        best = Some(candidate);
                    }
                }
                // SAFETY: each part writes its own slot.
                unsafe { slots.range(part..part + 1)[0] = best };
            },
        )
    });
    let mut best = None;
    for candidate in bests.into_iter().flatten() {
        if beats(candidate, best) {
            best = Some(candidate);
        }
    }
    best.map(|(c, _, vector)| (vector, c))
}

/// Estimates the translation between consecutive analysis frames. Reserves its
/// pyramid (the previous frame and two levels of block means of each) at creation.
pub struct MotionEstimator {
    width: usize,
    height: usize,
    previous: Vec<u8>,
    levels: [Level; 2],
    previous_levels: [Level; 2],
    has_previous: bool,
    /// The shift of the last [`MotionEstimator::estimate`], applied to `seen` by
    /// [`MotionEstimator::commit`].
    estimated: (i32, i32),
    /// For each analysis pixel, the consecutive frames up to the newest committed one in
    /// which it was in view (saturating at `u8::MAX`).
    seen: Vec<u8>,
    /// The smallest value of `seen` (so that a still camera skips both passes).
    least_seen: u8,
}

impl MotionEstimator {
    /// Reserves the buffers for `width` x `height` analysis frames.
    pub fn new(width: usize, height: usize) -> Result<Self> {
        let f = LEVEL_FACTOR;
        let sizes = [(width / f, height / f), (width / (f * f), height / (f * f))];
        let level = |i: usize| Level::new(sizes[i].0, sizes[i].1);
        Ok(Self {
            width,
            height,
            previous: try_alloc(width * height, "motion previous frame")?,
            levels: [level(0)?, level(1)?],
            previous_levels: [level(0)?, level(1)?],
            has_previous: false,
            estimated: (0, 0),
            seen: try_alloc(width * height, "motion frames in view")?,
            least_seen: 0,
        })
    }

    /// The translation `(dx, dy)` in analysis pixels that carries the previous frame onto
    /// `frame` (`frame(x, y)` matches `previous(x - dx, y - dy)`); (0, 0) for the first
    /// frame, for frames too small to search and where no shift beats (0, 0) by
    /// [`STILL_MARGIN`]. Call [`MotionEstimator::commit`] once
    /// the frame has been accepted.
    pub fn estimate(&mut self, frame: &[u8]) -> (i32, i32) {
        self.estimate_on(frame, &mut Pool::none(), CpuLevel::Portable)
    }

    /// As [`MotionEstimator::estimate`], the candidate vectors shared by `pool`'s
    /// threads, compiled for `cpu` (the same vector either way).
    pub(crate) fn estimate_on(
        &mut self,
        frame: &[u8],
        pool: &mut Pool,
        cpu: CpuLevel,
    ) -> (i32, i32) {
        self.estimated = self.estimate_shift(frame, pool, cpu);
        self.estimated
    }

    fn estimate_shift(&mut self, frame: &[u8], pool: &mut Pool, cpu: CpuLevel) -> (i32, i32) {
        let (w, h) = (self.width, self.height);
        let [fine, coarse] = &mut self.levels;
        fine.downsample(frame, w);
        coarse.downsample(&fine.pixels, fine.width);
        if !self.has_previous || coarse.width < 4 || coarse.height < 4 {
            return (0, 0);
        }
        let [previous_fine, previous_coarse] = &self.previous_levels;
        let radius = (
            COARSE_RADIUS.min(coarse.width as i32 / 4),
            COARSE_RADIUS.min(coarse.height as i32 / 4),
        );
        let f = LEVEL_FACTOR as i32;
        let Some((v2, _)) = search(
            &coarse.pixels,
            &previous_coarse.pixels,
            (coarse.width, coarse.height),
            (0, 0),
            radius,
            1,
            pool,
            cpu,
        ) else {
            return (0, 0);
        };
        let Some((v1, _)) = search(
            &fine.pixels,
            &previous_fine.pixels,
            (fine.width, fine.height),
            (v2.0 * f, v2.1 * f),
            (REFINE_RADIUS, REFINE_RADIUS),
            1,
            pool,
            cpu,
        ) else {
            return (0, 0);
        };
        let Some((v0, moved)) = search(
            frame,
            &self.previous,
            (w, h),
            (v1.0 * f, v1.1 * f),
            (REFINE_RADIUS, REFINE_RADIUS),
            FINE_ROW_STEP,
            pool,
            cpu,
        ) else {
            return (0, 0);
        };
        if v0 == (0, 0) {
            // Standing still won: no second pass over the frame for its cost.
            return v0;
        }
        match cost(frame, &self.previous, w, h, (0, 0), FINE_ROW_STEP) {
            Some(still) if moved < still * (1.0 - STILL_MARGIN) => v0,
            _ => (0, 0),
        }
    }

    /// Keeps `frame` (the one last passed to [`MotionEstimator::estimate`]) as the
    /// previous frame of the next estimate.
    pub fn commit(&mut self, frame: &[u8]) {
        self.previous.copy_from_slice(frame);
        if self.estimated != (0, 0) {
            shift_plane(&mut self.seen, self.width, self.estimated, |_| 0);
            self.least_seen = 0;
        }
        if self.least_seen < u8::MAX {
            self.seen.iter_mut().for_each(|s| *s = s.saturating_add(1));
            self.least_seen += 1;
        }
        self.estimated = (0, 0);
        // The levels of `frame` become the previous ones; the next estimate overwrites
        // the others.
        core::mem::swap(&mut self.levels, &mut self.previous_levels);
        self.has_previous = true;
    }

    /// Multiplies by [`UNSEEN_WEIGHT`] the error of every pixel that was not in view in
    /// all of the last `frames` committed frames (those the detector compares): where the
    /// view moved, the detector's history is a copy of the newest frame, which no real
    /// water matches (an autoencoder sees the sea stand still and ranks the strip that
    /// entered the view above the objects), so its error is weaker evidence.
    pub fn discount_unseen(&self, error: &mut [f32], frames: usize) {
        if usize::from(self.least_seen) >= frames {
            return;
        }
        let frames = frames.min(usize::from(u8::MAX)) as u8;
        for (e, &seen) in error.iter_mut().zip(&self.seen) {
            if seen < frames {
                *e *= UNSEEN_WEIGHT;
            }
        }
    }
}

/// Moves `plane` (`width` wide, row-major) by `(dx, dy)` in place: afterwards
/// `plane(x, y)` holds what `plane(x - dx, y - dy)` held; the pixels that came from
/// outside the plane are set by `fill(index)`.
pub fn shift_plane<T: Copy>(
    plane: &mut [T],
    width: usize,
    (dx, dy): (i32, i32),
    mut fill: impl FnMut(usize) -> T,
) {
    let height = plane.len() / width.max(1);
    let (w, h) = (width as i32, height as i32);
    if (dx, dy) == (0, 0) || width == 0 {
        return;
    }
    if dx.abs() >= w || dy.abs() >= h {
        for (i, value) in plane.iter_mut().enumerate() {
            *value = fill(i);
        }
        return;
    }
    let kept = (w - dx.abs()) as usize;
    let (from_x, to_x) = if dx > 0 {
        (0, dx as usize)
    } else {
        ((-dx) as usize, 0)
    };
    for i in 0..h {
        // Rows in the order that never overwrites a source row before it is read.
        let y = if dy > 0 { h - 1 - i } else { i };
        let source_y = y - dy;
        let row = y as usize * width;
        if (0..h).contains(&source_y) {
            let source = source_y as usize * width + from_x;
            plane.copy_within(source..source + kept, row + to_x);
            let exposed = if dx > 0 { 0..to_x } else { kept..width };
            for x in exposed {
                plane[row + x] = fill(row + x);
            }
        } else {
            for x in 0..width {
                plane[row + x] = fill(row + x);
            }
        }
    }
}

/// [`shift_plane`] for slot `slot` of a ring of `slot_len`-element slots, each plane of
/// `plane_len` elements on its own; what entered the view is taken from the same place
/// of slot `source` (another slot of the ring: the newest frame or map).
pub fn shift_slot<T: Copy>(
    ring: &mut [T],
    slot_len: usize,
    (slot, source): (usize, usize),
    plane_len: usize,
    width: usize,
    shift: (i32, i32),
) {
    debug_assert_ne!(slot, source);
    let (low, high) = ring.split_at_mut(slot.max(source) * slot_len);
    let (moved, from) = if slot < source {
        (&mut low[slot * slot_len..][..slot_len], &high[..slot_len])
    } else {
        (&mut high[..slot_len], &low[source * slot_len..][..slot_len])
    };
    for (plane, fill) in moved
        .chunks_exact_mut(plane_len)
        .zip(from.chunks_exact(plane_len))
    {
        shift_plane(plane, width, shift, |i| fill[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hashed value noise at `(x, y)`, 0..255.
    fn hash(x: i32, y: i32) -> u32 {
        let h = (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663)) as u32;
        h.wrapping_mul(2_654_435_761) >> 24
    }

    /// A textured frame, shifted by `offset`: blocky noise at three scales (swells,
    /// waves, ripples), not periodic.
    fn texture(width: usize, height: usize, offset: (i32, i32)) -> Vec<u8> {
        let mut frame = vec![0u8; width * height];
        for y in 0..height {
            for x in 0..width {
                let (gx, gy) = (x as i32 - offset.0, y as i32 - offset.1);
                let value = 60
                    + hash(gx.div_euclid(16), gy.div_euclid(16)) / 4
                    + hash(gx.div_euclid(4) + 7919, gy.div_euclid(4)) / 4
                    + hash(gx, gy + 104_729) / 8;
                frame[y * width + x] = value as u8;
            }
        }
        frame
    }

    #[test]
    fn the_sum_of_absolute_differences_counts_every_pixel() {
        // Rows of every length around the blocks of 16, the extremes included: the
        // blocks and the last pixels together give the pixel-by-pixel sum.
        for len in [0, 1, 15, 16, 17, 31, 32, 33, 240, 961] {
            let a: Vec<u8> = (0..len).map(|i| hash(i as i32, 3) as u8).collect();
            let b: Vec<u8> = (0..len).map(|i| hash(i as i32, 5) as u8).collect();
            let expected: u32 = a.iter().zip(&b).map(|(&p, &q)| p.abs_diff(q) as u32).sum();
            assert_eq!(row_sad(&a, &b), expected, "length {len}");
            let (black, white) = (vec![0u8; len], vec![255u8; len]);
            assert_eq!(row_sad(&black, &white), 255 * len as u32, "length {len}");
        }
    }

    #[test]
    fn finds_the_translation_of_a_panned_frame() {
        let (w, h) = (480, 272);
        let mut estimator = MotionEstimator::new(w, h).unwrap();
        let first = texture(w, h, (0, 0));
        assert_eq!(estimator.estimate(&first), (0, 0), "no previous frame");
        estimator.commit(&first);
        for shift in [(0, 0), (3, -2), (-37, 11), (70, 40), (-1, 0)] {
            let mut estimator = MotionEstimator::new(w, h).unwrap();
            estimator.estimate(&first);
            estimator.commit(&first);
            let moved = texture(w, h, shift);
            assert_eq!(estimator.estimate(&moved), shift);
            // Shared by helper threads, the same vector.
            let mut shared = MotionEstimator::new(w, h).unwrap();
            let mut pool = Pool::new(3).unwrap();
            shared.estimate_on(&first, &mut pool, CpuLevel::detect());
            shared.commit(&first);
            assert_eq!(
                shared.estimate_on(&moved, &mut pool, CpuLevel::detect()),
                shift
            );
        }
    }

    #[test]
    fn the_error_where_the_view_moved_counts_less_until_every_compared_frame_saw_it() {
        let (w, h) = (480, 272);
        let mut estimator = MotionEstimator::new(w, h).unwrap();
        let frames = [(0, 0), (6, 0), (6, 0)].map(|offset| texture(w, h, offset));
        let shifts: Vec<_> = frames
            .iter()
            .map(|frame| {
                let shift = estimator.estimate(frame);
                estimator.commit(frame);
                shift
            })
            .collect();
        assert_eq!(shifts, [(0, 0), (6, 0), (0, 0)]);
        let discounted = |frames_compared: usize| {
            let mut error = vec![1.0f32; w * h];
            estimator.discount_unseen(&mut error, frames_compared);
            error
        };
        // The left strip entered the view one frame before the newest: it was seen in
        // two frames, so a detector comparing two trusts it, one comparing three not yet.
        assert!(discounted(2).iter().all(|&e| e == 1.0));
        let error = discounted(3);
        for (i, &e) in error.iter().enumerate() {
            let expected = if i % w < 6 { UNSEEN_WEIGHT } else { 1.0 };
            assert_eq!(e, expected, "pixel ({}, {})", i % w, i / w);
        }
    }

    /// A still camera over water whose ripples changed (the swells and waves kept, the
    /// finest texture drawn anew): a vector near (0, 0) matches a little better than
    /// (0, 0) by chance, but not by the margin, so the camera stays put.
    #[test]
    fn a_still_camera_over_changing_water_keeps_zero() {
        let (w, h) = (480, 272);
        let first = texture(w, h, (0, 0));
        let rippled = |seed: i32| -> Vec<u8> {
            let mut frame = first.clone();
            for (i, value) in frame.iter_mut().enumerate() {
                let (x, y) = ((i % w) as i32, (i / w) as i32);
                let old = hash(x, y + 104_729) / 8;
                let new = hash(x + 31 * seed, y + 104_729 - 17 * seed) / 8;
                *value = (*value as u32 - old + new) as u8;
            }
            frame
        };
        let mut chance_wins = 0;
        for seed in 1..=6 {
            let still = rippled(seed);
            let still_cost = cost(&still, &first, w, h, (0, 0), FINE_ROW_STEP).unwrap();
            let best = (-3..=3)
                .flat_map(|v| (-3..=3).map(move |u| (u, v)))
                .filter_map(|vector| cost(&still, &first, w, h, vector, FINE_ROW_STEP))
                .fold(f32::INFINITY, f32::min);
            chance_wins += usize::from(best < still_cost);
            let mut estimator = MotionEstimator::new(w, h).unwrap();
            estimator.estimate(&first);
            estimator.commit(&first);
            assert_eq!(estimator.estimate(&still), (0, 0), "seed {seed}");
        }
        assert!(chance_wins > 0, "no seed where (0, 0) is beaten by chance");
    }

    /// A panning camera over textured water with one object that appears in the last
    /// frame: with the compensation every detector ranks the object first and sees
    /// almost no change elsewhere; without it the water's texture changes everywhere.
    #[test]
    fn a_compensated_pipeline_finds_a_new_object_under_a_panning_camera() {
        use crate::config::{Config, DetectorKind, Motion, PixelFormat};
        use crate::ingest::FrameView;
        use crate::pipeline::Pipeline;
        let (w, h) = (480, 272);
        let object = (300i32, 150i32); // where it appears in the last frame
        let frames: Vec<Vec<u8>> = (0..8)
            .map(|t| {
                let mut frame = texture(w, h, (-9 * t, 4 * t));
                if t == 7 {
                    for y in object.1..object.1 + 10 {
                        for x in object.0..object.0 + 10 {
                            frame[y as usize * w + x as usize] = 250;
                        }
                    }
                }
                frame
            })
            .collect();
        for detector in [
            DetectorKind::FrameDiff,
            DetectorKind::MeanFilter,
            DetectorKind::Gmm,
        ] {
            let mean_error = |motion: Motion| {
                let mut config = Config::new(w as u32, h as u32, PixelFormat::Gray8);
                config.detector = detector;
                config.downscale = 1;
                config.motion = motion;
                config.grid_cols = 24;
                config.grid_rows = 17;
                let mut pipeline = Pipeline::new(&config).unwrap();
                for frame in &frames {
                    let view =
                        FrameView::packed(PixelFormat::Gray8, w as u32, h as u32, frame).unwrap();
                    pipeline.push_frame(&view, None).unwrap();
                }
                let best = pipeline.rois()[0];
                let inside = |r: &crate::merge::Rect| {
                    let (right, bottom) = (r.x + r.width as i32, r.y + r.height as i32);
                    r.x < object.0 + 10
                        && right > object.0
                        && r.y < object.1 + 10
                        && bottom > object.1
                };
                let map = pipeline.error_map();
                (map.iter().sum::<f32>() / map.len() as f32, inside(&best))
            };
            let (compensated, found) = mean_error(Motion::On);
            let (raw, _) = mean_error(Motion::Off);
            assert!(
                found,
                "{detector:?}: the object ranks first with the compensation"
            );
            assert!(
                compensated < 0.25 * raw,
                "{detector:?}: mean error {compensated} compensated, {raw} not"
            );
        }
    }

    #[test]
    fn shifting_a_plane_moves_its_content_and_fills_what_entered() {
        let width = 5;
        let original: Vec<i32> = (0..20).collect();
        for (dx, dy) in [
            (0, 0),
            (1, 0),
            (-2, 0),
            (0, 1),
            (0, -3),
            (2, -1),
            (-1, 2),
            (5, 0),
            (0, -4),
        ] {
            let mut plane = original.clone();
            shift_plane(&mut plane, width, (dx, dy), |i| -1 - i as i32);
            for y in 0..4i32 {
                for x in 0..5i32 {
                    let i = (y * 5 + x) as usize;
                    let (sx, sy) = (x - dx, y - dy);
                    let expected = if (0..5).contains(&sx) && (0..4).contains(&sy) {
                        original[(sy * 5 + sx) as usize]
                    } else {
                        -1 - i as i32
                    };
                    assert_eq!(plane[i], expected, "shift ({dx}, {dy}) at ({x}, {y})");
                }
            }
        }
    }
}
