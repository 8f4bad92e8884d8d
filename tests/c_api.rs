//! The C API's behaviour as a C caller sees it: defaults, rectangles, bad input, and
//! that every rejected call leaves the context as if it had never happened.

mod common;

use common::*;
use core::ptr::{null, null_mut};
use maritime_roi::ffi::*;

const W: u32 = 320;
const H: u32 = 180;

#[test]
fn config_default_fills_every_documented_default() {
    let mut cfg = unsafe { core::mem::zeroed::<mroi_config>() };
    unsafe { mroi_config_default(&mut cfg) };
    assert_eq!(
        cfg.struct_size as usize,
        core::mem::size_of::<mroi_config>()
    );
    assert_eq!(
        (cfg.width, cfg.height, cfg.format, cfg.detector),
        (1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_FRAME_DIFF)
    );
    assert_eq!(
        (
            cfg.grid_cols,
            cfg.grid_rows,
            cfg.momentum,
            cfg.noise_passes,
            cfg.history
        ),
        (48, 27, 2, 3, 4)
    );
    assert_eq!(
        (
            cfg.bandwidth,
            cfg.max_rois,
            cfg.merge,
            cfg.downscale,
            cfg.align_px
        ),
        (0.05, 0, 0, 0, 0)
    );
    assert_eq!((cfg.focal_length_px, cfg.horizon_margin_px), (0.0, 0.0));
    assert_eq!(cfg.gmm_history, 500);
    assert_eq!((cfg.simd, cfg.threads), (MROI_SIMD_AUTO, 1));
    assert_eq!(cfg.whole_objects, 0);
    assert_eq!(cfg.local_contrast, MROI_LOCAL_CONTRAST_AUTO);
    unsafe { mroi_config_default(null_mut()) };
}

#[test]
fn whole_objects_spend_the_same_budget_on_distinct_cells() {
    for detector in DETECTORS {
        let mut picked = Vec::new();
        for whole_objects in [0, 5] {
            let mut cfg = config(W, H, MROI_PIXEL_GRAY8, detector);
            cfg.bandwidth = 0.02;
            cfg.whole_objects = whole_objects;
            let mut ctx = create(&cfg);
            for t in 0..8 {
                let (luma, _) = sea_luma(W, H, t);
                push(ctx, &pack(MROI_PIXEL_GRAY8, W, H, &luma), None);
            }
            let mut rects: Vec<(i32, i32, u32, u32)> = rois(ctx)
                .iter()
                .map(|r| (r.x, r.y, r.width, r.height))
                .collect();
            assert_eq!(
                rects.len(),
                26,
                "round(0.02 x 48 x 27) cells, detector {detector}"
            );
            rects.sort_unstable();
            rects.dedup();
            assert_eq!(rects.len(), 26, "no cell twice, detector {detector}");
            picked.push(rects);
            unsafe { mroi_destroy(&mut ctx) };
        }
        assert_ne!(
            picked[0], picked[1],
            "detector {detector}: another selection"
        );
    }
}

#[test]
fn every_detector_and_format_gives_round_p_cells_best_first_inside_the_frame() {
    for detector in DETECTORS {
        for format in FORMATS {
            let cfg = config(W, H, format, detector);
            let mut ctx = create(&cfg);
            for t in 0..8 {
                let (luma, _) = sea_luma(W, H, t);
                push(ctx, &pack(format, W, H, &luma), None);
            }
            let rects = rois(ctx);
            assert_eq!(rects.len(), 65, "detector {detector} format {format}");
            for pair in rects.windows(2) {
                assert!(pair[0].score >= pair[1].score);
            }
            for r in &rects {
                assert!(r.x >= 0 && r.y >= 0 && r.width > 0 && r.height > 0);
                assert!(r.x as u32 + r.width <= W && r.y as u32 + r.height <= H);
            }
            unsafe { mroi_destroy(&mut ctx) };
            assert!(ctx.is_null());
        }
    }
}

