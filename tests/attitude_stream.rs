//! The attitude stream and the adapters through the C API: frames pushed without an
//! attitude take the stream's at their time, with the same horizon and rectangles as
//! that attitude passed with the frame; stale and missing attitudes turn the cutter
//! off and say so; bad samples change nothing. Also the region limit and the segment
//! map as a caller sees them.

mod common;

use common::*;
use core::ptr::{null, null_mut};
use maritime_roi::attitude::klv;
use maritime_roi::ffi::*;

const W: u32 = 320;
const H: u32 = 180;
const FOCAL: f32 = 300.0;
/// 25 frames per second.
const FRAME_US: i64 = 40_000;

/// Frame `t` at its time, with sky noise above the middle row.
fn frame(t: u32) -> (TestFrame, i64) {
    let (mut luma, _) = sea_luma(W, H, t);
    for y in 0..H / 2 - 20 {
        for x in 0..W {
            luma[(y * W + x) as usize] = (hash(x, y, t) * 255.0) as u8;
        }
    }
    (pack(MROI_PIXEL_GRAY8, W, H, &luma), t as i64 * FRAME_US)
}

fn push_at(ctx: *mut mroi_context, f: &TestFrame, pts_us: i64, attitude: *const mroi_attitude) {
    let mut descriptor = f.descriptor();
    descriptor.timestamp_us = pts_us;
    let status = unsafe { mroi_push_frame(ctx, &descriptor, attitude) };
    assert_eq!(status, MROI_OK, "{}", last_error(ctx));
}

fn info(ctx: *const mroi_context) -> mroi_frame_info {
    let mut info = mroi_frame_info {
        struct_size: core::mem::size_of::<mroi_frame_info>() as u32,
        ..Default::default()
    };
    assert_eq!(unsafe { mroi_get_frame_info(ctx, &mut info) }, MROI_OK);
    info
}

fn horizon(ctx: *const mroi_context) -> Option<(f32, f32)> {
    let (mut left, mut right) = (0.0, 0.0);
    (unsafe { mroi_get_horizon(ctx, &mut left, &mut right) } == MROI_OK).then_some((left, right))
}

/// A sample from Z-Y-X angles in degrees, through the DJI adapter.
fn sample(pts_us: i64, pitch_deg: f32, roll_deg: f32, height_m: f32) -> mroi_attitude_sample {
    let mut out = mroi_attitude_sample::default();
    let status = unsafe {
        mroi_attitude_from_dji_gimbal(pts_us, pitch_deg, roll_deg, 0.0, height_m, &mut out)
    };
    assert_eq!(status, MROI_OK, "{}", last_error(null()));
    out
}

fn attitude(pitch_deg: f32, roll_deg: f32, height_m: f32) -> mroi_attitude {
    mroi_attitude {
        altitude_m: height_m,
        pitch_rad: pitch_deg.to_radians(),
        roll_rad: roll_deg.to_radians(),
        yaw_rad: 0.0,
    }
}

/// Both contexts' last frames have the same horizon (within 0.05 rows) and rectangles.
fn assert_same_horizon_and_rectangles(streamed: *const mroi_context, given: *const mroi_context) {
    let (l1, r1) = horizon(streamed).unwrap();
    let (l2, r2) = horizon(given).unwrap();
    assert!(
        (l1 - l2).abs() < 0.05 && (r1 - r2).abs() < 0.05,
        "{l1} {r1} vs {l2} {r2}"
    );
    let (a, b) = (rois(streamed), rois(given));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((x.x, x.y, x.width, x.height), (y.x, y.y, y.width, y.height));
    }
}

fn context() -> *mut mroi_context {
    let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF);
    cfg.focal_length_px = FOCAL;
    create(&cfg)
}

