//! Colour contrast: how far each place's colour stands out from its neighbourhood's, in
//! units of what is usual in its rows. Open water keeps one hue over wide areas, and its
//! waves, glint and foam change mostly its brightness; a swimmer, a life raft, a boat or
//! wreckage differs from it in colour too. The detector's error map is multiplied by
//! [`OFFSET`] + the contrast, so that an error where the colour also stands out counts
//! more than one where the colour is the water's, while an object of the water's own
//! colour (a white or grey hull, a dark wetsuit) still keeps most of its error.
//!
//! Computed on a grid of half the analysis resolution (each point covers 2 x 2 analysis
//! pixels), in integers up to the last division:
//! - Cb and Cr (BT.601 full range, centred on 0, in 1/16 steps) as means of the frame's
//!   chroma over each point's block: the U and V samples of NV12 and I420, or the mean
//!   red, green and blue of RGB24 and BGR24 converted;
//! - their means over a window of `(2 RADIUS + 1)^2` points around each point (clamped at
//!   the frame's borders), and each point's (Cb, Cr) distance from its window's mean;
//! - that distance divided by the mean distance of the rows within `RADIUS` (plus
//!   [`FLAT`], for water of one flat colour).
//!
//! A GRAY8 frame has no colour: the stage is then off. Chosen on the selection sequences
//! (`docs/decisions.md`, "The colour stage").

use crate::config::{Layout, PixelFormat};
use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};
use crate::ingest::FrameView;
use crate::threads::{at_level, share, Disjoint, PerPart, Pool};

/// Half the window, in grid points (32 analysis pixels).
pub const RADIUS: usize = 16;
/// Added to the rows' mean distance (in Cb/Cr units) before dividing by it.
pub const FLAT: f32 = 0.3;
/// Added to the contrast (whose usual value is about 1): where the colour is the water's,
/// the error counts `OFFSET / (OFFSET + 1)` of what it counts where the contrast is usual.
/// 5 rather than a small share: objects of the water's own colour keep their error
/// (`docs/decisions.md`, "The colour stage").
pub const OFFSET: f32 = 5.0;
/// Cb and Cr are held in steps of 1/`STEPS`.
const STEPS: f32 = 16.0;

/// The colour contrast of the newest frame and its buffers, reserved at create.
pub struct ColorContrastMap {
    shape: Shape,
    /// Cb and Cr of every grid point, in 1/16 steps.
    cb: Vec<i32>,
    cr: Vec<i32>,
    /// Sums of Cb and Cr over each point's window row (clamped).
    row_sums_cb: Vec<i32>,
    row_sums_cr: Vec<i32>,
    windows: Windows,
    /// Per grid point: the distance, then [`OFFSET`] + the contrast.
    factor: Vec<f32>,
    /// The mean distance of each grid row.
    row_means: Vec<f32>,
    /// Each thread's scratch rows.
    scratch: PerPart<Scratch>,
}

/// The grid's and the analysis' sizes.
#[derive(Clone, Copy)]
struct Shape {
    /// Grid points per row and rows (half the analysis size, rounded up).
    width: usize,
    height: usize,
    analysis_width: usize,
    analysis_height: usize,
    downscale: usize,
}

/// The length of each point's window along its row and along its column.
struct Windows {
    cols: Vec<i32>,
    rows: Vec<i32>,
    /// `1 / cols`.
    inverse_cols: Vec<f32>,
}

/// One thread's scratch rows.
struct Scratch {
    /// Sums of every byte column of the chroma (or packed RGB) over one row of blocks.
    column_sums: Vec<u16>,
    /// Running sums of one grid row (one more than the row's points).
    prefix: Vec<i32>,
    /// Sums of `row_sums_*` over the window's rows, for the row being computed.
    window_cb: Vec<i32>,
    window_cr: Vec<i32>,
}

/// The grid's Cb, Cr and their sums along the rows, read by [`distances`].
struct Sums<'a> {
    cb: &'a [i32],
    cr: &'a [i32],
    row_sums_cb: &'a [i32],
    row_sums_cr: &'a [i32],
}

/// Grid rows fewer than this per thread are computed by fewer threads.
const MIN_ROWS_PER_PART: usize = 8;

