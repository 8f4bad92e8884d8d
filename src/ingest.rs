//! Ingest: checks a frame against the configuration and turns it into the working
//! representation at the analysis resolution (the input averaged over
//! `downscale x downscale` blocks): an 8-bit luma plane, or for an RGB model three
//! 8-bit planes, red, green and blue.
//!
//! Colour conventions: luma is BT.601 `(77 R + 150 G + 29 B + 128) >> 8` of RGB24 and
//! BGR24, and the Y plane of NV12 and I420 as it comes; RGB of NV12 and I420 is the
//! inverse of the same BT.601 full-range (JFIF) transform, from the analysis luma and
//! the chroma sample nearest each analysis pixel's block centre; RGB of GRAY8 is grey.

use crate::config::{Config, Layout, PixelFormat};
use crate::cpu::CpuLevel;
use crate::error;
use crate::error::{try_alloc, Result};
use crate::threads::{at_level, share, Disjoint, PerPart, Pool};
use core::ops::Range;

/// A borrowed input frame: planes with explicit strides, as the codec hands them over.
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    /// Pixel format of the planes.
    pub format: PixelFormat,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The planes the format uses (unused ones are empty).
    pub planes: [&'a [u8]; 3],
    /// Bytes from one row of a plane to the next.
    pub strides: [usize; 3],
    /// Capture time in microseconds (informational).
    pub timestamp_us: i64,
}

/// Bytes a plane must span: every row but the last at full stride, then one row.
pub fn plane_span(stride: usize, rows: usize, row_bytes: usize) -> Option<usize> {
    if rows == 0 {
        return Some(0);
    }
    stride.checked_mul(rows - 1)?.checked_add(row_bytes)
}

