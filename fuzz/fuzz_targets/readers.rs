//! The Y4M and attitude CSV readers of the tools (`mroi eval`, `mroi synth` and the
//! trainer's inputs) on random bytes: the first byte picks the reader. Invariants: no
//! panic, no frame of another length than the header declares, no more attitudes than
//! lines.
//!
//!     cargo +nightly fuzz run readers fuzz/seeds/readers -- -max_total_time=60
#![no_main]

use libfuzzer_sys::fuzz_target;
use mroi_tools::{attitude_csv, y4m};

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    if which % 2 == 0 {
        let Ok(mut reader) = y4m::Reader::new(rest) else {
            return;
        };
        let expected = reader.header().frame_bytes();
        let mut pixels = Vec::new();
        for _ in 0..64 {
            match reader.read_frame(&mut pixels) {
                Ok(true) => assert_eq!(pixels.len(), expected),
                Ok(false) | Err(_) => break,
            }
        }
    } else {
        let text = String::from_utf8_lossy(rest);
        if let Ok(attitudes) = attitude_csv::parse(&text) {
            assert!(attitudes.len() <= text.lines().count());
        }
    }
});