impl ColorContrastMap {
    /// Reserves the buffers for frames of `format` at the analysis size of `layout`
    /// (none for GRAY8, whose frames have no colour), for up to `threads` threads.
    pub fn new(format: PixelFormat, layout: &Layout, threads: usize) -> Result<Self> {
        let has_colour = format != PixelFormat::Gray8;
        let (width, height) = match has_colour {
            true => (
                layout.analysis_width.div_ceil(2),
                layout.analysis_height.div_ceil(2),
            ),
            false => (0, 0),
        };
        let points = width * height;
        // The widest row of bytes summed: packed RGB's, or NV12's interleaved U and V
        // (I420's two planes, side by side, are as wide).
        let used_width = layout.analysis_width * layout.downscale as usize;
        let column_bytes = match (has_colour, format) {
            (false, _) => 0,
            (true, PixelFormat::Rgb24 | PixelFormat::Bgr24) => 3 * used_width,
            (true, _) => 2 * used_width.div_ceil(2),
        };
        let buffer = |len: usize| try_alloc::<i32>(len, "colour contrast");
        let parts = if has_colour { threads.max(1) } else { 0 };
        let scratch = PerPart::new(parts, || {
            Ok(Scratch {
                column_sums: try_alloc(column_bytes, "colour column sums")?,
                prefix: buffer(width + 1)?,
                window_cb: buffer(width)?,
                window_cr: buffer(width)?,
            })
        })?;
        Ok(Self {
            shape: Shape {
                width,
                height,
                analysis_width: layout.analysis_width,
                analysis_height: layout.analysis_height,
                downscale: layout.downscale as usize,
            },
            cb: buffer(points)?,
            cr: buffer(points)?,
            row_sums_cb: buffer(points)?,
            row_sums_cr: buffer(points)?,
            windows: Windows {
                cols: window_lengths(width)?,
                rows: window_lengths(height)?,
                inverse_cols: {
                    let mut inverses = try_alloc::<f32>(width, "colour window sizes")?;
                    for (inverse, n) in inverses.iter_mut().zip(window_lengths(width)?) {
                        *inverse = 1.0 / n as f32;
                    }
                    inverses
                },
            },
            factor: try_alloc(points, "colour contrast")?,
            row_means: try_alloc(height, "colour contrast rows")?,
            scratch,
        })
    }

    /// Whether the frames have colour (not GRAY8), so that [`ColorContrastMap::apply`]
    /// changes the map.
    pub fn is_active(&self) -> bool {
        self.shape.width > 0
    }

    /// Multiplies `map` (analysis resolution) by [`OFFSET`] + the colour contrast of
    /// `frame` (which has passed [`FrameView::check`]). The grid's rows are shared by
    /// `pool`'s threads, compiled for `cpu`, in three passes: each row's Cb, Cr and their
    /// sums along the row; each row's distances from its window's mean (which reads the
    /// rows around it); each row's contrast and the map's rows it covers.
    #[inline(always)]
    pub fn apply(
        &mut self,
        frame: &FrameView<'_>,
        map: &mut [f32],
        pool: &mut Pool,
        cpu: CpuLevel,
    ) {
        if !self.is_active() || frame.format == PixelFormat::Gray8 {
            return;
        }
        let shape = self.shape;
        let (w, h) = (shape.width, shape.height);
        let parts = pool
            .threads()
            .min(self.scratch.len())
            .min(h / MIN_ROWS_PER_PART)
            .max(1);
        let scratch = &self.scratch;
        {
            let planes = [
                &mut self.cb,
                &mut self.cr,
                &mut self.row_sums_cb,
                &mut self.row_sums_cr,
            ]
            .map(|plane| Disjoint::new(plane.as_mut_slice()));
            pool.run(parts, &|part| {
                at_level(
                    cpu,
                    #[inline(always)]
                    || {
                        let rows = share(h, parts, part);
                        // SAFETY: each part has its own scratch rows and writes its own rows.
                        let scratch = unsafe { scratch.get(part) };
                        let [cb, cr, sums_cb, sums_cr] = planes
                            .each_ref()
                            .map(|plane| unsafe { plane.range(rows.start * w..rows.end * w) });
                        for (k, gy) in rows.enumerate() {
                            let row = k * w..(k + 1) * w;
                            let (cb, cr) = (&mut cb[row.clone()], &mut cr[row.clone()]);
                            let sums = &mut scratch.column_sums;
                            match frame.format {
                                PixelFormat::Rgb24 => {
                                    chroma_of_rgb(shape, frame, [0, 1, 2], gy, sums, cb, cr)
                                }
                                PixelFormat::Bgr24 => {
                                    chroma_of_rgb(shape, frame, [2, 1, 0], gy, sums, cb, cr)
                                }
                                _ => chroma_of_yuv(shape, frame, gy, sums, cb, cr),
                            }
                            window_row_sums(cb, &mut scratch.prefix, &mut sums_cb[row.clone()]);
                            window_row_sums(cr, &mut scratch.prefix, &mut sums_cr[row]);
                        }
                    },
                )
            });
        }
        {
            let sums = Sums {
                cb: &self.cb,
                cr: &self.cr,
                row_sums_cb: &self.row_sums_cb,
                row_sums_cr: &self.row_sums_cr,
            };
            let windows = &self.windows;
            let factor = Disjoint::new(self.factor.as_mut_slice());
            let row_means = Disjoint::new(self.row_means.as_mut_slice());
            pool.run(parts, &|part| {
                at_level(
                    cpu,
                    #[inline(always)]
                    || {
                        let rows = share(h, parts, part);
                        // SAFETY: each part has its own scratch rows and writes its own rows.
                        let scratch = unsafe { scratch.get(part) };
                        let factor = unsafe { factor.range(rows.start * w..rows.end * w) };
                        let means = unsafe { row_means.range(rows.clone()) };
                        distances(shape, windows, &sums, rows, scratch, factor, means);
                    },
                )
            });
        }
        let (aw, ah) = (shape.analysis_width, shape.analysis_height);
        let map = Disjoint::new(&mut map[..aw * ah]);
        let factor = Disjoint::new(self.factor.as_mut_slice());
        let row_means = &self.row_means;
        pool.run(parts, &|part| {
            at_level(
                cpu,
                #[inline(always)]
                || {
                    let rows = share(h, parts, part);
                    // SAFETY: each part writes its own grid rows and the analysis rows they
                    // cover.
                    let factor = unsafe { factor.range(rows.start * w..rows.end * w) };
                    let analysis_rows = 2 * rows.start..(2 * rows.end).min(ah);
                    let map =
                        unsafe { map.range(analysis_rows.start * aw..analysis_rows.end * aw) };
                    contrast(shape, row_means, rows.clone(), factor);
                    for (y, row) in analysis_rows.zip(map.chunks_exact_mut(aw)) {
                        // The grid row's factors, each for its two analysis columns.
                        let factors = &factor[(y / 2 - rows.start) * w..][..w];
                        for (pair, &factor) in row.chunks_mut(2).zip(factors) {
                            pair.iter_mut().for_each(|e| *e *= factor);
                        }
                    }
                },
            )
        });
    }

