//! Proof of "no allocation after init": a counting global allocator (all threads) sees
//! exactly zero allocations, reallocations and frees between the end of warm-up and the
//! end of thousands of `mroi_push_frame` / `mroi_get_rois` / `mroi_get_qp_map` /
//! `mroi_get_horizon` calls
//! with every detector (the autoencoder included), every pixel format, merging and
//! alignment, the horizon cutter,
//! and every error path.
//!
//! Runs without the test harness (`harness = false`) so that no other thread allocates.

mod common;

use common::*;
use core::ptr::{null, null_mut};
use maritime_roi::ffi::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static EVENTS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            EVENTS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if COUNTING.load(Ordering::SeqCst) {
            EVENTS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            EVENTS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            EVENTS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Case {
    ctx: *mut mroi_context,
    frames: Vec<mroi_frame>,
    width: u32,
    height: u32,
}

/// Creates a context for `cfg` with six synthetic frames of its size and format.
fn add_case(cfg: &mroi_config, buffers: &mut Vec<Vec<TestFrame>>, cases: &mut Vec<Case>) {
    let (w, h) = (cfg.width, cfg.height);
    add_case_of(cfg, buffers, cases, |t| sea_luma(w, h, t).0);
}

/// [`add_case`] with the luma of frame `t` from `luma_of`.
fn add_case_of(
    cfg: &mroi_config,
    buffers: &mut Vec<Vec<TestFrame>>,
    cases: &mut Vec<Case>,
    luma_of: impl Fn(u32) -> Vec<u8>,
) {
    let (w, h, format) = (cfg.width, cfg.height, cfg.format);
    let ctx = create(cfg);
    let frames: Vec<TestFrame> = (0..6).map(|t| pack(format, w, h, &luma_of(t))).collect();
    cases.push(Case {
        ctx,
        frames: frames.iter().map(TestFrame::descriptor).collect(),
        width: w,
        height: h,
    });
    buffers.push(frames);
}

fn main() {
    let (w, h) = (192u32, 108u32);
    let mut buffers = Vec::new();
    let mut cases = Vec::new();
    for (index, detector) in DETECTORS.into_iter().enumerate() {
        for format in FORMATS {
            let mut cfg = config(w, h, format, detector);
            cfg.focal_length_px = 150.0;
            cfg.merge = (index % 2) as u32;
            cfg.align_px = if format == MROI_PIXEL_NV12 { 16 } else { 0 };
            cfg.max_rois = if cfg.merge == 1 { 8 } else { 0 };
            // The region limit: the budget covered by at most 4 rectangles.
            if format == MROI_PIXEL_BGR24 || format == MROI_PIXEL_I420 {
                cfg.max_regions = 4;
            }
            cfg.calibrate = u32::from(format == MROI_PIXEL_I420 || format == MROI_PIXEL_GRAY8);
            // The camera-motion compensation (off by default):
            // the random frames move it by random shifts.
            if format == MROI_PIXEL_NV12 || format == MROI_PIXEL_RGB24 {
                cfg.motion = MROI_MOTION_ON;
            }
            // The colour contrast (on by default for the autoencoder only), from every
            // pixel format.
            if index % 2 == 1 {
                cfg.color_contrast = MROI_COLOR_CONTRAST_ON;
            }
            // Whole objects first (below 5% of the cells): blobs labelled and ranked.
            if format == MROI_PIXEL_GRAY8 || format == MROI_PIXEL_I420 {
                cfg.bandwidth = 0.02;
                cfg.whole_objects = 5;
            }
            add_case(&cfg, &mut buffers, &mut cases);
        }
    }
    // The autoencoder detector, with models from memory: a luma one, with helper
    // threads too (the counting allocator sees every thread), and an RGB one (the ingest
    // writes red, green and blue planes) from every kind of pixel format.
    use maritime_roi::model::export::{onnx_bytes, Architecture};
    let luma_model = onnx_bytes(&Architecture::base(w as usize, h as usize));
    let rgb_model = onnx_bytes(&Architecture {
        channels: 3,
        predicts_scale: true,
        ..Architecture::base(w as usize, h as usize)
    });
    // QDQ int8 models, on the integer path: an exported one and the shipped file
    // (re-targeted to this size).
    let int8_model = onnx_bytes(&Architecture {
        int8: true,
        ..Architecture::base(w as usize, h as usize)
    });
    let shipped_int8 = {
        use maritime_roi::model::network::{decode, retarget};
        let mut proto = decode(include_bytes!("../models/default-int8.onnx")).unwrap();
        retarget(&mut proto, w as usize, h as usize).unwrap();
        prost::Message::encode_to_vec(&proto)
    };
    for (model, format, threads, merge) in [
        (&int8_model, MROI_PIXEL_GRAY8, 1, 1),
        (&shipped_int8, MROI_PIXEL_NV12, 2, 1),
        (&luma_model, MROI_PIXEL_NV12, 1, 1),
        (&luma_model, MROI_PIXEL_RGB24, 1, 1),
        (&luma_model, MROI_PIXEL_I420, 2, 1),
        (&rgb_model, MROI_PIXEL_RGB24, 2, 0),
        (&rgb_model, MROI_PIXEL_BGR24, 1, 0),
        (&rgb_model, MROI_PIXEL_NV12, 1, 0),
        (&rgb_model, MROI_PIXEL_GRAY8, 1, 0),
    ] {
        let mut cfg = config(w, h, format, MROI_DETECTOR_AUTOENCODER);
        cfg.model_data = model.as_ptr();
        cfg.model_size = model.len();
        cfg.merge = merge;
        cfg.threads = threads;
        cfg.calibrate = merge;
        // The online fit of the scale (on by default) off for some of the RGB model's.
        cfg.scale_fit = u32::from(merge == 1 || threads == 2);
        add_case(&cfg, &mut buffers, &mut cases);
    }
    // Sun glitter: the left half of every frame bright, so that the grid ranks the cells
    // against their neighbourhood (the local contrast, on by default).
    for detector in [MROI_DETECTOR_FRAME_DIFF, MROI_DETECTOR_AUTOENCODER] {
        let cfg = config(w, h, MROI_PIXEL_GRAY8, detector);
        add_case_of(&cfg, &mut buffers, &mut cases, |t| {
            let mut luma = sea_luma(w, h, t).0;
            for (i, v) in luma.iter_mut().enumerate() {
                let bright = (i % w as usize) < w as usize / 2;
                *v = if bright {
                    v.saturating_add(150)
                } else {
                    *v / 4
                };
            }
            luma
        });
    }
    // The built-in model (it predicts its scale), on three threads.
    let mut cfg = config(w, h, MROI_PIXEL_GRAY8, MROI_DETECTOR_AUTOENCODER);
    cfg.threads = 3;
    cfg.motion = MROI_MOTION_ON;
    add_case(&cfg, &mut buffers, &mut cases);
    // One full-HD context too, with a downscale.
    let big = pack(MROI_PIXEL_NV12, 1920, 1080, &sea_luma(1920, 1080, 0).0);
    let big2 = pack(MROI_PIXEL_NV12, 1920, 1080, &sea_luma(1920, 1080, 1).0);
    cases.push(Case {
        ctx: create(&config(1920, 1080, MROI_PIXEL_NV12, MROI_DETECTOR_GMM)),
        frames: vec![big.descriptor(), big2.descriptor()],
        width: 1920,
        height: 1080,
    });

    let attitudes = [
        mroi_attitude {
            altitude_m: 50.0,
            pitch_rad: -0.3,
            roll_rad: 0.1,
            yaw_rad: 0.0,
        },
        mroi_attitude {
            altitude_m: f32::NAN,
            pitch_rad: 0.0,
            roll_rad: 0.0,
            yaw_rad: 0.0,
        },
        mroi_attitude {
            altitude_m: 5.0,
            pitch_rad: -1.5,
            roll_rad: -0.2,
            yaw_rad: f32::NAN,
        },
    ];
    let mut out = vec![mroi_rect::default(); 2048];
    let mut count = 0u32;
    // QP maps of 16-pixel blocks, for the largest frame.
    let mut qp_map = vec![0i8; 1920usize.div_ceil(16) * 1080usize.div_ceil(16)];
    let (mut left, mut right) = (0.0f32, 0.0f32);
    // Segment maps of 64-pixel superblocks, their offsets, and the frame's description.
    let mut segments = vec![0u8; 1920usize.div_ceil(64) * 1080usize.div_ceil(64)];
    let mut seg_qp = [0i8; 8];
    let mut frame_info = mroi_frame_info {
        struct_size: core::mem::size_of::<mroi_frame_info>() as u32,
        ..Default::default()
    };

    // Warm up: every context past its history, every code path once.
    for case in &cases {
        for frame in case.frames.iter().cycle().take(8) {
            unsafe { mroi_push_frame(case.ctx, frame, &attitudes[0]) };
        }
    }

    // Read before counting starts: the variable's value is copied to the heap.
    let rounds = proof_rounds();
    COUNTING.store(true, Ordering::SeqCst);
    let mut pushes = 0usize;
    let mut rejected = 0usize;
    // The attitude stream's clock: frames 40 ms apart, samples 10 ms ahead of them.
    let mut clock_us = 0i64;
    let mut klv_packet = [0u8; 128];
    let klv_len = maritime_roi::attitude::klv::encode_attitude(
        0,
        10.0,
        2.0,
        -3.0,
        -40.0,
        30.0,
        &mut klv_packet,
    )
    .unwrap();
    for round in 0..rounds {
        for case in &cases {
            for (t, frame) in case.frames.iter().enumerate() {
                let attitude = &attitudes[(round + t) % attitudes.len()];
                // Every fourth frame without an attitude of its own: from the stream.
                let attitude_ptr = if t % 4 == 3 {
                    null()
                } else {
                    attitude as *const _
                };
                clock_us += 40_000;
                let mut frame = *frame;
                frame.timestamp_us = clock_us;
                let frame = &frame;
                let mut sample = mroi_attitude_sample::default();
                let status = unsafe {
                    mroi_attitude_from_klv(
                        klv_packet.as_ptr(),
                        klv_len,
                        clock_us + 10_000,
                        &mut sample,
                        null_mut(),
                    )
                };
                assert_eq!(status, MROI_OK);
                assert_eq!(unsafe { mroi_push_attitude(case.ctx, &sample) }, MROI_OK);
                let status = unsafe { mroi_push_frame(case.ctx, frame, attitude_ptr) };
                assert_eq!(status, MROI_OK);
                pushes += 1;
                let status = unsafe {
                    mroi_get_rois(case.ctx, out.as_mut_ptr(), out.len() as u32, &mut count)
                };
                assert_eq!(status, MROI_OK);
                assert!(count > 0);
                for r in &out[..count as usize] {
                    assert!(
                        r.x as u32 + r.width <= case.width && r.y as u32 + r.height <= case.height
                    );
                }
                let (cols, rows) = (case.width.div_ceil(16), case.height.div_ceil(16));
                let (best, weakest) = (-12, (round % 8) as i8 - 8);
                let status = unsafe {
                    mroi_get_qp_map(case.ctx, 16, qp_map.as_mut_ptr(), cols, rows, best, weakest)
                };
                assert_eq!(status, MROI_OK);
                assert!(qp_map.iter().any(|&v| v < 0));
                unsafe { mroi_get_horizon(case.ctx, &mut left, &mut right) };
                unsafe { mroi_last_error(case.ctx) };
                let (sb_cols, sb_rows) = (case.width.div_ceil(64), case.height.div_ceil(64));
                let status = unsafe {
                    mroi_get_segment_map(
                        case.ctx,
                        64,
                        segments.as_mut_ptr(),
                        sb_cols,
                        sb_rows,
                        best,
                        weakest,
                        8,
                        seg_qp.as_mut_ptr(),
                        &mut count,
                    )
                };
                assert_eq!(status, MROI_OK);
                assert_eq!(
                    unsafe { mroi_get_frame_info(case.ctx, &mut frame_info) },
                    MROI_OK
                );
                assert_ne!(frame_info.attitude_source, MROI_ATTITUDE_NONE);

                // Error paths: each must be rejected without touching the heap.
                let mut bad = *frame;
                bad.width += 2;
                let mut bad_stride = *frame;
                bad_stride.strides[0] = 1;
                let mut bad_format = *frame;
                bad_format.format = 42;
                let mut null_plane = *frame;
                null_plane.planes[0] = null();
                let infinite = mroi_attitude {
                    altitude_m: f32::INFINITY,
                    pitch_rad: 0.0,
                    roll_rad: 0.0,
                    yaw_rad: 0.0,
                };
                let statuses = unsafe {
                    [
                        mroi_push_frame(case.ctx, &bad, null()),
                        mroi_push_frame(case.ctx, &bad_stride, null()),
                        mroi_push_frame(case.ctx, &bad_format, null()),
                        mroi_push_frame(case.ctx, &null_plane, null()),
                        mroi_push_frame(case.ctx, frame, &infinite),
                        mroi_push_frame(case.ctx, null(), null()),
                        mroi_push_frame(null_mut(), frame, null()),
                        mroi_get_rois(case.ctx, out.as_mut_ptr(), 0, &mut count),
                        mroi_get_rois(case.ctx, out.as_mut_ptr(), 4, null_mut()),
                        mroi_get_rois(null(), out.as_mut_ptr(), 4, &mut count),
                        mroi_get_horizon(case.ctx, null_mut(), &mut right),
                        mroi_get_qp_map(case.ctx, 16, qp_map.as_mut_ptr(), 1, 1, -8, -8),
                        mroi_get_qp_map(case.ctx, 0, qp_map.as_mut_ptr(), 1, 1, -8, -8),
                        mroi_get_qp_map(case.ctx, 16, null_mut(), 1, 1, -8, -8),
                        mroi_get_qp_map(case.ctx, 16, qp_map.as_mut_ptr(), 20, 12, -99, -8),
                        mroi_push_attitude(case.ctx, &sample),
                        mroi_push_attitude(case.ctx, null()),
                        mroi_attitude_from_klv(
                            klv_packet.as_ptr(),
                            klv_len - 1,
                            0,
                            &mut sample,
                            null_mut(),
                        ),
                        mroi_attitude_from_mavlink(0, f32::NAN, 0.0, 0.0, null(), 1.0, &mut sample),
                        mroi_get_segment_map(
                            case.ctx,
                            64,
                            segments.as_mut_ptr(),
                            1,
                            1,
                            -8,
                            -8,
                            8,
                            seg_qp.as_mut_ptr(),
                            &mut count,
                        ),
                    ]
                };
                for status in statuses {
                    assert!(status < 0);
                    mroi_status_str(status);
                    rejected += 1;
                }
                unsafe { mroi_last_error(case.ctx) };
            }
        }
    }
    COUNTING.store(false, Ordering::SeqCst);
    let events = EVENTS.load(Ordering::SeqCst);

    for case in &mut cases {
        unsafe { mroi_destroy(&mut case.ctx) };
    }
    drop(buffers);
    if events != 0 {
        eprintln!(
            "no_alloc: {events} heap events during {pushes} pushes and {rejected} rejected calls"
        );
        std::process::exit(1);
    }
    println!("no_alloc: 0 heap events during {pushes} pushes and {rejected} rejected calls");
    soak(soak_frames());
    println!("test result: ok. 2 passed; 0 failed; 0 ignored; 0 measured; 0 filtered out");
}

/// The soak's length: 100,000 frames, or `MROI_SOAK_FRAMES` (the aarch64 run under
/// qemu, about 30 times slower, sets a smaller count: scripts/cross-aarch64.sh).
fn soak_frames() -> usize {
    count_from_env("MROI_SOAK_FRAMES", 100_000, 10)
}

/// The rounds of the proof over every context: 40, or `MROI_NO_ALLOC_ROUNDS` (at least
/// 3, so that every attitude meets every frame slot; the run under qemu sets fewer:
/// its float arithmetic is emulated, and 40 rounds took 500 s there).
fn proof_rounds() -> usize {
    count_from_env("MROI_NO_ALLOC_ROUNDS", 40, 3)
}

/// The count in the environment variable `name`, or `default` when it is unset;
/// panics when it is not a number of at least `least`.
fn count_from_env(name: &str, default: usize, least: usize) -> usize {
    match std::env::var(name) {
        Ok(value) => value
            .parse()
            .ok()
            .filter(|&count| count >= least)
            .unwrap_or_else(|| panic!("{name}={value} is not a count of at least {least}")),
        Err(_) => default,
    }
}

/// Resident set size in KiB (from /proc; allocates, so called outside counting).
fn resident_kib() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    pages * 4
}

