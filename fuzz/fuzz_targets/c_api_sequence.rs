//! Random sequences of C API calls: random configurations, frame descriptors (formats,
//! sizes, strides, plane pointers into a real buffer), attitudes (NaN, inf, huge) and
//! capacities, QP-map block sizes and offsets. Invariants: no panic escapes, every status is a documented one, and
//! every rectangle lies inside the frame.
//!
//!     cargo +nightly fuzz run c_api_sequence -- -max_total_time=60
#![no_main]

use libfuzzer_sys::fuzz_target;
use maritime_roi::ffi::*;
use std::ptr::{null, null_mut};

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    fn f32(&mut self) -> f32 {
        match self.u8() % 6 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => -1e30,
            3 => (self.u16() as f32 - 32768.0) / 1000.0,
            4 => self.u8() as f32,
            _ => f32::from_bits(u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])),
        }
    }
}

const STATUSES: [mroi_status; 14] = [
    MROI_OK,
    MROI_ERROR_NULL_POINTER,
    MROI_ERROR_INVALID_ARGUMENT,
    MROI_ERROR_STRUCT_SIZE,
    MROI_ERROR_UNSUPPORTED,
    MROI_ERROR_FRAME_MISMATCH,
    MROI_ERROR_BAD_STRIDE,
    MROI_ERROR_CAPACITY,
    MROI_ERROR_NO_HORIZON,
    MROI_ERROR_POISONED,
    MROI_ERROR_INTERNAL,
    MROI_ERROR_OUT_OF_MEMORY,
    MROI_ERROR_MODEL,
    MROI_ERROR_BACKEND,
];