#[test]
fn frame_differencing_puts_the_moving_square_first() {
    let cfg = config(W, H, MROI_PIXEL_NV12, MROI_DETECTOR_FRAME_DIFF);
    let mut ctx = create(&cfg);
    let mut square = (0, 0, 0);
    for t in 0..6 {
        let (luma, b) = sea_luma(W, H, t);
        square = b;
        push(ctx, &pack(MROI_PIXEL_NV12, W, H, &luma), None);
    }
    let rects = rois(ctx);
    let (bx, by, size) = square;
    // The square is found: the proposals cover at least half of it ...
    let mut covered = 0;
    for y in by..by + size {
        for x in bx..bx + size {
            let inside = |r: &mroi_rect| {
                x >= r.x as u32
                    && x < r.x as u32 + r.width
                    && y >= r.y as u32
                    && y < r.y as u32 + r.height
            };
            covered += rects.iter().any(inside) as u32;
        }
    }
    assert!(
        covered * 2 >= size * size,
        "covered {covered} of {}",
        size * size
    );
    // ... and the best rectangle lies on it or on its trail (frame differencing and
    // momentum also light up where the square was).
    let best = rects[0];
    let near = (best.x as u32) < bx + 2 * size
        && bx < best.x as u32 + best.width + size
        && (best.y as u32) < by + 2 * size
        && by < best.y as u32 + best.height + size;
    assert!(near, "best {best:?}, square {square:?}");
    unsafe { mroi_destroy(&mut ctx) };
}

#[test]
fn warm_up_frames_give_no_rectangles() {
    for (detector, warm_up) in [
        (MROI_DETECTOR_FRAME_DIFF, 1),
        (MROI_DETECTOR_MEAN_FILTER, 4),
        (MROI_DETECTOR_GMM, 1),
    ] {
        let mut ctx = create(&config(W, H, MROI_PIXEL_GRAY8, detector));
        for t in 0..warm_up {
            push(
                ctx,
                &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0),
                None,
            );
            assert!(rois(ctx).is_empty(), "detector {detector} frame {t}");
        }
        push(
            ctx,
            &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, warm_up).0),
            None,
        );
        assert_eq!(rois(ctx).len(), 65);
        unsafe { mroi_destroy(&mut ctx) };
    }
}

#[test]
fn merging_and_max_rois_give_fewer_rectangles() {
    let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF);
    cfg.merge = 1;
    cfg.max_rois = 8;
    cfg.align_px = 16;
    let mut ctx = create(&cfg);
    for t in 0..4 {
        push(
            ctx,
            &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0),
            None,
        );
    }
    let rects = rois(ctx);
    assert!(!rects.is_empty() && rects.len() <= 8, "{}", rects.len());
    for r in &rects {
        assert_eq!(r.x % 16, 0);
        assert_eq!(r.y % 16, 0);
        assert!(r.x as u32 + r.width <= W && r.y as u32 + r.height <= H);
        assert!((r.x as u32 + r.width).is_multiple_of(16) || r.x as u32 + r.width == W);
    }
    unsafe { mroi_destroy(&mut ctx) };
}

/// A rectangle as bits: x, y, width, height, score.
type RectBits = (i32, i32, u32, u32, u32);

/// Every rectangle of every frame of a short clip (with a tilted horizon), as bits.
fn clip_rectangles(cfg: &mroi_config) -> Vec<Vec<RectBits>> {
    let mut ctx = create(cfg);
    let attitude = mroi_attitude {
        altitude_m: 0.0,
        pitch_rad: 0.0,
        roll_rad: 4f32.to_radians(),
        yaw_rad: f32::NAN,
    };
    let mut frames = Vec::new();
    for t in 0..10 {
        let (luma, _) = sea_luma(W, H, t);
        push(ctx, &pack(cfg.format, W, H, &luma), Some(&attitude));
        let rects = rois(ctx);
        let bits = rects
            .iter()
            .map(|r| (r.x, r.y, r.width, r.height, r.score.to_bits()));
        frames.push(bits.collect());
    }
    unsafe { mroi_destroy(&mut ctx) };
    frames
}

