//! Encoder feed: the rectangles as a map of quantiser (QP) offsets, one per block of the
//! encoder's grid (H.264 macroblocks, HEVC CTUs, NVENC's QP-delta map, a hardware
//! encoder's block map), for encoders that take a map instead of a list of regions.

use crate::error;
use crate::error::Result;
use crate::merge::Rect;

/// Largest accepted block size, in input pixels.
pub const MAX_BLOCK_PX: u32 = 512;

/// Largest accepted offset magnitude: H.264's and HEVC's QP range is 0..51.
pub const MAX_QP_OFFSET: i8 = 51;

/// What a block grid covers and which offsets its rectangles get.
#[derive(Clone, Copy, Debug)]
pub struct QpMapSpec {
    /// Block size in input pixels (square blocks; the last column and row may be cut
    /// by the frame's edge).
    pub block_px: u32,
    /// Blocks per row of the map: `ceil(width / block_px)`.
    pub cols: u32,
    /// Block rows: `ceil(height / block_px)`.
    pub rows: u32,
    /// Offset of the blocks of the best rectangle (negative = better quality).
    pub best_offset: i8,
    /// Offset of the blocks of the weakest rectangle; rectangles between get offsets
    /// linear in their score between the two (equal values: one offset for all).
    pub weakest_offset: i8,
}

impl QpMapSpec {
    /// Checks the spec against a `width x height` frame; `map_len` is the caller's buffer.
    pub fn check(&self, frame_size: (u32, u32), map_len: usize) -> Result<()> {
        let block = self.block_px;
        if !(1..=MAX_BLOCK_PX).contains(&block) {
            return Err(error!(
                InvalidArgument,
                "block_px = {block} must be 1..={MAX_BLOCK_PX}"
            ));
        }
        let (cols, rows) = (frame_size.0.div_ceil(block), frame_size.1.div_ceil(block));
        if (self.cols, self.rows) != (cols, rows) {
            return Err(error!(
                InvalidArgument,
                "a {}x{} frame in {block}-pixel blocks is a {cols} x {rows} map, not {} x {}",
                frame_size.0,
                frame_size.1,
                self.cols,
                self.rows
            ));
        }
        for (name, offset) in [
            ("best_offset", self.best_offset),
            ("weakest_offset", self.weakest_offset),
        ] {
            if offset.unsigned_abs() > MAX_QP_OFFSET as u8 {
                return Err(error!(
                    InvalidArgument,
                    "{name} = {offset} must be -{MAX_QP_OFFSET}..={MAX_QP_OFFSET}"
                ));
            }
        }
        if map_len < cols as usize * rows as usize {
            return Err(error!(
                InvalidArgument,
                "the map holds {map_len} blocks, {cols} x {rows} are needed"
            ));
        }
        Ok(())
    }

    /// The offset of a rectangle scored `score` among rectangles scored `weakest..=best`.
    fn offset_for(&self, score: f32, weakest: f32, best: f32) -> i8 {
        let (strong, weak) = (f32::from(self.best_offset), f32::from(self.weakest_offset));
        let span = best - weakest;
        let t = if span > 0.0 && span.is_finite() {
            ((score - weakest) / span).clamp(0.0, 1.0)
        } else {
            1.0
        };
        (weak + t * (strong - weak)).round() as i8
    }
}

/// Writes the map (row-major, `spec.cols` per row, after [`QpMapSpec::check`]): every
/// block that a rectangle overlaps gets that rectangle's offset, the first (best)
/// rectangle that overlaps it winning, as for FFmpeg's `AVRegionOfInterest` list, and as
/// libx264 rounds a region out to whole macroblocks; every other block gets 0.
/// `rois` come best first ([`crate::Pipeline::rois`]).
pub fn write(rois: &[Rect], spec: &QpMapSpec, map: &mut [i8]) {
    let (cols, rows) = (spec.cols as usize, spec.rows as usize);
    let map = &mut map[..cols * rows];
    map.fill(0);
    let (Some(first), Some(last)) = (rois.first(), rois.last()) else {
        return;
    };
    let (best, weakest) = (first.score, last.score);
    let block = spec.block_px as usize;
    // Later rectangles first, so that the first one overlapping a block is written last.
    for rect in rois.iter().rev() {
        let offset = spec.offset_for(rect.score, weakest, best);
        let (x0, y0) = (rect.x.max(0) as usize, rect.y.max(0) as usize);
        let x1 = x0 + rect.width as usize;
        let y1 = y0 + rect.height as usize;
        let (c0, c1) = (x0 / block, x1.div_ceil(block).min(cols));
        let (r0, r1) = (y0 / block, y1.div_ceil(block).min(rows));
        for row in map.chunks_exact_mut(cols).take(r1).skip(r0) {
            for value in &mut row[c0.min(c1)..c1] {
                *value = offset;
            }
        }
    }
}