impl<'a> FrameView<'a> {
    /// A frame over tightly packed planes (stride = row bytes) cut from one buffer in
    /// the order the format stores them; `None` if the buffer is too short.
    pub fn packed(format: PixelFormat, width: u32, height: u32, data: &'a [u8]) -> Option<Self> {
        let mut planes: [&'a [u8]; 3] = [&[]; 3];
        let mut strides = [0usize; 3];
        let mut rest = data;
        for plane in 0..format.plane_count() {
            let row = format.row_bytes(plane, width as usize);
            let size = row * format.plane_rows(plane, height as usize);
            if rest.len() < size {
                return None;
            }
            let (head, tail) = rest.split_at(size);
            planes[plane] = head;
            strides[plane] = row;
            rest = tail;
        }
        Some(Self {
            format,
            width,
            height,
            planes,
            strides,
            timestamp_us: 0,
        })
    }

    /// Checks that a frame of this format and size is what `config` takes.
    pub fn check_size(format: PixelFormat, width: u32, height: u32, config: &Config) -> Result<()> {
        if format != config.format {
            return Err(error!(
                FrameMismatch,
                "frame format {:?} differs from the configured {:?}", format, config.format
            ));
        }
        if width != config.width || height != config.height {
            return Err(error!(
                FrameMismatch,
                "frame is {}x{}, the context was created for {}x{}",
                width,
                height,
                config.width,
                config.height
            ));
        }
        Ok(())
    }

    /// Checks the frame against the configuration: format, size, strides, plane lengths.
    pub fn check(&self, config: &Config) -> Result<()> {
        Self::check_size(self.format, self.width, self.height, config)?;
        for plane in 0..self.format.plane_count() {
            let row_bytes = self.format.row_bytes(plane, self.width as usize);
            let rows = self.format.plane_rows(plane, self.height as usize);
            let stride = self.strides[plane];
            if stride < row_bytes {
                return Err(error!(
                    BadStride,
                    "stride {stride} of plane {plane} is smaller than its row of {row_bytes} bytes"
                ));
            }
            let span = plane_span(stride, rows, row_bytes).ok_or_else(|| {
                error!(
                    BadStride,
                    "plane {plane} with stride {stride} overflows memory"
                )
            })?;
            if span > isize::MAX as usize {
                return Err(error!(
                    BadStride,
                    "plane {plane} spans more than isize::MAX"
                ));
            }
            if self.planes[plane].len() < span {
                return Err(error!(
                    BadStride,
                    "plane {plane} holds {} bytes, {span} needed",
                    self.planes[plane].len()
                ));
            }
        }
        Ok(())
    }
}

/// Converts frames to analysis-resolution luma or RGB with buffers reserved up front,
/// each thread of the pipeline's pool converting its own share of the rows.
pub struct Ingest {
    /// Planes written per frame: 1 (luma) or 3 (red, green, blue).
    channels: usize,
    downscale: usize,
    analysis_width: usize,
    analysis_height: usize,
    /// Each thread's scratch rows.
    scratch: PerPart<Scratch>,
}

/// One thread's scratch rows.
struct Scratch {
    /// Column sums of the `downscale` input rows of one analysis row (max 16 x 255).
    column_sums: Vec<u16>,
    /// One input row converted to luma (packed RGB/BGR formats only).
    luma_row: Vec<u8>,
    /// Column sums of green and blue (RGB output from packed RGB/BGR only; red uses
    /// `column_sums`).
    green_sums: Vec<u16>,
    blue_sums: Vec<u16>,
}

/// Analysis rows fewer than this per thread are converted by fewer threads.
const MIN_ROWS_PER_PART: usize = 16;

impl Ingest {
    /// Reserves the scratch rows for the configuration, writing `channels` planes per
    /// frame (1: luma, 3: red, green, blue), for up to `threads` threads.
    pub fn new(config: &Config, layout: &Layout, channels: usize, threads: usize) -> Result<Self> {
        let packed_rgb = matches!(config.format, PixelFormat::Rgb24 | PixelFormat::Bgr24);
        let used_width = layout.analysis_width * layout.downscale as usize;
        let rgb_sums = if packed_rgb && channels == 3 {
            used_width
        } else {
            0
        };
        let scratch = PerPart::new(threads.max(1), || {
            Ok(Scratch {
                column_sums: try_alloc(used_width, "ingest column sums")?,
                luma_row: try_alloc(
                    if packed_rgb { config.width as usize } else { 0 },
                    "ingest luma row",
                )?,
                green_sums: try_alloc(rgb_sums, "ingest column sums")?,
                blue_sums: try_alloc(rgb_sums, "ingest column sums")?,
            })
        })?;
        Ok(Self {
            channels: if channels == 3 { 3 } else { 1 },
            downscale: layout.downscale as usize,
            analysis_width: layout.analysis_width,
            analysis_height: layout.analysis_height,
            scratch,
        })
    }

    /// Writes the frame's analysis planes into `out`: its luma, or its red, green and
    /// blue planes one after the other, each `analysis_width * analysis_height`. The
    /// frame must have passed [`FrameView::check`]. The rows are shared by `pool`'s
    /// threads, compiled for `cpu`.
    #[inline(always)]
    pub fn run(&mut self, frame: &FrameView<'_>, out: &mut [u8], pool: &mut Pool, cpu: CpuLevel) {
        let (width, height) = (self.analysis_width, self.analysis_height);
        let pixels = width * height;
        let parts = pool
            .threads()
            .min(self.scratch.len())
            .min(height / MIN_ROWS_PER_PART)
            .max(1);
        let out = Disjoint::new(&mut out[..self.channels * pixels]);
        let this = &*self;
        pool.run(parts, &|part| {
            at_level(
                cpu,
                #[inline(always)]
                || {
                    let rows = share(height, parts, part);
                    // SAFETY: each part has its own scratch rows and writes its own rows of
                    // each plane.
                    let scratch = unsafe { this.scratch.get(part) };
                    let plane = |c: usize| {
                        let first = c * pixels + rows.start * width;
                        unsafe { out.range(first..first + rows.len() * width) }
                    };
                    if this.channels == 1 {
                        let out_rows = plane(0).chunks_exact_mut(width);
                        for (out_y, out_row) in rows.clone().zip(out_rows) {
                            this.luma_row(frame, out_y, scratch, out_row);
                        }
                    } else {
                        this.rgb_rows(frame, rows.clone(), scratch, [plane(0), plane(1), plane(2)]);
                    }
                },
            )
        });
    }

