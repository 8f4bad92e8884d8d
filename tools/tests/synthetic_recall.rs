//! End to end on a synthetic clip with known objects, through the library's pipeline:
//! frame differencing finds the moving objects at p = 5% far above chance, and with the
//! camera's attitude the horizon cutter keeps every rectangle below the rendered horizon.

use maritime_roi::{Config, DetectorKind, FrameView, Pipeline, PixelFormat, Rect};
use mroi_tools::metric::{is_found, BoxF};
use mroi_tools::synth::{Params, Synth};

fn boxes(rects: &[Rect]) -> Vec<BoxF> {
    rects
        .iter()
        .map(|r| BoxF::new(r.x as f64, r.y as f64, r.width as f64, r.height as f64))
        .collect()
}

/// Runs a detector over the clip; returns (found, objects, rectangles below the horizon?).
fn run(detector: DetectorKind, with_attitude: bool) -> (usize, usize, bool) {
    let params = Params {
        width: 640,
        height: 360,
        frames: 40,
        seed: 7,
        swimmers: 5,
        boats: 1,
        ..Params::default()
    };
    let synth = Synth::new(params.clone());
    let mut config = Config::new(params.width, params.height, PixelFormat::I420);
    config.detector = detector;
    config.focal_length_px = params.focal();
    let mut pipeline = Pipeline::new(&config).unwrap();
    let (mut found, mut objects, mut below) = (0, 0, true);
    for t in 0..params.frames {
        let frame = synth.frame(t);
        let view =
            FrameView::packed(PixelFormat::I420, params.width, params.height, &frame.yuv).unwrap();
        pipeline
            .push_frame(&view, with_attitude.then_some(&frame.attitude))
            .unwrap();
        if !pipeline.is_ready() {
            continue;
        }
        let rects = pipeline.rois();
        assert_eq!(rects.len(), 65, "round(0.05 * 48 * 27) cells");
        let proposals = boxes(rects);
        for truth in &frame.truth {
            objects += 1;
            found += is_found(
                &BoxF::new(
                    truth.x as f64,
                    truth.y as f64,
                    truth.w as f64,
                    truth.h as f64,
                ),
                &proposals,
            ) as usize;
        }
        for r in rects {
            for x in r.x as usize..(r.x as u32 + r.width) as usize {
                below &= r.y as u32 >= frame.sea_start[x];
            }
        }
    }
    (found, objects, below)
}

#[test]
fn frame_differencing_finds_moving_objects_far_above_chance() {
    let (found, objects, below) = run(DetectorKind::FrameDiff, true);
    let recall = found as f64 / objects as f64;
    // By chance, 5% of the area covers about 5% of the objects.
    assert!(objects > 100, "{objects} objects");
    eprintln!("frame differencing R@5% = {recall:.3} ({found}/{objects})");
    assert!(recall > 0.6, "R@5% = {recall:.3} ({found}/{objects})");
    assert!(below, "a rectangle reaches above the rendered horizon");
}

#[test]
fn without_attitude_the_sky_takes_proposals() {
    let (_, _, below) = run(DetectorKind::FrameDiff, false);
    assert!(
        !below,
        "moving clouds should draw proposals into the sky without the cutter"
    );
}