#[test]
fn frames_without_an_attitude_take_the_streams_and_match_it_passed_per_frame() {
    // Samples at 20 Hz, offset from the frames' 25 Hz; the camera pitches down and rolls.
    let pitch = |t_us: i64| -3.0 - 4.0 * (t_us as f32 / 1e6);
    let roll = |t_us: i64| 5.0 * (t_us as f32 / 1e6);
    let (streamed, given) = (context(), context());
    let mut pushed_until = -1;
    for t in 0..12u32 {
        let (f, pts) = frame(t);
        // The stream runs 50 ms ahead of the frames.
        while pushed_until < pts + 50_000 {
            pushed_until = if pushed_until < 0 {
                0
            } else {
                pushed_until + 50_000
            };
            let s = sample(pushed_until, pitch(pushed_until), roll(pushed_until), 30.0);
            assert_eq!(unsafe { mroi_push_attitude(streamed, &s) }, MROI_OK);
        }
        push_at(streamed, &f, pts, null());
        let i = info(streamed);
        assert_eq!(i.attitude_source, MROI_ATTITUDE_INTERPOLATED, "frame {t}");
        assert_eq!(i.pts_us, pts);
        assert!(i.attitude_age_us <= 25_000, "{i:?}");
        assert_eq!(i.horizon_known, 1);
        // The same attitude with the frame (interpolation of a steady turn is exact
        // to well under a pixel).
        let a = attitude(pitch(pts), roll(pts), 30.0);
        push_at(given, &f, pts, &a);
        assert_eq!(info(given).attitude_source, MROI_ATTITUDE_FRAME);
        assert_same_horizon_and_rectangles(streamed, given);
        assert_eq!(i.roi_count as usize, rois(streamed).len());
    }
    for mut ctx in [streamed, given] {
        unsafe { mroi_destroy(&mut ctx) };
    }
}

#[test]
fn a_stale_or_missing_attitude_turns_the_cutter_off_and_says_so() {
    let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF);
    cfg.focal_length_px = FOCAL;
    cfg.attitude_extrapolation_us = 60_000;
    let mut ctx = create(&cfg);
    let (f, _) = frame(0);
    // No samples, no attitude: none.
    push_at(ctx, &f, 0, null());
    assert_eq!(info(ctx).attitude_source, MROI_ATTITUDE_NONE);
    assert_eq!(info(ctx).attitude_age_us, -1);
    assert_eq!(horizon(ctx), None);
    for pts in [0, 50_000] {
        let s = sample(pts, -5.0, 0.0, 20.0);
        assert_eq!(unsafe { mroi_push_attitude(ctx, &s) }, MROI_OK);
    }
    // 50 ms past the last sample: extrapolated.
    push_at(ctx, &f, 100_000, null());
    let i = info(ctx);
    assert_eq!(
        (i.attitude_source, i.attitude_age_us),
        (MROI_ATTITUDE_EXTRAPOLATED, 50_000)
    );
    assert!(horizon(ctx).is_some());
    // 70 ms past it: stale, no horizon.
    push_at(ctx, &f, 120_000, null());
    let i = info(ctx);
    assert_eq!(
        (i.attitude_source, i.attitude_age_us),
        (MROI_ATTITUDE_STALE, 70_000)
    );
    assert_eq!((i.horizon_known, horizon(ctx)), (0, None));
    // An attitude with the frame still wins; one with NaN in it falls back to the stream.
    push_at(ctx, &f, 120_000, &attitude(-5.0, 0.0, 20.0));
    assert_eq!(info(ctx).attitude_source, MROI_ATTITUDE_FRAME);
    push_at(ctx, &f, 25_000, &attitude(f32::NAN, 0.0, 20.0));
    assert_eq!(info(ctx).attitude_source, MROI_ATTITUDE_INTERPOLATED);
    // A small struct_size is refused.
    let mut small = mroi_frame_info {
        struct_size: 8,
        ..Default::default()
    };
    assert_eq!(
        unsafe { mroi_get_frame_info(ctx, &mut small) },
        MROI_ERROR_STRUCT_SIZE
    );
    assert_eq!(
        unsafe { mroi_get_frame_info(ctx, null_mut()) },
        MROI_ERROR_NULL_POINTER
    );
    assert_eq!(
        unsafe { mroi_get_frame_info(null(), &mut small) },
        MROI_ERROR_NULL_POINTER
    );
    unsafe { mroi_destroy(&mut ctx) };
}