    /// Writes analysis rows `rows` of the red, green and blue planes (`out`, those rows
    /// only).
    #[inline(always)]
    fn rgb_rows(
        &self,
        frame: &FrameView<'_>,
        rows: Range<usize>,
        scratch: &mut Scratch,
        out: [&mut [u8]; 3],
    ) {
        match frame.format {
            PixelFormat::Rgb24 => self.packed_rgb(frame, [0, 1, 2], rows, scratch, out),
            PixelFormat::Bgr24 => self.packed_rgb(frame, [2, 1, 0], rows, scratch, out),
            // Row by row: the analysis luma, then (in the same pass) its colour.
            PixelFormat::Gray8 | PixelFormat::Nv12 | PixelFormat::I420 => {
                let out_rows = rows_of_planes(out, self.analysis_width, rows.len());
                for (out_y, [r, g, b]) in rows.zip(out_rows) {
                    self.luma_row(frame, out_y, scratch, r);
                    if frame.format == PixelFormat::Gray8 {
                        g.copy_from_slice(r);
                        b.copy_from_slice(r);
                    } else {
                        self.yuv_row_to_rgb(frame, out_y, [r, g, b]);
                    }
                }
            }
        }
    }

    /// Analysis rows `rows` of the red, green and blue planes of a packed RGB24 or
    /// BGR24 frame whose bytes `order` gives the offsets of R, G and B in.
    #[inline(always)]
    fn packed_rgb(
        &self,
        frame: &FrameView<'_>,
        order: [usize; 3],
        rows: Range<usize>,
        scratch: &mut Scratch,
        out: [&mut [u8]; 3],
    ) {
        let (width, d) = (self.analysis_width, self.downscale);
        let used = width * d;
        let (stride, plane) = (frame.strides[0], frame.planes[0]);
        let [ro, go, bo] = order;
        let out_rows = rows_of_planes(out, width, rows.len());
        for (out_y, [r, g, b]) in rows.zip(out_rows) {
            for dy in 0..d {
                let start = (out_y * d + dy) * stride;
                let pixels = plane[start..start + 3 * used].chunks_exact(3);
                let sums = scratch
                    .column_sums
                    .iter_mut()
                    .zip(scratch.green_sums.iter_mut())
                    .zip(scratch.blue_sums.iter_mut());
                for (((sr, sg), sb), px) in sums.zip(pixels) {
                    let keep = u16::from(dy > 0);
                    *sr = *sr * keep + px[ro] as u16;
                    *sg = *sg * keep + px[go] as u16;
                    *sb = *sb * keep + px[bo] as u16;
                }
            }
            block_means(&scratch.column_sums, d, r);
            block_means(&scratch.green_sums, d, g);
            block_means(&scratch.blue_sums, d, b);
        }
    }

    /// Turns analysis row `out_y` of luma in `out[0]` into red, green and blue (in place
    /// for red), with the chroma sample of NV12 or I420 nearest each block's centre.
    #[inline(always)]
    fn yuv_row_to_rgb(&self, frame: &FrameView<'_>, out_y: usize, out: [&mut [u8]; 3]) {
        let d = self.downscale;
        let chroma_cols = (frame.width as usize).div_ceil(2);
        let chroma_rows = (frame.height as usize).div_ceil(2);
        let nv12 = frame.format == PixelFormat::Nv12;
        let cy = ((out_y * d + d / 2) / 2).min(chroma_rows - 1);
        let [r, g, b] = out;
        for (x, ((r, g), b)) in r.iter_mut().zip(g.iter_mut()).zip(b.iter_mut()).enumerate() {
            let cx = ((x * d + d / 2) / 2).min(chroma_cols - 1);
            let (u, v) = if nv12 {
                let at = cy * frame.strides[1] + 2 * cx;
                (frame.planes[1][at], frame.planes[1][at + 1])
            } else {
                (
                    frame.planes[1][cy * frame.strides[1] + cx],
                    frame.planes[2][cy * frame.strides[2] + cx],
                )
            };
            [*r, *g, *b] = yuv_to_rgb(*r, u, v);
        }
    }