    /// [`OFFSET`] + the contrast of the last frame, per grid point (`width x height`,
    /// half the analysis size rounded up; empty for GRAY8).
    #[cfg(test)]
    pub fn factors(&self) -> &[f32] {
        &self.factor
    }
}

/// Cb and Cr of grid row `gy` (`cb`, `cr`) from the U and V samples of each point's
/// block: `downscale` samples square (a grid point covers `2 downscale` input pixels),
/// clamped to the chroma of the input the analysis uses.
#[inline(always)]
fn chroma_of_yuv(
    shape: Shape,
    frame: &FrameView<'_>,
    gy: usize,
    column_sums: &mut [u16],
    cb: &mut [i32],
    cr: &mut [i32],
) {
    let d = shape.downscale;
    let used_cols = (shape.analysis_width * d).div_ceil(2);
    let used_rows = (shape.analysis_height * d).div_ceil(2);
    let w = shape.width;
    let rows = gy * d..(gy * d + d).min(used_rows);
    // The column sums of U, then of V: NV12's interleaved plane split while summed.
    let (u_sums, v_sums) = column_sums.split_at_mut(used_cols);
    let plane_rows = |plane: usize, bytes: usize| {
        let (data, stride) = (frame.planes[plane], frame.strides[plane]);
        rows.clone().map(move |y| &data[y * stride..][..bytes])
    };
    if frame.format == PixelFormat::Nv12 {
        sum_interleaved_rows(u_sums, v_sums, plane_rows(1, 2 * used_cols));
    } else {
        sum_rows(u_sums, plane_rows(1, used_cols));
        sum_rows(v_sums, plane_rows(2, used_cols));
    }
    let whole = MeanInSteps::of(rows.len() * d);
    let last = MeanInSteps::of(rows.len() * (used_cols - (w - 1) * d));
    for (sums, values) in [(&*u_sums, cb), (&*v_sums, cr)] {
        // A literal block width for the usual factors, so that the sums vectorise.
        match d {
            1 => block_means(sums, 1, whole, last, values),
            2 => block_means(sums, 2, whole, last, values),
            4 => block_means(sums, 4, whole, last, values),
            _ => block_means(sums, d, whole, last, values),
        }
    }
}

