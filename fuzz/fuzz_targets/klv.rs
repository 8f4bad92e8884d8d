//! The MISB ST 0601 KLV parser through the C entry point, on random bytes and on
//! mutations of valid packets (the seeds). Invariants: no panic, no crash; a status of
//! OK or INVALID_ARGUMENT only; on OK a finite, unit-length sample at the given time;
//! on refusal the output untouched.
//!
//!     cargo +nightly fuzz run klv fuzz/seeds/klv -- -max_total_time=600
#![no_main]

use libfuzzer_sys::fuzz_target;
use maritime_roi::ffi::*;

fuzz_target!(|data: &[u8]| {
    let sentinel = mroi_attitude_sample {
        pts_us: -7,
        orientation: [9.0; 4],
        height_m: -9.0,
    };
    let mut sample = sentinel;
    let mut values = mroi_klv_values::default();
    let status =
        unsafe { mroi_attitude_from_klv(data.as_ptr(), data.len(), 42, &mut sample, &mut values) };
    match status {
        MROI_OK => {
            assert_eq!(sample.pts_us, 42);
            let [w, x, y, z] = sample.orientation;
            let norm = (w * w + x * x + y * y + z * z).sqrt();
            assert!((norm - 1.0).abs() <= 1e-3, "{sample:?}");
            assert!(sample.height_m.is_finite());
        }
        MROI_ERROR_INVALID_ARGUMENT => assert_eq!(sample, sentinel),
        other => panic!("unexpected status {other}"),
    }
});