/// Most segments of a segment map (SVT-AV1's ROI map, AV1's segmentation: 8).
pub const MAX_SEGMENTS: u32 = 8;

/// Writes the map as segments (for SVT-AV1's ROI map and libvpx's segmentation, which
/// take a segment per block and a QP offset per segment): the offsets of [`write`],
/// each block given the segment of the nearest of at most `max_segments` levels
/// (segment 0 = offset 0, the blocks outside every rectangle; the others spread evenly
/// from the weakest to the best offset, and a rectangle's block takes the nearest of
/// those). Writes each segment's offset to
/// `seg_qp[..count]` and returns `count`. `max_segments` is 1..=[`MAX_SEGMENTS`],
/// `seg_qp` holds at least that many, `map` is checked by [`QpMapSpec::check`].
pub fn write_segments(
    rois: &[Rect],
    spec: &QpMapSpec,
    max_segments: u32,
    map: &mut [u8],
    seg_qp: &mut [i8],
) -> usize {
    let blocks = spec.cols as usize * spec.rows as usize;
    // The offsets first, in place (i8 and u8 share their layout).
    // SAFETY: same size and alignment; every bit pattern is valid for both.
    let offsets = unsafe { core::slice::from_raw_parts_mut(map.as_mut_ptr().cast::<i8>(), blocks) };
    write(rois, spec, offsets);
    let mut levels = [0i8; MAX_SEGMENTS as usize];
    let mut count = 1;
    let others = max_segments.clamp(1, MAX_SEGMENTS) as usize - 1;
    let (strong, weak) = (f32::from(spec.best_offset), f32::from(spec.weakest_offset));
    for k in 0..others {
        let t = if others == 1 {
            1.0
        } else {
            k as f32 / (others - 1) as f32
        };
        let level = (weak + t * (strong - weak)).round() as i8;
        if !levels[..count].contains(&level) {
            levels[count] = level;
            count += 1;
        }
    }
    // A rectangle's block never falls back to segment 0 (the background) while
    // another segment exists.
    for value in offsets.iter_mut() {
        let offset = *value;
        let segment = match offset {
            0 => 0,
            _ => (1..count)
                .min_by_key(|&s| (i16::from(levels[s]) - i16::from(offset)).abs())
                .unwrap_or(0),
        };
        *value = segment as i8;
    }
    seg_qp[..count].copy_from_slice(&levels[..count]);
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(x: i32, y: i32, width: u32, height: u32, score: f32) -> Rect {
        Rect {
            x,
            y,
            width,
            height,
            score,
        }
    }

    fn spec(block_px: u32, cols: u32, rows: u32, best: i8, weakest: i8) -> QpMapSpec {
        QpMapSpec {
            block_px,
            cols,
            rows,
            best_offset: best,
            weakest_offset: weakest,
        }
    }

    #[test]
    fn blocks_a_rectangle_overlaps_get_its_offset_rounded_out() {
        // 100 x 50 frame, 16-pixel blocks: 7 x 4 blocks (the last ones cut).
        let s = spec(16, 7, 4, -10, -10);
        s.check((100, 50), 28).unwrap();
        let mut map = [99i8; 28];
        // Columns 20..40 -> blocks 1..3 (16..48); rows 0..16 -> block row 0 only.
        write(&[rect(20, 0, 20, 16, 3.0)], &s, &mut map);
        for (index, &value) in map.iter().enumerate() {
            let (col, row) = (index % 7, index / 7);
            let inside = row == 0 && (1..3).contains(&col);
            assert_eq!(value, if inside { -10 } else { 0 }, "block {col},{row}");
        }
        // A rectangle on the frame's last pixels reaches the cut blocks.
        write(&[rect(96, 48, 4, 2, 1.0)], &s, &mut map);
        assert_eq!(map.iter().filter(|&&v| v != 0).count(), 1);
        assert_eq!(map[27], -10);
    }

    #[test]
    fn offsets_follow_the_scores_and_the_best_rectangle_wins_overlaps() {
        let s = spec(10, 4, 1, -12, -4);
        let mut map = [0i8; 4];
        // Best first; the second overlaps the first's block 1.
        let rois = [
            rect(0, 0, 20, 10, 8.0),
            rect(10, 0, 20, 10, 5.0),
            rect(30, 0, 10, 10, 2.0),
        ];
        write(&rois, &s, &mut map);
        // 5.0 lies half way between 2.0 and 8.0: -8.
        assert_eq!(map, [-12, -12, -8, -4]);
        // Equal offsets: one offset for all; no rectangle: all zero.
        write(&rois, &spec(10, 4, 1, -6, -6), &mut map);
        assert_eq!(map, [-6; 4]);
        write(&[], &s, &mut map);
        assert_eq!(map, [0; 4]);
    }

    #[test]
    fn segments_take_the_nearest_of_at_most_eight_levels_and_zero_is_segment_0() {
        // 64-pixel superblocks of a 256 x 64 frame: 4 blocks; three rectangles.
        let s = spec(64, 4, 1, -20, -4);
        let rois = [
            rect(0, 0, 64, 64, 9.0),
            rect(64, 0, 64, 64, 5.0),
            rect(128, 0, 64, 64, 1.0),
        ];
        let (mut map, mut seg_qp) = ([0u8; 4], [99i8; 8]);
        let count = write_segments(&rois, &s, 8, &mut map, &mut seg_qp);
        // Levels: 0, then -4 .. -20 in 7 steps.
        assert_eq!(count, 8);
        assert_eq!(seg_qp[0], 0);
        assert_eq!(seg_qp[1], -4);
        assert_eq!(seg_qp[7], -20);
        assert_eq!(map[3], 0, "outside every rectangle");
        assert_eq!(seg_qp[map[0] as usize], -20);
        assert_eq!(seg_qp[map[2] as usize], -4);
        assert_eq!(seg_qp[map[1] as usize], -12);
        // Two segments: background and the best offset for every rectangle.
        let count = write_segments(&rois, &s, 2, &mut map, &mut seg_qp);
        assert_eq!((count, &seg_qp[..2]), (2, &[0, -20][..]));
        assert_eq!(map, [1, 1, 1, 0]);
        // One segment: everything background.
        let count = write_segments(&rois, &s, 1, &mut map, &mut seg_qp);
        assert_eq!((count, map), (1, [0; 4]));
        // Equal offsets collapse to one level besides 0.
        let count = write_segments(&rois, &spec(64, 4, 1, -6, -6), 8, &mut map, &mut seg_qp);
        assert_eq!((count, &seg_qp[..2], map), (2, &[0, -6][..], [1, 1, 1, 0]));
    }

    #[test]
    fn bad_specs_are_rejected_with_the_reason() {
        let good = spec(16, 120, 68, -8, -4);
        good.check((1920, 1080), 120 * 68).unwrap();
        let cases = [
            (spec(0, 120, 68, -8, -4), 120 * 68, "block_px = 0"),
            (spec(1024, 2, 2, -8, -4), 4, "block_px = 1024"),
            (
                spec(16, 120, 67, -8, -4),
                120 * 68,
                "120 x 68 map, not 120 x 67",
            ),
            (
                spec(16, 121, 68, -8, -4),
                121 * 68,
                "120 x 68 map, not 121 x 68",
            ),
            (spec(16, 120, 68, -52, -4), 120 * 68, "best_offset = -52"),
            (spec(16, 120, 68, -8, 60), 120 * 68, "weakest_offset = 60"),
            (good, 120 * 68 - 1, "holds 8159 blocks"),
        ];
        for (bad, len, message) in cases {
            let err = bad.check((1920, 1080), len).unwrap_err();
            assert_eq!(err.kind, crate::error::ErrorKind::InvalidArgument);
            assert!(err.to_string().contains(message), "{err}");
        }
    }
}