    /// Writes row `out_y` of the frame's analysis luma into `out_row`.
    #[inline(always)]
    fn luma_row(
        &self,
        frame: &FrameView<'_>,
        out_y: usize,
        scratch: &mut Scratch,
        out_row: &mut [u8],
    ) {
        let (width, d) = (self.analysis_width, self.downscale);
        let used = width * d;
        let stride = frame.strides[0];
        let plane = frame.planes[0];
        let packed_rgb = matches!(frame.format, PixelFormat::Rgb24 | PixelFormat::Bgr24);
        if d == 1 && !packed_rgb {
            let start = out_y * stride;
            out_row.copy_from_slice(&plane[start..start + width]);
            return;
        }
        // Vertical sums of the d input rows (whole rows: vectorises), then block sums.
        for dy in 0..d {
            let start = (out_y * d + dy) * stride;
            let luma: &[u8] = match frame.format {
                PixelFormat::Rgb24 => {
                    rgb_to_luma(&plane[start..], &mut scratch.luma_row, [0, 1, 2]);
                    &scratch.luma_row[..used]
                }
                PixelFormat::Bgr24 => {
                    rgb_to_luma(&plane[start..], &mut scratch.luma_row, [2, 1, 0]);
                    &scratch.luma_row[..used]
                }
                _ => &plane[start..start + used],
            };
            if dy == 0 {
                for (sum, &v) in scratch.column_sums.iter_mut().zip(luma) {
                    *sum = v as u16;
                }
            } else {
                for (sum, &v) in scratch.column_sums.iter_mut().zip(luma) {
                    *sum += v as u16;
                }
            }
        }
        block_means(&scratch.column_sums, d, out_row);
    }
}

/// The rows of three planes of `width` columns together, the first `rows` of them.
fn rows_of_planes(
    [red, green, blue]: [&mut [u8]; 3],
    width: usize,
    rows: usize,
) -> impl Iterator<Item = [&mut [u8]; 3]> {
    red.chunks_exact_mut(width)
        .zip(green.chunks_exact_mut(width))
        .zip(blue.chunks_exact_mut(width))
        .map(|((r, g), b)| [r, g, b])
        .take(rows)
}

/// `out[x]` = rounded mean of the `d x d` block whose column sums are
/// `column_sums[x d .. x d + d]`.
fn block_means(column_sums: &[u16], d: usize, out: &mut [u8]) {
    // In u16: a block sum is at most 16 * 16 * 255 + 128 < 65536 (downscale <= 16), and
    // u16 lanes vectorise twice as wide as u32 ones.
    fn fixed<const D: usize>(column_sums: &[u16], out: &mut [u8]) {
        let area = (D * D) as u16;
        for (dst, block) in out.iter_mut().zip(column_sums.chunks_exact(D)) {
            let block: &[u16; D] = block.try_into().unwrap();
            let sum: u16 = block.iter().sum();
            *dst = ((sum + area / 2) / area) as u8;
        }
    }
    match d {
        1 => out
            .iter_mut()
            .zip(column_sums)
            .for_each(|(dst, &v)| *dst = v as u8),
        2 => fixed::<2>(column_sums, out),
        3 => fixed::<3>(column_sums, out),
        4 => fixed::<4>(column_sums, out),
        _ => {
            let area = (d * d) as u32;
            for (dst, block) in out.iter_mut().zip(column_sums.chunks_exact(d)) {
                let sum: u32 = block.iter().map(|&v| v as u32).sum();
                *dst = ((sum + area / 2) / area) as u8;
            }
        }
    }
}

/// BT.601 full-range (JFIF) RGB of a luma and chroma sample, the inverse of
/// [`rgb_to_luma`]'s weights: `R = Y + 1.402 V'`, `G = Y - 0.344 U' - 0.714 V'`,
/// `B = Y + 1.772 U'` with `U' = U - 128`, `V' = V - 128`, in 8.8 fixed point, clamped.
#[inline(always)]
fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let (y, u, v) = (y as i32 * 256 + 128, u as i32 - 128, v as i32 - 128);
    let clamp = |x: i32| (x >> 8).clamp(0, 255) as u8;
    [
        clamp(y + 359 * v),
        clamp(y - 88 * u - 183 * v),
        clamp(y + 454 * u),
    ]
}