/// Cb and Cr of grid row `gy` (`cb`, `cr`) from the mean red, green and blue of each
/// point's block of `2 downscale` input pixels square, clamped to the input the analysis
/// uses; `order` gives the byte offsets of R, G and B.
#[inline(always)]
fn chroma_of_rgb(
    shape: Shape,
    frame: &FrameView<'_>,
    [ro, go, bo]: [usize; 3],
    gy: usize,
    column_sums: &mut [u16],
    cb: &mut [i32],
    cr: &mut [i32],
) {
    let block = 2 * shape.downscale;
    let used_cols = shape.analysis_width * shape.downscale;
    let used_rows = shape.analysis_height * shape.downscale;
    let (data, stride) = (frame.planes[0], frame.strides[0]);
    let rows = gy * block..(gy * block + block).min(used_rows);
    let sums = &mut column_sums[..3 * used_cols];
    sum_rows(
        sums,
        rows.clone().map(|y| &data[y * stride..][..3 * used_cols]),
    );
    let count_rows = rows.len() as f32;
    let points = sums.chunks(3 * block).zip(cb.iter_mut().zip(cr.iter_mut()));
    for (pixels, (cb, cr)) in points {
        let (mut r, mut g, mut b) = (0u32, 0u32, 0u32);
        for px in pixels.chunks_exact(3) {
            r += px[ro] as u32;
            g += px[go] as u32;
            b += px[bo] as u32;
        }
        let count = count_rows * (pixels.len() / 3) as f32;
        let [r, g, b] = [r, g, b].map(|sum| sum as f32 / count);
        *cb = to_steps(-0.168736 * r - 0.331264 * g + 0.5 * b);
        *cr = to_steps(0.5 * r - 0.418688 * g - 0.081312 * b);
    }
}

/// `out`: each point's sum of one grid row's `values` over the points within `RADIUS`
/// (clamped), as differences of the row's running sums (`prefix`, one longer).
#[inline(always)]
fn window_row_sums(row: &[i32], prefix: &mut [i32], out: &mut [i32]) {
    let w = row.len();
    // prefix[x] = the sum of row[..x].
    let mut running = 0;
    prefix[0] = 0;
    for (next, &value) in prefix[1..].iter_mut().zip(row) {
        running += value;
        *next = running;
    }
    // out[x] = prefix[min(x + RADIUS, w - 1) + 1] - prefix[max(x, RADIUS) - RADIUS].
    let inner = RADIUS.min(w)..w.saturating_sub(RADIUS).max(RADIUS.min(w));
    for x in (0..inner.start).chain(inner.end..w) {
        out[x] = prefix[(x + RADIUS).min(w - 1) + 1] - prefix[x.saturating_sub(RADIUS)];
    }
    // (Nothing left for rows of 2 RADIUS points or fewer: all their points are ends.)
    let ends = prefix.get(inner.start + RADIUS + 1..).unwrap_or(&[]);
    let starts = &prefix[..];
    for ((o, &end), &start) in out[inner].iter_mut().zip(ends).zip(starts) {
        *o = end - start;
    }
}

/// `factor` (grid rows `rows`): each point's (Cb, Cr) distance from its window's mean,
/// and `row_means`: the mean of each of those rows. The window's sums start from the
/// rows around the first one and then slide, in integers: the same whatever row a
/// thread starts at.
#[inline(always)]
fn distances(
    shape: Shape,
    windows: &Windows,
    sums: &Sums<'_>,
    rows: core::ops::Range<usize>,
    scratch: &mut Scratch,
    factor: &mut [f32],
    row_means: &mut [f32],
) {
    let (w, h) = (shape.width, shape.height);
    let (window_cb, window_cr) = (&mut scratch.window_cb, &mut scratch.window_cr);
    window_cb.iter_mut().for_each(|s| *s = 0);
    window_cr.iter_mut().for_each(|s| *s = 0);
    for y in rows.start.saturating_sub(RADIUS)..(rows.start + RADIUS + 1).min(h) {
        add_row(window_cb, &sums.row_sums_cb[y * w..][..w], 1);
        add_row(window_cr, &sums.row_sums_cr[y * w..][..w], 1);
    }
    let first = rows.start;
    for y in rows {
        let window_rows = windows.rows[y];
        let row_scale = 1.0 / (window_rows as f32 * STEPS);
        let row = y * w..(y + 1) * w;
        let out = &mut factor[(y - first) * w..][..w];
        let points = sums.cb[row.clone()]
            .iter()
            .zip(&sums.cr[row])
            .zip(window_cb.iter().zip(window_cr.iter()))
            .zip(windows.cols.iter().zip(&windows.inverse_cols))
            .zip(out.iter_mut());
        for ((((&cb, &cr), (&sum_cb, &sum_cr)), (&window_cols, &inverse_cols)), factor) in points {
            // n times the distance from the window's mean, exact in integers.
            let n = window_rows * window_cols;
            let dcb = (cb * n - sum_cb) as f32;
            let dcr = (cr * n - sum_cr) as f32;
            *factor = (dcb * dcb + dcr * dcr).sqrt() * (row_scale * inverse_cols);
        }
        row_means[y - first] = sum_in_lanes(out) / w as f32;
        if y + RADIUS + 1 < h {
            let entering = (y + RADIUS + 1) * w;
            add_row(window_cb, &sums.row_sums_cb[entering..][..w], 1);
            add_row(window_cr, &sums.row_sums_cr[entering..][..w], 1);
        }
        if y >= RADIUS {
            let leaving = (y - RADIUS) * w;
            add_row(window_cb, &sums.row_sums_cb[leaving..][..w], -1);
            add_row(window_cr, &sums.row_sums_cr[leaving..][..w], -1);
        }
    }
}