fuzz_target!(|data: &[u8]| {
    let mut bytes = Bytes(data);
    let mut cfg = unsafe { core::mem::zeroed::<mroi_config>() };
    unsafe { mroi_config_default(&mut cfg) };
    cfg.width = 16 + (bytes.u8() as u32) * 2;
    cfg.height = 16 + (bytes.u8() as u32) * 2;
    cfg.format = (bytes.u8() % 6) as u32;
    cfg.detector = (bytes.u8() % 5) as u32;
    cfg.grid_cols = 1 + (bytes.u8() % 64) as u32;
    cfg.grid_rows = 1 + (bytes.u8() % 40) as u32;
    cfg.bandwidth = bytes.f32();
    cfg.merge = (bytes.u8() % 3) as u32;
    cfg.max_rois = (bytes.u8() % 10) as u32;
    cfg.align_px = [0, 1, 16, 32, 64, 600][bytes.u8() as usize % 6];
    cfg.noise_passes = (bytes.u8() % 5) as u32;
    cfg.momentum = (bytes.u8() % 4) as u32;
    cfg.downscale = (bytes.u8() % 5) as u32;
    cfg.focal_length_px = bytes.f32();
    cfg.horizon_margin_px = bytes.f32();
    cfg.simd = (bytes.u8() % 3) as u32;
    cfg.threads = (bytes.u8() % 4) as u32;
    // The later stages' switches, one invalid value each (3 for the enums, 2 for the
    // flags, 101 percent).
    cfg.motion = (bytes.u8() % 4) as u32;
    cfg.color_contrast = (bytes.u8() % 4) as u32;
    cfg.calibrate = (bytes.u8() % 3) as u32;
    cfg.scale_fit = (bytes.u8() % 3) as u32;
    cfg.whole_objects = [0, 1, 5, 20, 100, 101][bytes.u8() as usize % 6];
    cfg.local_contrast = (bytes.u8() % 4) as u32;
    cfg.max_regions = [0, 1, 4, 8, 16][bytes.u8() as usize % 5];
    cfg.attitude_extrapolation_us = [0, 40_000, 100_000, 10_000_000, 10_000_001][bytes.u8() as usize % 5];
    let mut ctx = null_mut();
    let status = unsafe { mroi_create(&cfg, &mut ctx) };
    assert!(STATUSES.contains(&status));
    if status != MROI_OK {
        assert!(ctx.is_null());
        return;
    }
    let buffer = vec![0x55u8; (cfg.width as usize * 3 + 64) * (cfg.height as usize + 4) * 2];
    let mut rects = vec![mroi_rect::default(); 4096];
    let mut qp_map = vec![0i8; 1 << 16];
    for _ in 0..64 {
        if bytes.0.is_empty() {
            break;
        }
        match bytes.u8() % 6 {
            0 | 1 => {
                let mut frame = mroi_frame {
                    format: if bytes.u8() % 8 == 0 { bytes.u8() as u32 } else { cfg.format },
                    width: if bytes.u8() % 8 == 0 { bytes.u16() as u32 } else { cfg.width },
                    height: if bytes.u8() % 8 == 0 { bytes.u16() as u32 } else { cfg.height },
                    planes: [null(); 3],
                    strides: [0; 3],
                    timestamp_us: bytes.u16() as i64 * 1000,
                };
                for plane in 0..3 {
                    let row = if plane == 0 { cfg.width * 3 } else { cfg.width };
                    frame.strides[plane] = match bytes.u8() % 4 {
                        0 => bytes.u16() as u32 % (row + 8),
                        _ => row + (bytes.u8() % 16) as u32,
                    };
                    // Planes always point where a frame of the configured size fits.
                    let offset = (bytes.u8() as usize) % 64;
                    frame.planes[plane] = if bytes.u8() % 16 == 0 {
                        null()
                    } else {
                        unsafe { buffer.as_ptr().add(offset + plane * buffer.len() / 3) }
                    };
                }
                // Keep the claimed plane spans inside the buffer.
                let span_ok = (0..3).all(|p| {
                    frame.strides[p] as usize * (cfg.height as usize + 1) + (p * buffer.len() / 3) + 64
                        <= buffer.len()
                });
                if !span_ok {
                    continue;
                }
                let attitude = mroi_attitude {
                    altitude_m: bytes.f32(),
                    pitch_rad: bytes.f32(),
                    roll_rad: bytes.f32(),
                    yaw_rad: bytes.f32(),
                };
                let attitude_ptr = if bytes.u8() % 4 == 0 { null() } else { &attitude as *const _ };
                let status = unsafe { mroi_push_frame(ctx, &frame, attitude_ptr) };
                assert!(STATUSES.contains(&status));
                assert_ne!(status, MROI_ERROR_INTERNAL, "internal failure");
            }
            2 => {
                let capacity = bytes.u16() as u32 % 4096;
                let mut count = 0u32;
                let status = unsafe { mroi_get_rois(ctx, rects.as_mut_ptr(), capacity, &mut count) };
                assert!(STATUSES.contains(&status));
                if status == MROI_OK {
                    for r in &rects[..count as usize] {
                        assert!(r.x >= 0 && r.y >= 0 && r.width > 0 && r.height > 0);
                        assert!(r.x as u32 + r.width <= cfg.width && r.y as u32 + r.height <= cfg.height);
                        assert!(r.score.is_finite() && r.score >= 0.0);
                    }
                }
            }
            3 => {
                // Block sizes in and out of range; the map's size right or wrong, always
                // within the buffer (the call's contract).
                let block = bytes.u16() as u32 % 600;
                let (mut cols, mut rows) = match block {
                    0 => (1, 1),
                    b => (cfg.width.div_ceil(b), cfg.height.div_ceil(b)),
                };
                if bytes.u8() % 4 == 0 {
                    cols = bytes.u16() as u32 % 300;
                    rows = bytes.u16() as u32 % 300;
                }
                let (best, weakest) = (bytes.u8() as i8, bytes.u8() as i8);
                if cols as usize * rows as usize > qp_map.len() {
                    continue;
                }
                let status =
                    unsafe { mroi_get_qp_map(ctx, block, qp_map.as_mut_ptr(), cols, rows, best, weakest) };
                assert!(STATUSES.contains(&status));
                if status == MROI_OK {
                    let (low, high) = (best.min(weakest), best.max(weakest));
                    for &offset in &qp_map[..(cols * rows) as usize] {
                        assert!(offset == 0 || (low..=high).contains(&offset), "offset {offset}");
                    }
                }
            }
            4 => {
                // Attitude samples: random (often refused) or from the DJI adapter.
                let mut sample = mroi_attitude_sample {
                    pts_us: bytes.u16() as i64 * 1000,
                    orientation: [bytes.f32(), bytes.f32(), bytes.f32(), bytes.f32()],
                    height_m: bytes.f32(),
                };
                if bytes.u8() % 2 == 0 {
                    let (pitch, roll, height) = (bytes.f32(), bytes.f32(), bytes.f32());
                    let status = unsafe {
                        mroi_attitude_from_dji_gimbal(sample.pts_us, pitch, roll, 0.0, height, &mut sample)
                    };
                    assert!(status == MROI_OK || status == MROI_ERROR_INVALID_ARGUMENT);
                }
                let status = unsafe { mroi_push_attitude(ctx, &sample) };
                assert!(status == MROI_OK || status == MROI_ERROR_INVALID_ARGUMENT, "{status}");
                let mut info = mroi_frame_info {
                    struct_size: core::mem::size_of::<mroi_frame_info>() as u32,
                    ..Default::default()
                };
                assert_eq!(unsafe { mroi_get_frame_info(ctx, &mut info) }, MROI_OK);
                assert!(info.attitude_source <= MROI_ATTITUDE_STALE);
            }
            _ => {
                let (mut left, mut right) = (0.0f32, 0.0f32);
                let status = unsafe { mroi_get_horizon(ctx, &mut left, &mut right) };
                assert!(status == MROI_OK || status == MROI_ERROR_NO_HORIZON);
                assert!(!unsafe { mroi_last_error(ctx) }.is_null());
            }
        }
    }
    unsafe {
        mroi_destroy(&mut ctx);
        mroi_destroy(&mut ctx);
    }
});