/// BT.601 luma of packed 8-bit pixels; `order` gives the byte offsets of R, G and B.
fn rgb_to_luma(packed: &[u8], luma: &mut [u8], order: [usize; 3]) {
    let [r, g, b] = order;
    for (dst, px) in luma.iter_mut().zip(packed.chunks_exact(3)) {
        let value = 77 * px[r] as u32 + 150 * px[g] as u32 + 29 * px[b] as u32 + 128;
        *dst = (value >> 8) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ErrorKind;

    fn ingest_planes(config: &Config, frame: &FrameView<'_>, channels: usize) -> Vec<u8> {
        let layout = config.layout().unwrap();
        frame.check(config).unwrap();
        let mut ingest = Ingest::new(config, &layout, channels, 1).unwrap();
        let mut out = vec![0u8; channels * layout.analysis_pixels()];
        ingest.run(frame, &mut out, &mut Pool::none(), CpuLevel::Portable);
        // Three threads, each its share of the rows, write the same planes.
        let mut shared = Ingest::new(config, &layout, channels, 3).unwrap();
        let mut shared_out = vec![0u8; out.len()];
        shared.run(
            frame,
            &mut shared_out,
            &mut Pool::new(3).unwrap(),
            CpuLevel::Portable,
        );
        assert_eq!(shared_out, out);
        out
    }

    fn ingest(config: &Config, frame: &FrameView<'_>) -> Vec<u8> {
        ingest_planes(config, frame, 1)
    }

    #[test]
    fn rgb_planes_from_packed_formats_are_block_means_per_channel() {
        // 6x4 pixels, downscale 2 -> 3x2; channel c of pixel i is 7 i (c + 3) mod 256.
        let (w, h) = (6usize, 4usize);
        let value = |i: usize, c: usize| ((i * (c + 3) * 7) % 256) as u8;
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| [0, 1, 2].map(|c| value(i, c)))
            .collect();
        let bgr: Vec<u8> = (0..w * h)
            .flat_map(|i| [2, 1, 0].map(|c| value(i, c)))
            .collect();
        let mut expected = vec![0u8; 3 * 6];
        for c in 0..3 {
            for (y, x) in (0..2).flat_map(|y| (0..3).map(move |x| (y, x))) {
                let sum: u32 = (0..4)
                    .map(|k| value((2 * y + k / 2) * w + 2 * x + k % 2, c) as u32)
                    .sum();
                expected[c * 6 + y * 3 + x] = ((sum + 2) / 4) as u8;
            }
        }
        for (format, data) in [(PixelFormat::Rgb24, &rgb), (PixelFormat::Bgr24, &bgr)] {
            let mut cfg = config(6, 4, format, 2);
            cfg.grid_cols = 3;
            cfg.grid_rows = 2;
            let frame = FrameView::packed(format, 6, 4, data).unwrap();
            assert_eq!(ingest_planes(&cfg, &frame, 3), expected, "{format:?}");
        }
        // Downscale 1: the planes are the channels themselves.
        let frame = FrameView::packed(PixelFormat::Rgb24, 6, 4, &rgb).unwrap();
        let planes = ingest_planes(&config(6, 4, PixelFormat::Rgb24, 1), &frame, 3);
        for (i, c) in (0..w * h).flat_map(|i| (0..3).map(move |c| (i, c))) {
            assert_eq!(planes[c * w * h + i], value(i, c));
        }
    }

    #[test]
    fn rgb_planes_from_yuv_and_gray_invert_the_bt601_luma() {
        let (w, h) = (8usize, 4usize);
        // Grey (chroma 128) is R = G = B = Y; GRAY8 gives three copies of its plane.
        let luma: Vec<u8> = (0..w * h).map(|i| (i * 7) as u8).collect();
        let gray = FrameView::packed(PixelFormat::Gray8, 8, 4, &luma).unwrap();
        let planes = ingest_planes(&config(8, 4, PixelFormat::Gray8, 1), &gray, 3);
        assert_eq!(planes, luma.repeat(3));
        // A colour: YUV of (200, 120, 40) in full-range BT.601 comes back within a level.
        let (r, g, b) = (200.0f32, 120.0, 40.0);
        let y = 0.299 * r + 0.587 * g + 0.114 * b;
        let u = (b - y) / 1.772 + 128.0;
        let v = (r - y) / 1.402 + 128.0;
        let (y, u, v) = (y.round() as u8, u.round() as u8, v.round() as u8);
        let mut nv12 = vec![y; w * h];
        nv12.extend([u, v].repeat(w * h / 4));
        let mut i420 = vec![y; w * h];
        i420.extend(vec![u; w * h / 4]);
        i420.extend(vec![v; w * h / 4]);
        for (format, data) in [(PixelFormat::Nv12, &nv12), (PixelFormat::I420, &i420)] {
            let frame = FrameView::packed(format, 8, 4, data).unwrap();
            for d in [1, 2] {
                let mut cfg = config(8, 4, format, d);
                cfg.grid_cols = 2;
                cfg.grid_rows = 2;
                let planes = ingest_planes(&cfg, &frame, 3);
                let pixels = w * h / (d * d) as usize;
                for (c, want) in [r, g, b].into_iter().enumerate() {
                    let plane = &planes[c * pixels..(c + 1) * pixels];
                    assert!(
                        plane.iter().all(|&p| (p as f32 - want).abs() <= 1.5),
                        "{format:?} d={d} channel {c}: {plane:?} vs {want}"
                    );
                }
            }
        }
    }

    /// Frames tall enough for three threads to share the rows: every format, luma and
    /// RGB planes, with and without downscaling (`ingest_planes` checks one thread
    /// against three).
    #[test]
    fn threads_sharing_the_rows_write_the_same_planes() {
        let (w, h) = (96u32, 100u32);
        let bytes = |n: usize| (0..n).map(|i| ((i * 7919) >> 3) as u8).collect::<Vec<u8>>();
        for format in [
            PixelFormat::Gray8,
            PixelFormat::Rgb24,
            PixelFormat::Bgr24,
            PixelFormat::Nv12,
            PixelFormat::I420,
        ] {
            let size: usize = (0..format.plane_count())
                .map(|p| format.row_bytes(p, w as usize) * format.plane_rows(p, h as usize))
                .sum();
            let data = bytes(size);
            let frame = FrameView::packed(format, w, h, &data).unwrap();
            for downscale in [1, 2] {
                let config = config(w, h, format, downscale);
                for channels in [1, 3] {
                    let planes = ingest_planes(&config, &frame, channels);
                    assert!(planes.iter().any(|&v| v != planes[0]), "{format:?}");
                }
            }
        }
    }

    fn config(width: u32, height: u32, format: PixelFormat, downscale: u32) -> Config {
        let mut config = Config::new(width, height, format);
        config.downscale = downscale;
        config.grid_cols = 2;
        config.grid_rows = 2;
        config
    }

    #[test]
    fn all_formats_give_the_same_luma_for_gray_content() {
        let (w, h) = (8usize, 6usize);
        let luma: Vec<u8> = (0..w * h).map(|i| (i * 5) as u8).collect();
        let gray = ingest(
            &config(8, 6, PixelFormat::Gray8, 1),
            &FrameView::packed(PixelFormat::Gray8, 8, 6, &luma).unwrap(),
        );
        assert_eq!(gray, luma);
        // Gray pixels in RGB and BGR: every channel equals the luma.
        let rgb: Vec<u8> = luma.iter().flat_map(|&v| [v, v, v]).collect();
        for format in [PixelFormat::Rgb24, PixelFormat::Bgr24] {
            let out = ingest(
                &config(8, 6, format, 1),
                &FrameView::packed(format, 8, 6, &rgb).unwrap(),
            );
            assert_eq!(out, luma, "{format:?}");
        }
        // 4:2:0 formats: luma plane then neutral chroma.
        let mut yuv = luma.clone();
        yuv.extend(std::iter::repeat_n(128u8, w * h / 2));
        for format in [PixelFormat::Nv12, PixelFormat::I420] {
            let out = ingest(
                &config(8, 6, format, 1),
                &FrameView::packed(format, 8, 6, &yuv).unwrap(),
            );
            assert_eq!(out, luma, "{format:?}");
        }
    }

    #[test]
    fn rgb_and_bgr_weigh_channels_by_bt601() {
        let red = [255u8, 0, 0].repeat(16);
        let out = ingest(
            &config(4, 4, PixelFormat::Rgb24, 1),
            &FrameView::packed(PixelFormat::Rgb24, 4, 4, &red).unwrap(),
        );
        assert!(out.iter().all(|&v| v == 77), "{out:?}");
        let out = ingest(
            &config(4, 4, PixelFormat::Bgr24, 1),
            &FrameView::packed(PixelFormat::Bgr24, 4, 4, &red).unwrap(),
        );
        assert!(out.iter().all(|&v| v == 29), "{out:?}");
    }

    #[test]
    fn strides_with_padding_are_honoured() {
        // 4x2 gray image in rows of 7 bytes; padding bytes are 255 and must not leak in.
        let data = [1, 2, 3, 4, 255, 255, 255, 5, 6, 7, 8];
        let frame = FrameView {
            format: PixelFormat::Gray8,
            width: 4,
            height: 2,
            planes: [&data, &[], &[]],
            strides: [7, 0, 0],
            timestamp_us: 0,
        };
        let out = ingest(&config(4, 2, PixelFormat::Gray8, 1), &frame);
        assert_eq!(out, [1, 2, 3, 4, 5, 6, 7, 8]);
    }

    #[test]
    fn downscale_averages_blocks_and_drops_remainder() {
        // 9x6 frame, downscale 2 -> 4x3; column 8 is a remainder and is ignored.
        let (w, h) = (9usize, 6usize);
        let data: Vec<u8> = (0..w * h)
            .map(|i| if i % w == 8 { 255 } else { (i % w) as u8 * 10 })
            .collect();
        let mut cfg = config(9, 6, PixelFormat::Gray8, 2);
        cfg.grid_cols = 4;
        cfg.grid_rows = 3;
        let out = ingest(
            &cfg,
            &FrameView::packed(PixelFormat::Gray8, 9, 6, &data).unwrap(),
        );
        assert_eq!(out.len(), 12);
        // Block (0,0) holds 0,10 twice -> 5; block 3 holds 60,70 -> 65.
        assert_eq!(&out[..4], &[5, 25, 45, 65]);
        for d in [3u32, 4, 5] {
            let size = 20 * d;
            let data = vec![77u8; (size * size) as usize];
            let mut cfg = config(size, size, PixelFormat::Gray8, d);
            cfg.grid_cols = 4;
            cfg.grid_rows = 4;
            let out = ingest(
                &cfg,
                &FrameView::packed(PixelFormat::Gray8, size, size, &data).unwrap(),
            );
            assert!(out.iter().all(|&v| v == 77), "d={d}");
        }
    }

    #[test]
    fn check_rejects_bad_frames() {
        let cfg = config(8, 6, PixelFormat::Nv12, 1);
        let data = vec![0u8; 8 * 6 * 3 / 2];
        let good = FrameView::packed(PixelFormat::Nv12, 8, 6, &data).unwrap();
        good.check(&cfg).unwrap();

        let mut frame = good;
        frame.width = 10;
        assert_eq!(
            frame.check(&cfg).unwrap_err().kind,
            ErrorKind::FrameMismatch
        );
        let mut frame = good;
        frame.format = PixelFormat::I420;
        assert_eq!(
            frame.check(&cfg).unwrap_err().kind,
            ErrorKind::FrameMismatch
        );
        let mut frame = good;
        frame.strides[1] = 7;
        assert_eq!(frame.check(&cfg).unwrap_err().kind, ErrorKind::BadStride);
        let mut frame = good;
        frame.planes[0] = &data[..47];
        assert_eq!(frame.check(&cfg).unwrap_err().kind, ErrorKind::BadStride);
        let mut frame = good;
        frame.strides[0] = usize::MAX / 2;
        assert_eq!(frame.check(&cfg).unwrap_err().kind, ErrorKind::BadStride);
    }
}