/// `factor` (grid rows `rows`) = [`OFFSET`] + each point's distance over its rows' mean
/// distance (the rows within `RADIUS`) plus [`FLAT`].
#[inline(always)]
fn contrast(shape: Shape, row_means: &[f32], rows: core::ops::Range<usize>, factor: &mut [f32]) {
    let (w, h) = (shape.width, shape.height);
    for (y, factors) in rows.zip(factor.chunks_exact_mut(w)) {
        let rows = &row_means[y.saturating_sub(RADIUS)..=(y + RADIUS).min(h - 1)];
        let usual = rows.iter().sum::<f32>() / rows.len() as f32;
        let scale = 1.0 / (usual + FLAT);
        for factor in factors {
            *factor = OFFSET + *factor * scale;
        }
    }
}

/// The mean of `n` 8-bit chroma samples, less 128, in 1/[`STEPS`] steps, from their sum:
/// `(sum * multiplier + 2^15) >> 16` with `multiplier = round(16 * 2^16 / n)`, exact
/// when `n` divides 2^20 (the 2 x 2 and 4 x 4 blocks of 1080p and 4K), in i32 for `n` up
/// to 32 x 32.
#[derive(Clone, Copy)]
struct MeanInSteps {
    multiplier: i32,
}

impl MeanInSteps {
    fn of(n: usize) -> Self {
        let scale = (STEPS as f64) * 65536.0 / n as f64;
        Self {
            multiplier: scale.round() as i32,
        }
    }

    #[inline(always)]
    fn of_sum(self, sum: i32) -> i32 {
        ((sum * self.multiplier + (1 << 15)) >> 16) - 128 * STEPS as i32
    }
}

/// `steps`, rounded half away from zero.
#[inline(always)]
fn to_steps_scaled(steps: f32) -> i32 {
    (steps + 0.5f32.copysign(steps)) as i32
}

/// `value` in 1/[`STEPS`] steps, rounded.
#[inline(always)]
fn to_steps(value: f32) -> i32 {
    to_steps_scaled(value * STEPS)
}

/// For each position of a line of `len`, the length of its window (within `RADIUS`).
fn window_lengths(len: usize) -> Result<Vec<i32>> {
    let mut lengths = try_alloc::<i32>(len, "colour window sizes")?;
    for (i, length) in lengths.iter_mut().enumerate() {
        *length = ((i + RADIUS).min(len - 1) - i.saturating_sub(RADIUS) + 1) as i32;
    }
    Ok(lengths)
}

/// `sums[x]` = the sum of `row[x]` over `rows` (as many bytes each as `sums` holds).
#[inline(always)]
fn sum_rows<'a>(sums: &mut [u16], mut rows: impl Iterator<Item = &'a [u8]>) {
    if let Some(first) = rows.next() {
        sums.iter_mut().zip(first).for_each(|(s, &v)| *s = v as u16);
    }
    for row in rows {
        sums.iter_mut().zip(row).for_each(|(s, &v)| *s += v as u16);
    }
}