#[test]
fn simd_off_gives_the_same_rectangles_for_every_detector_and_format() {
    // The portable code paths (what a CPU without the vector units runs, e.g. a port
    // to the Xavier before its NEON is trusted) against the widest ones of this CPU.
    for detector in DETECTORS.into_iter().chain([MROI_DETECTOR_AUTOENCODER]) {
        for format in FORMATS {
            let mut cfg = config(W, H, format, detector);
            cfg.focal_length_px = 300.0;
            cfg.merge = u32::from(format % 2 == 0);
            let auto = clip_rectangles(&cfg);
            cfg.simd = MROI_SIMD_OFF;
            let off = clip_rectangles(&cfg);
            assert!(
                auto.iter().skip(5).all(|f| !f.is_empty()),
                "detector {detector}"
            );
            assert_eq!(auto, off, "detector {detector} format {format}");
        }
    }
}

#[test]
fn horizon_is_reported_and_rectangles_stay_below_it() {
    let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF);
    cfg.focal_length_px = 300.0;
    let mut ctx = create(&cfg);
    // Level camera rolled 5 degrees: sky above a line through the centre.
    let attitude = mroi_attitude {
        altitude_m: 0.0,
        pitch_rad: 0.0,
        roll_rad: 5f32.to_radians(),
        yaw_rad: f32::NAN,
    };
    for t in 0..4 {
        // Sky with strong changing error everywhere above the line.
        let (mut luma, _) = sea_luma(W, H, t);
        for y in 0..H / 2 - 20 {
            for x in 0..W {
                luma[(y * W + x) as usize] = (hash(x, y, t) * 255.0) as u8;
            }
        }
        push(ctx, &pack(MROI_PIXEL_GRAY8, W, H, &luma), Some(&attitude));
    }
    let (mut left, mut right) = (0.0f32, 0.0f32);
    assert_eq!(
        unsafe { mroi_get_horizon(ctx, &mut left, &mut right) },
        MROI_OK
    );
    let tilt = 5f32.to_radians().tan() * W as f32 / 2.0;
    assert!((left - (H as f32 / 2.0 + tilt)).abs() < 0.01, "{left}");
    assert!((right - (H as f32 / 2.0 - tilt)).abs() < 0.01, "{right}");
    let line = |x: f32| left + (right - left) * x / W as f32;
    for r in rois(ctx) {
        let top_left = line(r.x as f32);
        let top_right = line((r.x as u32 + r.width) as f32);
        assert!(
            r.y as f32 >= top_left.max(top_right) - 0.01,
            "{r:?} above the horizon"
        );
    }
    // Without attitude the cutter is off and the horizon unknown.
    push(
        ctx,
        &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, 9).0),
        None,
    );
    assert_eq!(
        unsafe { mroi_get_horizon(ctx, &mut left, &mut right) },
        MROI_ERROR_NO_HORIZON
    );
    let nan = mroi_attitude {
        altitude_m: f32::NAN,
        pitch_rad: 0.0,
        roll_rad: 0.0,
        yaw_rad: 0.0,
    };
    push(
        ctx,
        &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, 10).0),
        Some(&nan),
    );
    assert_eq!(
        unsafe { mroi_get_horizon(ctx, &mut left, &mut right) },
        MROI_ERROR_NO_HORIZON
    );
    assert!(!last_error(ctx).is_empty());
    unsafe { mroi_destroy(&mut ctx) };
}

fn create_status(cfg: &mroi_config) -> mroi_status {
    let mut ctx = null_mut();
    let status = unsafe { mroi_create(cfg, &mut ctx) };
    if status == MROI_OK {
        unsafe { mroi_destroy(&mut ctx) };
    } else {
        assert!(ctx.is_null(), "out written on failure");
        assert!(
            !last_error(null()).is_empty(),
            "no message for status {status}"
        );
    }
    status
}