#[test]
fn bad_samples_are_refused_with_a_message_and_change_nothing() {
    let (mut ctx, mut twin) = (context(), context());
    for c in [ctx, twin] {
        for pts in [0, 40_000] {
            assert_eq!(
                unsafe { mroi_push_attitude(c, &sample(pts, -8.0, 3.0, 25.0)) },
                MROI_OK
            );
        }
    }
    let good = sample(80_000, -9.0, 3.0, 25.0);
    let mut bad = Vec::new();
    bad.push(("duplicate", sample(40_000, -9.0, 3.0, 25.0)));
    bad.push(("out of order", sample(20_000, -9.0, 3.0, 25.0)));
    let mut nan = good;
    nan.orientation[1] = f32::NAN;
    bad.push(("NaN", nan));
    let mut not_unit = good;
    not_unit.orientation = [0.5, 0.5, 0.0, 0.0];
    bad.push(("not unit", not_unit));
    let mut infinite = good;
    infinite.height_m = f32::NEG_INFINITY;
    bad.push(("infinite height", infinite));
    bad.push((
        "far future",
        sample(40_000 + MROI_ATTITUDE_MAX_LEAD_US + 1, -9.0, 3.0, 25.0),
    ));
    for (name, s) in &bad {
        assert_eq!(
            unsafe { mroi_push_attitude(ctx, s) },
            MROI_ERROR_INVALID_ARGUMENT,
            "{name}"
        );
        assert!(!last_error(ctx).is_empty(), "{name}");
    }
    assert_eq!(
        unsafe { mroi_push_attitude(ctx, null()) },
        MROI_ERROR_NULL_POINTER
    );
    assert_eq!(
        unsafe { mroi_push_attitude(null_mut(), &good) },
        MROI_ERROR_NULL_POINTER
    );
    // The refused samples left no trace: both contexts see the same frames alike.
    for c in [ctx, twin] {
        assert_eq!(unsafe { mroi_push_attitude(c, &good) }, MROI_OK);
    }
    for t in 0..6 {
        let (f, pts) = frame(t);
        push_at(ctx, &f, pts, null());
        push_at(twin, &f, pts, null());
        assert_eq!(info(ctx), info(twin));
        assert_eq!(horizon(ctx), horizon(twin));
    }
    unsafe { mroi_destroy(&mut ctx) };
    unsafe { mroi_destroy(&mut twin) };
}

#[test]
fn klv_packets_drive_the_stream_like_the_attitude_passed_per_frame() {
    let (streamed, given) = (context(), context());
    // Platform level, sensor looking 10 degrees down; 120 m above the sea.
    for t in 0..8u32 {
        let (f, pts) = frame(t);
        let elevation = -10.0 - t as f64;
        let mut packet = [0u8; 128];
        let n = klv::encode_attitude(
            1_700_000_000_000_000,
            0.0,
            0.0,
            0.0,
            elevation,
            120.0,
            &mut packet,
        )
        .unwrap();
        let (mut s, mut values) = (mroi_attitude_sample::default(), mroi_klv_values::default());
        let status =
            unsafe { mroi_attitude_from_klv(packet.as_ptr(), n, pts, &mut s, &mut values) };
        assert_eq!(status, MROI_OK, "{}", last_error(null()));
        assert_eq!(values.precision_time_us, 1_700_000_000_000_000);
        assert!((values.sensor_relative_elevation_deg - elevation).abs() < 1e-6);
        assert_eq!(unsafe { mroi_push_attitude(streamed, &s) }, MROI_OK);
        push_at(streamed, &f, pts, null());
        let a = attitude(elevation as f32, 0.0, values.sensor_true_altitude_m as f32);
        push_at(given, &f, pts, &a);
        assert_same_horizon_and_rectangles(streamed, given);
    }
    // A broken packet: refused, `out` untouched, a message for the thread.
    let mut packet = [0u8; 128];
    let n = klv::encode_attitude(0, 0.0, 0.0, 0.0, -10.0, 120.0, &mut packet).unwrap();
    packet[n - 1] ^= 1;
    let mut s = mroi_attitude_sample::default();
    let status = unsafe { mroi_attitude_from_klv(packet.as_ptr(), n, 0, &mut s, null_mut()) };
    assert_eq!(status, MROI_ERROR_INVALID_ARGUMENT);
    assert!(
        last_error(null()).contains("checksum"),
        "{}",
        last_error(null())
    );
    assert_eq!(s, mroi_attitude_sample::default());
    let status = unsafe { mroi_attitude_from_klv(null(), 10, 0, &mut s, null_mut()) };
    assert_eq!(status, MROI_ERROR_NULL_POINTER);
    for mut ctx in [streamed, given] {
        unsafe { mroi_destroy(&mut ctx) };
    }
}