/// `u[x]` and `v[x]` = the sums of `row[2 x]` and `row[2 x + 1]` over `rows` (NV12's
/// interleaved chroma, twice as many bytes each as `u` holds).
#[inline(always)]
fn sum_interleaved_rows<'a>(
    u: &mut [u16],
    v: &mut [u16],
    mut rows: impl Iterator<Item = &'a [u8]>,
) {
    if let Some(first) = rows.next() {
        for ((u, v), pair) in u.iter_mut().zip(v.iter_mut()).zip(first.chunks_exact(2)) {
            (*u, *v) = (pair[0] as u16, pair[1] as u16);
        }
    }
    for row in rows {
        for ((u, v), pair) in u.iter_mut().zip(v.iter_mut()).zip(row.chunks_exact(2)) {
            *u += pair[0] as u16;
            *v += pair[1] as u16;
        }
    }
}

/// `values[x]` = the mean in steps of the `d` column sums from `x d` on (`whole`), and for
/// the last point of whatever columns are left (`last`).
#[inline(always)]
fn block_means(sums: &[u16], d: usize, whole: MeanInSteps, last: MeanInSteps, values: &mut [i32]) {
    let (most, end) = values.split_at_mut(values.len() - 1);
    let full = most.len() * d;
    for (value, block) in most.iter_mut().zip(sums[..full].chunks_exact(d)) {
        *value = whole.of_sum(block.iter().map(|&s| s as i32).sum());
    }
    end[0] = last.of_sum(sums[full..].iter().map(|&s| s as i32).sum());
}

/// The sum of `values`, in eight lanes (vectorised; the same order on every machine).
#[inline(always)]
fn sum_in_lanes(values: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let chunks = values.chunks_exact(8);
    let rest: f32 = chunks.remainder().iter().sum();
    for chunk in chunks {
        for (lane, &v) in lanes.iter_mut().zip(chunk) {
            *lane += v;
        }
    }
    lanes.iter().sum::<f32>() + rest
}