#[test]
fn bad_configurations_are_rejected_with_a_message() {
    let good = config(W, H, MROI_PIXEL_NV12, MROI_DETECTOR_FRAME_DIFF);
    let mut out = null_mut();
    assert_eq!(
        unsafe { mroi_create(null(), &mut out) },
        MROI_ERROR_NULL_POINTER
    );
    assert_eq!(
        unsafe { mroi_create(&good, null_mut()) },
        MROI_ERROR_NULL_POINTER
    );
    type Case = (&'static str, fn(&mut mroi_config), mroi_status);
    let cases: &[Case] = &[
        (
            "struct_size 0",
            |c| c.struct_size = 0,
            MROI_ERROR_STRUCT_SIZE,
        ),
        (
            "struct_size too small",
            |c| c.struct_size -= 4,
            MROI_ERROR_STRUCT_SIZE,
        ),
        (
            "struct_size huge",
            |c| c.struct_size = 1 << 30,
            MROI_ERROR_STRUCT_SIZE,
        ),
        ("width 0", |c| c.width = 0, MROI_ERROR_INVALID_ARGUMENT),
        ("height 0", |c| c.height = 0, MROI_ERROR_INVALID_ARGUMENT),
        (
            "odd NV12 width",
            |c| c.width = 321,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "huge width",
            |c| c.width = 100_000,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "format out of range",
            |c| c.format = 99,
            MROI_ERROR_UNSUPPORTED,
        ),
        (
            "detector out of range",
            |c| c.detector = 77,
            MROI_ERROR_UNSUPPORTED,
        ),
        (
            "autoencoder, built-in model, other history",
            |c| {
                c.detector = MROI_DETECTOR_AUTOENCODER;
                c.history = 3;
            },
            MROI_ERROR_MODEL,
        ),
        ("threads 9", |c| c.threads = 9, MROI_ERROR_INVALID_ARGUMENT),
        (
            "simd out of range",
            |c| c.simd = 2,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "bandwidth NaN",
            |c| c.bandwidth = f32::NAN,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "bandwidth 0",
            |c| c.bandwidth = 0.0,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "bandwidth > 1",
            |c| c.bandwidth = 1.01,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "grid larger than analysis",
            |c| c.grid_cols = 400,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        ("grid 0", |c| c.grid_rows = 0, MROI_ERROR_INVALID_ARGUMENT),
        (
            "momentum 0",
            |c| c.momentum = 0,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "noise passes 9",
            |c| c.noise_passes = 9,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        ("history 0", |c| c.history = 0, MROI_ERROR_INVALID_ARGUMENT),
        ("merge 2", |c| c.merge = 2, MROI_ERROR_INVALID_ARGUMENT),
        (
            "calibrate 2",
            |c| c.calibrate = 2,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "scale_fit 2",
            |c| c.scale_fit = 2,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        ("motion 3", |c| c.motion = 3, MROI_ERROR_INVALID_ARGUMENT),
        (
            "color_contrast 3",
            |c| c.color_contrast = 3,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "local_contrast 3",
            |c| c.local_contrast = 3,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "whole_objects 101",
            |c| c.whole_objects = 101,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "focal inf",
            |c| c.focal_length_px = f32::INFINITY,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "focal negative",
            |c| c.focal_length_px = -3.0,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "margin NaN",
            |c| c.horizon_margin_px = f32::NAN,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "align too big",
            |c| c.align_px = 1024,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "reserved set",
            |c| c.reserved[MROI_CONFIG_RESERVED_WORDS - 1] = 1,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "downscale 17",
            |c| c.downscale = 17,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
        (
            "gmm history 0",
            |c| c.gmm_history = 0,
            MROI_ERROR_INVALID_ARGUMENT,
        ),
    ];
    for (name, mutate, expected) in cases {
        let mut cfg = good;
        mutate(&mut cfg);
        assert_eq!(
            create_status(&cfg),
            *expected,
            "{name}: {}",
            last_error(null())
        );
    }
    assert_eq!(create_status(&good), MROI_OK);
}

#[test]
fn a_larger_config_from_a_newer_header_is_accepted_when_its_tail_is_zero() {
    #[repr(C)]
    struct Newer {
        cfg: mroi_config,
        extra: [u64; 4],
    }
    let mut newer = Newer {
        cfg: config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_GMM),
        extra: [0; 4],
    };
    newer.cfg.struct_size = core::mem::size_of::<Newer>() as u32;
    assert_eq!(create_status(&newer.cfg), MROI_OK);
    newer.extra[2] = 5;
    assert_eq!(create_status(&newer.cfg), MROI_ERROR_STRUCT_SIZE);
}

/// A 320 x 180 frame `t` of sun glitter over the left half (grey 150 with a new fifth of
/// its pixels sparkling at 255 in every frame) and dark calm water right (grey 30 +- 2),
/// with a dim boat of 8 x 8 pixels (grey 75) moving right by 1 pixel a frame.
fn glitter_frame(t: u32) -> (Vec<u8>, (u32, u32)) {
    let (x0, y0) = (230 + t, 120);
    let mut luma = vec![0u8; (W * H) as usize];
    for y in 0..H {
        for x in 0..W {
            let noise = hash(x, y, t);
            luma[(y * W + x) as usize] = if x < W / 2 {
                if noise < 0.2 {
                    255
                } else {
                    150
                }
            } else if (x0..x0 + 8).contains(&x) && (y0..y0 + 8).contains(&y) {
                75
            } else {
                (28.0 + 4.0 * noise) as u8
            };
        }
    }
    (luma, (x0, y0))
}

#[test]
fn beside_sun_glitter_the_best_rectangle_is_on_the_boat() {
    for detector in [MROI_DETECTOR_FRAME_DIFF, MROI_DETECTOR_GMM] {
        let mut best_on_boat = Vec::new();
        for local_contrast in [MROI_LOCAL_CONTRAST_AUTO, MROI_LOCAL_CONTRAST_OFF] {
            let mut cfg = config(W, H, MROI_PIXEL_GRAY8, detector);
            cfg.local_contrast = local_contrast;
            cfg.bandwidth = 0.01;
            let mut ctx = create(&cfg);
            let mut on_boat = 0;
            for t in 0..12 {
                let (luma, (x0, y0)) = glitter_frame(t);
                push(ctx, &pack(MROI_PIXEL_GRAY8, W, H, &luma), None);
                let Some(best) = rois(ctx).first().copied() else {
                    continue;
                };
                let overlaps = best.x < (x0 + 8) as i32
                    && best.x + best.width as i32 > x0 as i32
                    && best.y < (y0 + 8) as i32
                    && best.y + best.height as i32 > y0 as i32;
                on_boat += overlaps as u32;
            }
            unsafe { mroi_destroy(&mut ctx) };
            best_on_boat.push(on_boat);
        }
        let name = if detector == MROI_DETECTOR_GMM {
            "gmm"
        } else {
            "frame_diff"
        };
        assert!(best_on_boat[0] >= 6, "{name}: {best_on_boat:?}");
        assert!(
            best_on_boat[1] < best_on_boat[0],
            "{name}: {best_on_boat:?}"
        );
    }
}

#[test]
fn a_config_of_version_0_2_is_read_with_the_defaults_of_the_fields_it_lacks() {
    // Version 0.2's struct: 136 bytes on 64-bit targets, ending with one reserved word
    // where `local_contrast` is now.
    let size_0_2 = (core::mem::offset_of!(mroi_config, local_contrast) + 4)
        .next_multiple_of(core::mem::align_of::<mroi_config>());
    #[cfg(target_pointer_width = "64")]
    assert_eq!(size_0_2, 136);
    let mut old = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_GMM);
    old.struct_size = size_0_2 as u32;
    // Bytes past its end are not the caller's: they are never read.
    old.reserved[3] = 9;
    assert_eq!(create_status(&old), MROI_OK, "{}", last_error(null()));
    // Any other smaller size is refused.
    old.struct_size = size_0_2 as u32 + 4;
    assert_eq!(create_status(&old), MROI_ERROR_STRUCT_SIZE);
}

/// Pushes the same clip into a reference context and into a context that also receives
/// a bad call after every good frame: both must give identical rectangles. The bad call
/// must be rejected on every frame once the detector is warm (frame 4 on), and on every
/// frame when `always_rejected`.
fn check_rejected(
    name: &str,
    always_rejected: bool,
    bad: impl Fn(*mut mroi_context, &TestFrame) -> mroi_status,
) {
    let format = MROI_PIXEL_I420;
    let mut cfg = config(W, H, format, MROI_DETECTOR_MEAN_FILTER);
    cfg.focal_length_px = 250.0;
    let attitude = mroi_attitude {
        altitude_m: 40.0,
        pitch_rad: -0.2,
        roll_rad: 0.05,
        yaw_rad: 0.0,
    };
    let mut reference = create(&cfg);
    let mut tested = create(&cfg);
    for t in 0..8 {
        let frame = pack(format, W, H, &sea_luma(W, H, t).0);
        push(reference, &frame, Some(&attitude));
        push(tested, &frame, Some(&attitude));
        let status = bad(tested, &frame);
        if always_rejected || t >= 4 {
            assert!(status < 0, "{name}: bad call accepted at frame {t}");
            assert!(!last_error(tested).is_empty(), "{name}: no message");
        }
        assert_eq!(rois(reference), rois(tested), "{name}: frame {t}");
        let (mut a, mut b, mut c, mut d) = (0.0, 0.0, 0.0, 0.0);
        unsafe {
            assert_eq!(mroi_get_horizon(reference, &mut a, &mut b), MROI_OK);
            assert_eq!(mroi_get_horizon(tested, &mut c, &mut d), MROI_OK);
        }
        assert_eq!((a, b), (c, d), "{name}: horizon at frame {t}");
    }
    unsafe {
        mroi_destroy(&mut reference);
        mroi_destroy(&mut tested);
    }
}

#[test]
fn rejected_frames_leave_the_context_unchanged() {
    let push_with = |ctx: *mut mroi_context, frame: mroi_frame, attitude: Option<mroi_attitude>| unsafe {
        mroi_push_frame(
            ctx,
            &frame,
            attitude.as_ref().map_or(null(), |a| a as *const _),
        )
    };
    check_rejected("NULL frame", true, |ctx, _| unsafe {
        mroi_push_frame(ctx, null(), null())
    });
    check_rejected("NULL plane", true, |ctx, f| {
        let mut d = f.descriptor();
        d.planes[2] = null();
        push_with(ctx, d, None)
    });
    check_rejected("stride below row", true, |ctx, f| {
        let mut d = f.descriptor();
        d.strides[0] = W - 1;
        push_with(ctx, d, None)
    });
    check_rejected("chroma stride below row", true, |ctx, f| {
        let mut d = f.descriptor();
        d.strides[1] = W / 2 - 1;
        push_with(ctx, d, None)
    });
    check_rejected("other size", true, |ctx, f| {
        let mut d = f.descriptor();
        d.width = W / 2;
        push_with(ctx, d, None)
    });
    check_rejected("other format", true, |ctx, f| {
        let mut d = f.descriptor();
        d.format = MROI_PIXEL_NV12;
        push_with(ctx, d, None)
    });
    check_rejected("format out of range", true, |ctx, f| {
        let mut d = f.descriptor();
        d.format = 1234;
        push_with(ctx, d, None)
    });
    for (name, attitude) in [
        (
            "altitude inf",
            mroi_attitude {
                altitude_m: f32::INFINITY,
                pitch_rad: 0.0,
                roll_rad: 0.0,
                yaw_rad: 0.0,
            },
        ),
        (
            "pitch -inf",
            mroi_attitude {
                altitude_m: 10.0,
                pitch_rad: f32::NEG_INFINITY,
                roll_rad: 0.0,
                yaw_rad: 0.0,
            },
        ),
        (
            "roll inf",
            mroi_attitude {
                altitude_m: 10.0,
                pitch_rad: 0.0,
                roll_rad: f32::INFINITY,
                yaw_rad: 0.0,
            },
        ),
        (
            "yaw inf",
            mroi_attitude {
                altitude_m: 10.0,
                pitch_rad: 0.0,
                roll_rad: 0.0,
                yaw_rad: f32::INFINITY,
            },
        ),
    ] {
        check_rejected(name, true, move |ctx, f| {
            push_with(ctx, f.descriptor(), Some(attitude))
        });
    }
    check_rejected("get_rois capacity 0", false, |ctx, _| {
        let mut count = 0;
        unsafe { mroi_get_rois(ctx, null_mut(), 0, &mut count) }
    });
    check_rejected("get_rois NULL count", true, |ctx, _| {
        let mut out = [mroi_rect::default(); 100];
        unsafe { mroi_get_rois(ctx, out.as_mut_ptr(), 100, null_mut()) }
    });
    check_rejected("get_horizon NULL", true, |ctx, _| unsafe {
        mroi_get_horizon(ctx, null_mut(), null_mut())
    });
}

#[test]
fn small_capacity_reports_the_needed_count_and_writes_nothing() {
    let mut ctx = create(&config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF));
    for t in 0..3 {
        push(
            ctx,
            &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0),
            None,
        );
    }
    let sentinel = mroi_rect {
        x: -7,
        y: -7,
        width: 7,
        height: 7,
        score: -7.0,
    };
    let mut out = [sentinel; 10];
    let mut count = 0;
    assert_eq!(
        unsafe { mroi_get_rois(ctx, out.as_mut_ptr(), 10, &mut count) },
        MROI_ERROR_CAPACITY
    );
    assert_eq!(count, 65);
    assert!(out.iter().all(|r| *r == sentinel));
    let mut count = 99;
    assert_eq!(
        unsafe { mroi_get_rois(ctx, null_mut(), 65, &mut count) },
        MROI_ERROR_NULL_POINTER
    );
    assert_eq!(count, 99);
    unsafe { mroi_destroy(&mut ctx) };
}

#[test]
fn null_contexts_and_double_destroy_are_safe() {
    let frame = pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, 0).0).descriptor();
    let mut count = 0;
    let (mut a, mut b) = (0.0, 0.0);
    unsafe {
        assert_eq!(
            mroi_push_frame(null_mut(), &frame, null()),
            MROI_ERROR_NULL_POINTER
        );
        assert_eq!(
            mroi_get_rois(null(), null_mut(), 0, &mut count),
            MROI_ERROR_NULL_POINTER
        );
        assert_eq!(
            mroi_get_horizon(null(), &mut a, &mut b),
            MROI_ERROR_NULL_POINTER
        );
        let mut ctx = create(&config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_GMM));
        mroi_destroy(&mut ctx);
        mroi_destroy(&mut ctx);
        mroi_destroy(null_mut());
        assert!(ctx.is_null());
        // Status strings are static and never NULL, also for unknown codes.
        for status in -20..5 {
            assert!(!mroi_status_str(status).is_null());
        }
        assert_eq!(mroi_version(), MROI_VERSION);
    }
}