#[test]
fn the_adapters_check_their_input() {
    let mut s = mroi_attitude_sample::default();
    let down = [0.70710677f32, 0.0, -0.70710677, 0.0];
    unsafe {
        assert_eq!(
            mroi_attitude_from_mavlink(0, 0.0, 0.0, 0.0, null(), 10.0, null_mut()),
            MROI_ERROR_NULL_POINTER
        );
        assert_eq!(
            mroi_attitude_from_mavlink(0, f32::NAN, 0.0, 0.0, null(), 10.0, &mut s),
            MROI_ERROR_INVALID_ARGUMENT
        );
        let two = [2.0f32, 0.0, 0.0, 0.0];
        assert_eq!(
            mroi_attitude_from_mavlink(0, 0.0, 0.0, 0.0, two.as_ptr(), 10.0, &mut s),
            MROI_ERROR_INVALID_ARGUMENT
        );
        assert_eq!(s, mroi_attitude_sample::default());
        assert_eq!(
            mroi_attitude_from_mavlink(7, 0.0, 0.0, 0.0, down.as_ptr(), 10.0, &mut s),
            MROI_OK
        );
        assert_eq!(s.pts_us, 7);
        assert!(
            (s.orientation[0] - down[0]).abs() < 1e-6 && (s.orientation[2] - down[2]).abs() < 1e-6
        );
        assert_eq!(
            mroi_attitude_from_mavlink_gimbal(0, null(), 0, 0.0, 10.0, &mut s),
            MROI_ERROR_NULL_POINTER
        );
        assert_eq!(
            mroi_attitude_from_mavlink_gimbal(0, down.as_ptr(), 0, f32::NAN, 10.0, &mut s),
            MROI_ERROR_INVALID_ARGUMENT
        );
        assert_eq!(
            mroi_attitude_from_mavlink_gimbal(
                0,
                down.as_ptr(),
                MROI_GIMBAL_YAW_IN_EARTH_FRAME,
                f32::NAN,
                10.0,
                &mut s
            ),
            MROI_OK
        );
        assert_eq!(
            mroi_attitude_from_dji_gimbal(0, -90.0, 0.0, f32::INFINITY, 10.0, &mut s),
            MROI_ERROR_INVALID_ARGUMENT
        );
    }
    assert!(!last_error(null()).is_empty());
}

/// Grid cells (48 x 27 over the frame) that the rectangles' union holds.
fn union_cells(rects: &[mroi_rect]) -> usize {
    let (cw, ch) = (W as f32 / 48.0, H as f32 / 27.0);
    let mut cells = 0;
    for row in 0..27 {
        for col in 0..48 {
            let (x, y) = ((col as f32 + 0.5) * cw, (row as f32 + 0.5) * ch);
            let inside = rects.iter().any(|r| {
                x >= r.x as f32
                    && x < (r.x + r.width as i32) as f32
                    && y >= r.y as f32
                    && y < (r.y + r.height as i32) as f32
            });
            cells += inside as usize;
        }
    }
    cells
}