/// `sums[x] += sign * row[x]`.
#[inline(always)]
fn add_row(sums: &mut [i32], row: &[i32], sign: i32) {
    for (sum, &value) in sums.iter_mut().zip(row) {
        *sum += sign * value;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// An NV12 frame of `width x height`, grey luma, chroma (u, v) everywhere but
    /// `(u2, v2)` in the chroma samples of `patch` (x0, y0, x1, y1).
    fn nv12(
        width: usize,
        height: usize,
        uv: (u8, u8),
        patch: [usize; 4],
        uv2: (u8, u8),
    ) -> Vec<u8> {
        let mut data = vec![128u8; width * height];
        for y in 0..height / 2 {
            for x in 0..width / 2 {
                let inside = (patch[0]..patch[2]).contains(&x) && (patch[1]..patch[3]).contains(&y);
                let (u, v) = if inside { uv2 } else { uv };
                data.extend([u, v]);
            }
        }
        data
    }

    fn contrast_of(
        format: PixelFormat,
        width: usize,
        height: usize,
        data: &[u8],
    ) -> ColorContrastMap {
        let (width, height) = (width as u32, height as u32);
        let config = Config::new(width, height, format);
        let layout = config.layout().unwrap();
        let mut colour = ColorContrastMap::new(format, &layout, 1).unwrap();
        let frame = FrameView::packed(format, width, height, data).unwrap();
        let mut map = vec![1.0f32; layout.analysis_pixels()];
        colour.apply(&frame, &mut map, &mut Pool::none(), CpuLevel::Portable);
        if !colour.is_active() {
            assert!(map.iter().all(|&e| e == 1.0));
            return colour;
        }
        // The map is multiplied by the factor of the grid point covering each pixel.
        for (i, &e) in map.iter().enumerate() {
            let (x, y) = (i % layout.analysis_width, i / layout.analysis_width);
            assert_eq!(e, colour.factors()[(y / 2) * colour.shape.width + x / 2]);
        }
        colour
    }

    #[test]
    fn a_patch_of_another_colour_stands_out_and_uniform_water_does_not() {
        // 1920x1080 NV12: the analysis is 960x540, the grid 480x270 (one chroma sample
        // pair per 2x2 chroma samples).
        let (w, h) = (1920usize, 1080usize);
        let flat = contrast_of(
            PixelFormat::Nv12,
            w,
            h,
            &nv12(w, h, (140, 110), [0; 4], (0, 0)),
        );
        assert!(
            flat.factors().iter().all(|&f| f == OFFSET),
            "one colour: no contrast"
        );
        // A 40x20 chroma-sample patch (a 20x10 block of grid points) of another hue.
        let patch = [400, 200, 440, 220];
        let colour = contrast_of(
            PixelFormat::Nv12,
            w,
            h,
            &nv12(w, h, (140, 110), patch, (90, 170)),
        );
        let at = |x: usize, y: usize| colour.factors()[y * colour.shape.width + x];
        let inside = at(210, 105);
        let far = at(50, 50);
        assert!(inside > OFFSET + 5.0, "the patch stands out: {inside}");
        assert_eq!(far, OFFSET, "far from the patch nothing changes: {far}");
    }

    #[test]
    fn rgb_bgr_and_nv12_of_the_same_picture_agree() {
        // A 64x32 picture: one colour, and another in a 16x8 block.
        let (w, h) = (64usize, 32usize);
        let (water, boat) = ([40u8, 90, 120], [200u8, 60, 40]);
        let mut rgb = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let inside = (24..40).contains(&x) && (8..16).contains(&y);
                rgb.extend(if inside { boat } else { water });
            }
        }
        let bgr: Vec<u8> = rgb.chunks(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
        let from_rgb = contrast_of(PixelFormat::Rgb24, w, h, &rgb);
        let from_bgr = contrast_of(PixelFormat::Bgr24, w, h, &bgr);
        assert_eq!(from_rgb.factors(), from_bgr.factors());
        // The same picture as NV12 with its chroma converted by BT.601 full range.
        let yuv = |[r, g, b]: [u8; 3]| {
            let [r, g, b] = [r, g, b].map(f32::from);
            let u = 128.0 - 0.168736 * r - 0.331264 * g + 0.5 * b;
            let v = 128.0 + 0.5 * r - 0.418688 * g - 0.081312 * b;
            (u.round() as u8, v.round() as u8)
        };
        let nv12 = nv12(w, h, yuv(water), [12, 4, 20, 8], yuv(boat));
        let from_nv12 = contrast_of(PixelFormat::Nv12, w, h, &nv12);
        // The contrasts themselves agree (the offset would hide a difference in them).
        for (a, b) in from_rgb.factors().iter().zip(from_nv12.factors()) {
            let (a, b) = (a - OFFSET, b - OFFSET);
            assert!((a - b).abs() < 0.05 * a.max(1.0), "{a} against {b}");
        }
        assert!(from_rgb.factors().iter().any(|&f| f > OFFSET + 1.0));
    }

    /// The stage's definition computed directly, point by point: the rounded block
    /// means of U and V (or of the RGB converted), the clamped window's mean, the
    /// distance over the rows' mean distance.
    fn reference_factors(
        format: PixelFormat,
        layout: &Layout,
        (input_width, input_height): (usize, usize),
        data: &[u8],
    ) -> Vec<f64> {
        let d = layout.downscale as usize;
        let (aw, ah) = (layout.analysis_width, layout.analysis_height);
        let (width, height) = (aw.div_ceil(2), ah.div_ceil(2));
        let mut chroma = vec![[0.0f64; 2]; width * height];
        for (i, point) in chroma.iter_mut().enumerate() {
            let (gx, gy) = (i % width, i / width);
            if format == PixelFormat::Rgb24 {
                let (x0, x1) = (gx * 2 * d, ((gx + 1) * 2 * d).min(aw * d));
                let (y0, y1) = (gy * 2 * d, ((gy + 1) * 2 * d).min(ah * d));
                let mut rgb = [0.0f64; 3];
                for y in y0..y1 {
                    for x in x0..x1 {
                        for (c, sum) in rgb.iter_mut().enumerate() {
                            *sum += data[(y * input_width + x) * 3 + c] as f64;
                        }
                    }
                }
                let [r, g, b] = rgb.map(|s| s as f32 / ((x1 - x0) * (y1 - y0)) as f32);
                let cb = to_steps(-0.168736 * r - 0.331264 * g + 0.5 * b);
                let cr = to_steps(0.5 * r - 0.418688 * g - 0.081312 * b);
                *point = [cb as f64, cr as f64];
            } else {
                // NV12: U and V interleaved after the luma plane; I420: U's plane, then V's.
                let (cols, rows) = ((aw * d).div_ceil(2), (ah * d).div_ceil(2));
                let (x0, x1) = (gx * d, ((gx + 1) * d).min(cols));
                let (y0, y1) = (gy * d, ((gy + 1) * d).min(rows));
                let chroma_plane = &data[input_width * input_height..];
                let quarter = input_width * input_height / 4;
                let sample = |x: usize, y: usize, c: usize| match format {
                    PixelFormat::Nv12 => chroma_plane[y * input_width + 2 * x + c],
                    _ => chroma_plane[c * quarter + y * input_width / 2 + x],
                };
                for (c, value) in point.iter_mut().enumerate() {
                    let mut sum = 0.0;
                    for y in y0..y1 {
                        for x in x0..x1 {
                            sum += sample(x, y, c) as f64;
                        }
                    }
                    let n = ((x1 - x0) * (y1 - y0)) as f64;
                    *value = (STEPS as f64 * sum / n).round() - 128.0 * STEPS as f64;
                }
            }
        }
        let window = |i: usize, len: usize| i.saturating_sub(RADIUS)..(i + RADIUS + 1).min(len);
        let mut distance = vec![0.0f64; width * height];
        for (i, out) in distance.iter_mut().enumerate() {
            let (gx, gy) = (i % width, i / width);
            let mut mean = [0.0f64; 2];
            let (cols, rows) = (window(gx, width), window(gy, height));
            for y in rows.clone() {
                for x in cols.clone() {
                    mean[0] += chroma[y * width + x][0];
                    mean[1] += chroma[y * width + x][1];
                }
            }
            let n = (cols.len() * rows.len()) as f64;
            let [dcb, dcr] = [0, 1].map(|c| chroma[i][c] - mean[c] / n);
            *out = (dcb * dcb + dcr * dcr).sqrt() / STEPS as f64;
        }
        let row_means: Vec<f64> = distance
            .chunks(width)
            .map(|row| row.iter().sum::<f64>() / width as f64)
            .collect();
        (0..width * height)
            .map(|i| {
                let rows = &row_means[window(i / width, height)];
                let usual = rows.iter().sum::<f64>() / rows.len() as f64;
                OFFSET as f64 + distance[i] / (usual + FLAT as f64)
            })
            .collect()
    }

    #[test]
    fn every_point_matches_the_definition_computed_directly() {
        // Sizes with a partial last block, grids narrower than one and two windows, the usual
        // downscales of 1, 2 and 4 and an odd one.
        let cases = [
            (160, 96, 1),
            (202, 122, 2),
            (396, 228, 4),
            (400, 226, 3),
            (64, 48, 1),
            (24, 16, 1),
        ];
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut random = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for (width, height, downscale) in cases {
            for format in [PixelFormat::Nv12, PixelFormat::I420, PixelFormat::Rgb24] {
                let mut config = Config::new(width, height, format);
                config.downscale = downscale;
                (config.grid_cols, config.grid_rows) = (4, 4);
                let layout = config.layout().unwrap();
                let bytes = match format {
                    PixelFormat::Rgb24 => width * height * 3,
                    _ => width * height * 3 / 2,
                } as usize;
                // Smooth water with a little noise, and a few blocks of other colours.
                let data: Vec<u8> = (0..bytes)
                    .map(|i| {
                        let x = i % width as usize;
                        let noise = (random() % 24) as usize;
                        let block = if (x / 23).is_multiple_of(5) { 90 } else { 0 };
                        (100 + noise + block) as u8
                    })
                    .collect();
                let mut colour = ColorContrastMap::new(format, &layout, 1).unwrap();
                let frame = FrameView::packed(format, width, height, &data).unwrap();
                let mut map = vec![1.0f32; layout.analysis_pixels()];
                colour.apply(&frame, &mut map, &mut Pool::none(), CpuLevel::Portable);
                let size = (width as usize, height as usize);
                let expected = reference_factors(format, &layout, size, &data);
                assert_eq!(colour.factors().len(), expected.len());
                // Three threads, each its share of the rows, give the same bits.
                let mut shared = ColorContrastMap::new(format, &layout, 3).unwrap();
                let mut shared_map = vec![1.0f32; layout.analysis_pixels()];
                shared.apply(
                    &frame,
                    &mut shared_map,
                    &mut Pool::new(3).unwrap(),
                    CpuLevel::Portable,
                );
                let bits = |values: &[f32]| values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(shared.factors()), bits(colour.factors()));
                assert_eq!(bits(&shared_map), bits(&map));
                for (i, (&got, &want)) in colour.factors().iter().zip(&expected).enumerate() {
                    // The contrast, without the offset that would hide a difference.
                    let (got, want) = (got as f64 - OFFSET as f64, want - OFFSET as f64);
                    let close = (got - want).abs() <= 1e-4 * want.max(1.0);
                    assert!(
                        close,
                        "{width}x{height}/{downscale} {format:?} point {i}: {got} against {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn gray8_has_no_colour_and_leaves_the_map_alone() {
        let colour = contrast_of(PixelFormat::Gray8, 64, 32, &[77u8; 64 * 32]);
        assert!(!colour.is_active());
        assert!(colour.factors().is_empty());
    }
}