/// The QP map the test computes itself: for every 16-pixel block, the offset of the first
/// rectangle that overlaps it (`offsets[i]` for rectangle i), 0 where none does.
fn expected_qp_map(rects: &[mroi_rect], offsets: &[i8], block: u32) -> Vec<i8> {
    let (cols, rows) = (W.div_ceil(block), H.div_ceil(block));
    let mut map = vec![0i8; (cols * rows) as usize];
    for row in 0..rows {
        for col in 0..cols {
            let (bx0, by0) = (col * block, row * block);
            let (bx1, by1) = (bx0 + block, by0 + block);
            let first = rects.iter().position(|r| {
                let (x, y) = (r.x as u32, r.y as u32);
                x < bx1 && bx0 < x + r.width && y < by1 && by0 < y + r.height
            });
            if let Some(index) = first {
                map[(row * cols + col) as usize] = offsets[index];
            }
        }
    }
    map
}

#[test]
fn qp_map_marks_exactly_the_rectangles_blocks_with_offsets_by_score() {
    let mut cfg = config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF);
    cfg.bandwidth = 0.1;
    let mut ctx = create(&cfg);
    let (cols, rows) = (W.div_ceil(16), H.div_ceil(16));
    let mut map = vec![99i8; (cols * rows) as usize];
    // While the detector fills its history: no rectangle, an all-zero map.
    push(
        ctx,
        &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, 0).0),
        None,
    );
    let status = unsafe { mroi_get_qp_map(ctx, 16, map.as_mut_ptr(), cols, rows, -10, -10) };
    assert_eq!(status, MROI_OK);
    assert!(map.iter().all(|&v| v == 0));
    for t in 1..4 {
        push(
            ctx,
            &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0),
            None,
        );
    }
    let rects = rois(ctx);
    assert!(rects.len() > 3);
    // One offset for every rectangle.
    let status = unsafe { mroi_get_qp_map(ctx, 16, map.as_mut_ptr(), cols, rows, -10, -10) };
    assert_eq!(status, MROI_OK);
    assert_eq!(map, expected_qp_map(&rects, &vec![-10; rects.len()], 16));
    // Offsets linear in the score, from the best rectangle's -12 to the weakest's -4.
    let (best, weakest) = (rects[0].score, rects[rects.len() - 1].score);
    assert!(best > weakest);
    let offsets: Vec<i8> = rects
        .iter()
        .map(|r| (-4.0 + (r.score - weakest) / (best - weakest) * -8.0).round() as i8)
        .collect();
    let status = unsafe { mroi_get_qp_map(ctx, 16, map.as_mut_ptr(), cols, rows, -12, -4) };
    assert_eq!(status, MROI_OK);
    assert_eq!(map, expected_qp_map(&rects, &offsets, 16));
    assert!(map.contains(&-12) && map.contains(&-4));
    // Blocks of every encoder and larger than the frame's cells: still the rectangles' blocks.
    // 16: H.264 macroblocks, x264/x265 offsets; 32: HEVC CTBs on NVENC; 64: AV1 superblocks.
    for block in [1, 7, 16, 32, 64, 512] {
        let (c, r) = (W.div_ceil(block), H.div_ceil(block));
        let mut other = vec![99i8; (c * r) as usize];
        let status = unsafe { mroi_get_qp_map(ctx, block, other.as_mut_ptr(), c, r, -6, -6) };
        assert_eq!(status, MROI_OK, "block {block}");
        assert_eq!(
            other,
            expected_qp_map(&rects, &vec![-6; rects.len()], block)
        );
    }
    unsafe { mroi_destroy(&mut ctx) };
}

