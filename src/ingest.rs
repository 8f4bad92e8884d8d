//! Ingest: checks a frame against the configuration and turns it into the working
//! representation, an 8-bit luma plane at the analysis resolution (the input
//! averaged over `downscale x downscale` blocks).

use crate::config::{Config, Layout, PixelFormat};
use crate::error;
use crate::status::{code, try_alloc, Result};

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

    /// Checks the frame against the configuration: format, size, strides, plane lengths.
    pub fn check(&self, config: &Config) -> Result<()> {
        if self.format != config.format {
            return Err(error!(
                code::FRAME_MISMATCH,
                "frame format {:?} differs from the configured {:?}", self.format, config.format
            ));
        }
        if self.width != config.width || self.height != config.height {
            return Err(error!(
                code::FRAME_MISMATCH,
                "frame is {}x{}, the context was created for {}x{}",
                self.width,
                self.height,
                config.width,
                config.height
            ));
        }
        for plane in 0..self.format.plane_count() {
            let row_bytes = self.format.row_bytes(plane, self.width as usize);
            let rows = self.format.plane_rows(plane, self.height as usize);
            let stride = self.strides[plane];
            if stride < row_bytes {
                return Err(error!(
                    code::BAD_STRIDE,
                    "stride {stride} of plane {plane} is smaller than its row of {row_bytes} bytes"
                ));
            }
            let span = plane_span(stride, rows, row_bytes).ok_or_else(|| {
                error!(
                    code::BAD_STRIDE,
                    "plane {plane} with stride {stride} overflows memory"
                )
            })?;
            if span > isize::MAX as usize {
                return Err(error!(
                    code::BAD_STRIDE,
                    "plane {plane} spans more than isize::MAX"
                ));
            }
            if self.planes[plane].len() < span {
                return Err(error!(
                    code::BAD_STRIDE,
                    "plane {plane} holds {} bytes, {span} needed",
                    self.planes[plane].len()
                ));
            }
        }
        Ok(())
    }
}

/// Converts frames to analysis-resolution luma with buffers reserved up front.
pub struct Ingest {
    downscale: usize,
    analysis_width: usize,
    analysis_height: usize,
    /// Column sums of the `downscale` input rows of one analysis row (max 16 x 255).
    column_sums: Vec<u16>,
    /// One input row converted to luma (packed RGB/BGR formats only).
    luma_row: Vec<u8>,
}

impl Ingest {
    /// Reserves the scratch rows for the configuration.
    pub fn new(config: &Config, layout: &Layout) -> Result<Self> {
        let packed_rgb = matches!(config.format, PixelFormat::Rgb24 | PixelFormat::Bgr24);
        let used_width = layout.analysis_width * layout.downscale as usize;
        Ok(Self {
            downscale: layout.downscale as usize,
            analysis_width: layout.analysis_width,
            analysis_height: layout.analysis_height,
            column_sums: try_alloc(used_width, "ingest column sums")?,
            luma_row: try_alloc(
                if packed_rgb { config.width as usize } else { 0 },
                "ingest luma row",
            )?,
        })
    }

    /// Writes the frame's analysis luma into `out` (`analysis_width * analysis_height`).
    /// The frame must have passed [`FrameView::check`].
    #[inline(always)]
    pub fn run(&mut self, frame: &FrameView<'_>, out: &mut [u8]) {
        let (width, d) = (self.analysis_width, self.downscale);
        let used = width * d;
        let stride = frame.strides[0];
        let plane = frame.planes[0];
        let packed_rgb = matches!(frame.format, PixelFormat::Rgb24 | PixelFormat::Bgr24);
        for (out_y, out_row) in out
            .chunks_exact_mut(width)
            .take(self.analysis_height)
            .enumerate()
        {
            if d == 1 && !packed_rgb {
                let start = out_y * stride;
                out_row.copy_from_slice(&plane[start..start + width]);
                continue;
            }
            // Vertical sums of the d input rows (whole rows: vectorises), then block sums.
            for dy in 0..d {
                let start = (out_y * d + dy) * stride;
                let luma: &[u8] = match frame.format {
                    PixelFormat::Rgb24 => {
                        rgb_to_luma(&plane[start..], &mut self.luma_row, [0, 1, 2]);
                        &self.luma_row[..used]
                    }
                    PixelFormat::Bgr24 => {
                        rgb_to_luma(&plane[start..], &mut self.luma_row, [2, 1, 0]);
                        &self.luma_row[..used]
                    }
                    _ => &plane[start..start + used],
                };
                if dy == 0 {
                    for (sum, &v) in self.column_sums.iter_mut().zip(luma) {
                        *sum = v as u16;
                    }
                } else {
                    for (sum, &v) in self.column_sums.iter_mut().zip(luma) {
                        *sum += v as u16;
                    }
                }
            }
            block_means(&self.column_sums, d, out_row);
        }
    }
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

    fn ingest(config: &Config, frame: &FrameView<'_>) -> Vec<u8> {
        let layout = config.layout().unwrap();
        frame.check(config).unwrap();
        let mut ingest = Ingest::new(config, &layout).unwrap();
        let mut out = vec![0u8; layout.analysis_pixels()];
        ingest.run(frame, &mut out);
        out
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
        assert_eq!(frame.check(&cfg).unwrap_err().status, code::FRAME_MISMATCH);
        let mut frame = good;
        frame.format = PixelFormat::I420;
        assert_eq!(frame.check(&cfg).unwrap_err().status, code::FRAME_MISMATCH);
        let mut frame = good;
        frame.strides[1] = 7;
        assert_eq!(frame.check(&cfg).unwrap_err().status, code::BAD_STRIDE);
        let mut frame = good;
        frame.planes[0] = &data[..47];
        assert_eq!(frame.check(&cfg).unwrap_err().status, code::BAD_STRIDE);
        let mut frame = good;
        frame.strides[0] = usize::MAX / 2;
        assert_eq!(frame.check(&cfg).unwrap_err().status, code::BAD_STRIDE);
    }
}