/// The soak: `frames` frames through one context (the mixture, the detector with the
/// most state, at 160x96 with the horizon cutter and a changing attitude): no heap
/// event, resident memory flat after warm-up, rectangles always inside the frame, and
/// the latency percentiles printed.
fn soak(frames: usize) {
    let (w, h) = (160u32, 96u32);
    let mut cfg = config(w, h, MROI_PIXEL_I420, MROI_DETECTOR_GMM);
    cfg.focal_length_px = 120.0;
    cfg.merge = 1;
    let mut ctx = create(&cfg);
    let buffers: Vec<TestFrame> = (0..16)
        .map(|t| pack(MROI_PIXEL_I420, w, h, &sea_luma(w, h, t).0))
        .collect();
    let descriptors: Vec<mroi_frame> = buffers.iter().map(TestFrame::descriptor).collect();
    let mut latency_ns = vec![0u32; frames];
    let mut out = vec![mroi_rect::default(); 256];
    let mut count = 0u32;
    let push = |ctx: *mut mroi_context, i: usize, out: &mut [mroi_rect], count: &mut u32| {
        let attitude = mroi_attitude {
            altitude_m: 40.0 + (i % 100) as f32 * 0.1,
            pitch_rad: -0.25 + 0.05 * ((i as f32) * 0.01).sin(),
            roll_rad: 0.03 * ((i as f32) * 0.013).cos(),
            yaw_rad: 0.0,
        };
        let frame = &descriptors[i % descriptors.len()];
        let start = std::time::Instant::now();
        let status = unsafe { mroi_push_frame(ctx, frame, &attitude) };
        let rois = unsafe { mroi_get_rois(ctx, out.as_mut_ptr(), out.len() as u32, count) };
        let elapsed = start.elapsed().as_nanos() as u32;
        assert_eq!((status, rois), (MROI_OK, MROI_OK), "frame {i}");
        for r in &out[..*count as usize] {
            assert!(r.x as u32 + r.width <= w && r.y as u32 + r.height <= h);
        }
        elapsed
    };
    let warmup = 1_000;
    for i in 0..warmup {
        push(ctx, i, &mut out, &mut count);
    }
    let resident_after_warmup = resident_kib();
    EVENTS.store(0, Ordering::SeqCst);
    let mut resident_samples = Vec::with_capacity(16);
    for (i, slot) in latency_ns.iter_mut().enumerate() {
        if i % (frames / 10) == 0 {
            resident_samples.push(resident_kib());
        }
        COUNTING.store(true, Ordering::SeqCst);
        *slot = push(ctx, warmup + i, &mut out, &mut count);
        COUNTING.store(false, Ordering::SeqCst);
    }
    let events = EVENTS.load(Ordering::SeqCst);
    let resident_end = resident_kib();
    unsafe { mroi_destroy(&mut ctx) };
    latency_ns.sort_unstable();
    let percentile = |p: f64| latency_ns[((frames - 1) as f64 * p) as usize] as f64 / 1e3;
    println!(
        "soak: {frames} frames {w}x{h} gmm: {events} heap events; resident {resident_after_warmup} KiB after warm-up, \
         {resident_end} KiB at the end (samples {resident_samples:?}); latency p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        percentile(0.5),
        percentile(0.99),
        *latency_ns.last().unwrap() as f64 / 1e3
    );
    assert_eq!(events, 0, "heap events during the soak");
    let grown = resident_samples
        .iter()
        .chain([&resident_end])
        .map(|&r| r.saturating_sub(resident_after_warmup))
        .max()
        .unwrap();
    assert!(
        grown <= 64,
        "resident memory grew by {grown} KiB during the soak"
    );
}