#[test]
fn qp_map_rejects_bad_arguments_and_writes_nothing() {
    let mut ctx = create(&config(W, H, MROI_PIXEL_GRAY8, MROI_DETECTOR_FRAME_DIFF));
    for t in 0..4 {
        push(
            ctx,
            &pack(MROI_PIXEL_GRAY8, W, H, &sea_luma(W, H, t).0),
            None,
        );
    }
    let (cols, rows) = (W.div_ceil(16), H.div_ceil(16));
    let mut map = vec![99i8; 64 * 64];
    // (block_px, cols, rows, best_offset, weakest_offset, what the message says)
    let cases = [
        (0, cols, rows, -8, -8, "block_px = 0"),
        (513, 1, 1, -8, -8, "block_px = 513"),
        (16, cols + 1, rows, -8, -8, "not 21 x 12"),
        (16, cols, rows - 1, -8, -8, "not 20 x 11"),
        (16, cols, rows, -52, -8, "best_offset = -52"),
        (16, cols, rows, -8, 52, "weakest_offset = 52"),
        (16, cols, rows, i8::MIN, -8, "best_offset = -128"),
    ];
    for (block, c, r, best, weakest, message) in cases {
        let status = unsafe { mroi_get_qp_map(ctx, block, map.as_mut_ptr(), c, r, best, weakest) };
        assert_eq!(status, MROI_ERROR_INVALID_ARGUMENT, "{message}");
        assert!(last_error(ctx).contains(message), "{}", last_error(ctx));
        assert!(
            map.iter().all(|&v| v == 99),
            "{message}: the map was written"
        );
    }
    let status = unsafe { mroi_get_qp_map(ctx, 16, null_mut(), cols, rows, -8, -8) };
    assert_eq!(status, MROI_ERROR_NULL_POINTER);
    let status = unsafe { mroi_get_qp_map(null(), 16, map.as_mut_ptr(), cols, rows, -8, -8) };
    assert_eq!(status, MROI_ERROR_NULL_POINTER);
    assert!(map.iter().all(|&v| v == 99));
    // A rejected call changes nothing of the context.
    check_rejected("qp map with a wrong size", true, |ctx, _| {
        let mut map = [0i8; 4];
        unsafe { mroi_get_qp_map(ctx, 16, map.as_mut_ptr(), 2, 2, -8, -8) }
    });
    unsafe { mroi_destroy(&mut ctx) };
}