#[test]
fn the_region_limit_covers_the_budget_with_at_most_that_many_rectangles() {
    for max_regions in [1u32, 4, 8] {
        let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF);
        cfg.bandwidth = 0.05;
        cfg.max_regions = max_regions;
        let mut limited = create(&cfg);
        for t in 0..8 {
            push(
                limited,
                &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0),
                None,
            );
            let rects = rois(limited);
            if t == 0 {
                continue;
            }
            assert!(
                !rects.is_empty() && rects.len() <= max_regions as usize,
                "{rects:?}"
            );
            // The union holds no more cells than the budget, round(0.05 * 1296) = 65.
            assert!(
                union_cells(&rects) <= 65,
                "{} cells: {rects:?}",
                union_cells(&rects)
            );
            for pair in rects.windows(2) {
                assert!(pair[0].score >= pair[1].score);
            }
        }
        // The moving square is inside the best rectangle.
        let (_, (bx, by, size)) = sea_luma(W, H, 7);
        let best = rois(limited)[0];
        let (bx, by, size) = (bx as i32, by as i32, size as i32);
        assert!(
            best.x <= bx && bx + size <= best.x + best.width as i32,
            "{best:?}"
        );
        assert!(
            best.y <= by && by + size <= best.y + best.height as i32,
            "{best:?}"
        );
        unsafe { mroi_destroy(&mut limited) };
    }
}

#[test]
fn the_segment_map_gives_at_most_eight_segments_with_zero_outside() {
    let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF);
    cfg.max_regions = 8;
    let mut ctx = create(&cfg);
    for t in 0..6 {
        push(
            ctx,
            &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0),
            None,
        );
    }
    let (cols, rows) = (W.div_ceil(64), H.div_ceil(64));
    let mut segments = vec![0xAAu8; (cols * rows) as usize];
    let mut seg_qp = [0i8; 8];
    let mut count = 0u32;
    let status = unsafe {
        mroi_get_segment_map(
            ctx,
            64,
            segments.as_mut_ptr(),
            cols,
            rows,
            -12,
            -4,
            8,
            seg_qp.as_mut_ptr(),
            &mut count,
        )
    };
    assert_eq!(status, MROI_OK, "{}", last_error(ctx));
    assert!((2..=8).contains(&count), "{count}");
    assert_eq!(seg_qp[0], 0);
    // Each block's offset through its segment equals the QP map's, to the nearest level.
    let mut map = vec![0i8; (cols * rows) as usize];
    assert_eq!(
        unsafe { mroi_get_qp_map(ctx, 64, map.as_mut_ptr(), cols, rows, -12, -4) },
        MROI_OK
    );
    for (segment, offset) in segments.iter().zip(&map) {
        assert!((*segment as u32) < count);
        let level = seg_qp[*segment as usize];
        assert_eq!(level == 0, *offset == 0);
        assert!((level - offset).abs() <= 1, "{level} vs {offset}");
    }
    // Bad arguments write nothing.
    let before = segments.clone();
    for (max_segments, c) in [(0u32, cols), (9, cols), (8, cols + 1)] {
        let status = unsafe {
            mroi_get_segment_map(
                ctx,
                64,
                segments.as_mut_ptr(),
                c,
                rows,
                -12,
                -4,
                max_segments,
                seg_qp.as_mut_ptr(),
                &mut count,
            )
        };
        assert_eq!(status, MROI_ERROR_INVALID_ARGUMENT);
    }
    let status = unsafe {
        mroi_get_segment_map(
            ctx,
            64,
            segments.as_mut_ptr(),
            cols,
            rows,
            -12,
            -4,
            8,
            null_mut(),
            &mut count,
        )
    };
    assert_eq!(status, MROI_ERROR_NULL_POINTER);
    assert_eq!(segments, before);
    unsafe { mroi_destroy(&mut ctx) };
}
