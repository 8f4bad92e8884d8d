//! Model loading from random and mutated ONNX bytes (corpus: small models of the
//! contract in `fuzz/seeds/model_bytes`). The context is configured for the size and
//! history the bytes declare (when they parse that far), so mutations reach the
//! protobuf decoder, the graph parser and the executor. Invariants: no panic escapes,
//! every status is a documented one; the library's protobuf messages decode exactly
//! what tract's decode (the same bytes accepted, re-encoded alike); a model that is
//! accepted, tract loads with the contract's output shape, and it runs six frames with
//! every rectangle inside the frame.
//!
//!     cargo +nightly fuzz run model_bytes fuzz/seeds/model_bytes -- -max_total_time=60
#![no_main]

use libfuzzer_sys::fuzz_target;
use maritime_roi::ffi::*;
use maritime_roi::model::network::{decode, metadata, tract_plan};
use maritime_roi::model::Network;
use prost::Message;
use std::ptr::null_mut;
use tract_onnx::prelude::Framework;

fuzz_target!(|data: &[u8]| {
    let ours = decode(data);
    let theirs = tract_onnx::onnx().proto_model_for_read(&mut &data[..]);
    match (&ours, &theirs) {
        (Ok(a), Ok(b)) => assert_eq!(a.encode_to_vec(), b.encode_to_vec()),
        (Err(_), Err(_)) => {}
        _ => panic!("the library's decoder and tract's disagree on these bytes"),
    }
    // The declared size and history, if any (else a small default the bytes must fail).
    let (mut width, mut height, mut history) = (32u32, 24u32, 4u32);
    if let Some(Ok(info)) = ours.as_ref().ok().map(metadata) {
        if info.width > 256 || info.height > 256 || info.history > 8 {
            return; // valid but too slow to run per input
        }
        (width, height, history) = (info.width as u32, info.height as u32, info.history as u32);
    }
    let mut cfg = unsafe { core::mem::zeroed::<mroi_config>() };
    unsafe { mroi_config_default(&mut cfg) };
    cfg.width = width.max(1);
    cfg.height = height.max(1);
    cfg.format = MROI_PIXEL_GRAY8;
    cfg.detector = MROI_DETECTOR_AUTOENCODER;
    cfg.history = history.max(1);
    cfg.downscale = 1;
    cfg.grid_cols = cfg.width.min(8);
    cfg.grid_rows = cfg.height.min(6);
    cfg.model_data = data.as_ptr();
    cfg.model_size = data.len();
    let mut ctx = null_mut();
    let status = unsafe { mroi_create(&cfg, &mut ctx) };
    assert!(
        [
            MROI_OK,
            MROI_ERROR_MODEL,
            MROI_ERROR_INVALID_ARGUMENT,
            MROI_ERROR_NULL_POINTER,
            MROI_ERROR_OUT_OF_MEMORY
        ]
        .contains(&status),
        "status {status}"
    );
    if status != MROI_OK {
        assert!(ctx.is_null());
        return;
    }
    // What the library accepts, tract loads, with the contract's output shape.
    let proto = ours.expect("accepted bytes decode");
    let info = Network::parse(&proto).expect("accepted bytes parse").info;
    let (_, shape) = tract_plan(&proto, &info).expect("tract loads an accepted model");
    assert_eq!(shape, [1, info.output_channels(), info.height, info.width]);
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    let mut pixels = vec![0u8; w * h];
    let mut rects = vec![mroi_rect::default(); 512];
    for t in 0..6usize {
        for (i, p) in pixels.iter_mut().enumerate() {
            *p = ((i * 7 + t * 13) % 251) as u8;
        }
        let mut frame = unsafe { core::mem::zeroed::<mroi_frame>() };
        frame.format = MROI_PIXEL_GRAY8;
        frame.width = cfg.width;
        frame.height = cfg.height;
        frame.planes[0] = pixels.as_ptr();
        frame.strides[0] = cfg.width;
        assert_eq!(
            unsafe { mroi_push_frame(ctx, &frame, core::ptr::null()) },
            MROI_OK
        );
        let mut count = 0u32;
        let status =
            unsafe { mroi_get_rois(ctx, rects.as_mut_ptr(), rects.len() as u32, &mut count) };
        assert!(status == MROI_OK || status == MROI_ERROR_CAPACITY);
        if status == MROI_OK {
            for r in &rects[..count as usize] {
                assert!(
                    r.x as usize + r.width as usize <= w && r.y as usize + r.height as usize <= h
                );
            }
        }
    }
    unsafe { mroi_destroy(&mut ctx) };
});
