//! `mroi bench`: per-frame time of each detector's whole pipeline and of each stage,
//! median over many frames after warm-up, next to one `memcpy` of the same frame.

use crate::synth::{Params, Synth};
use maritime_roi::{ColorContrast, Config, DetectorKind, FrameView, Pipeline, PixelFormat};
use maritime_roi::{Stage, StageTimes};
use std::time::Instant;

/// One measured configuration.
pub struct Row {
    /// What ran.
    pub label: String,
    /// Median milliseconds of the whole push.
    pub total_ms: f64,
    /// Median milliseconds per stage, in [`Stage::ALL`] order.
    pub stage_ms: [f64; Stage::ALL.len()],
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Synthetic frames (I420) of the given size, rendered once. With `glitter`, the left
/// half of the luma is lit as by the sun (`100 + 2 y`, at most 255) and the right half
/// darkened (`y / 3`): unevenly lit water, for the grid's local contrast.
pub fn frames(width: u32, height: u32, count: u32, glitter: bool) -> Vec<Vec<u8>> {
    let synth = Synth::new(Params {
        width,
        height,
        frames: count,
        ..Params::default()
    });
    (0..count)
        .map(|t| {
            let mut yuv = synth.frame(t).yuv;
            if glitter {
                let width = width as usize;
                for (i, y) in yuv[..width * height as usize].iter_mut().enumerate() {
                    *y = match i % width < width / 2 {
                        true => (100 + 2 * *y as u32).min(255) as u8,
                        false => *y / 3,
                    };
                }
            }
            yuv
        })
        .collect()
}

/// Median milliseconds of one copy of a frame of `bytes`.
pub fn memcpy_ms(frames: &[Vec<u8>], runs: usize) -> f64 {
    let mut dst = vec![0u8; frames[0].len()];
    let mut samples: Vec<f64> = (0..runs)
        .map(|i| {
            let src = &frames[i % frames.len()];
            let start = Instant::now();
            dst.copy_from_slice(src);
            std::hint::black_box(&mut dst);
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(&mut samples)
}

/// Times `runs` pushes (after `warmup`) of `frames` through a pipeline for `config`.
pub fn run(config: &Config, frames: &[Vec<u8>], warmup: usize, runs: usize) -> Result<Row, String> {
    let mut pipeline = Pipeline::new(config).map_err(|e| e.to_string())?;
    let views: Vec<FrameView<'_>> = frames
        .iter()
        .map(|f| {
            FrameView::packed(PixelFormat::I420, config.width, config.height, f)
                .expect("frame size")
        })
        .collect();
    let mut totals = Vec::with_capacity(runs);
    let mut stages: Vec<Vec<f64>> = Stage::ALL.map(|_| Vec::with_capacity(runs)).to_vec();
    let mut times = StageTimes::default();
    for i in 0..warmup + runs {
        let view = &views[i % views.len()];
        let start = Instant::now();
        pipeline
            .push_frame_timed(view, None, &mut times)
            .map_err(|e| e.to_string())?;
        let elapsed = start.elapsed().as_secs_f64() * 1e3;
        if i >= warmup {
            totals.push(elapsed);
            for stage in Stage::ALL {
                stages[stage as usize].push(times.get(stage) * 1e3);
            }
        }
    }
    let mut stage_ms = [0.0; Stage::ALL.len()];
    for (ms, samples) in stage_ms.iter_mut().zip(&mut stages) {
        *ms = median(samples);
    }
    let layout = pipeline.layout();
    Ok(Row {
        label: format!(
            "{} {}x{} (analysis {}x{})",
            config.detector.name(),
            config.width,
            config.height,
            layout.analysis_width,
            layout.analysis_height
        ),
        total_ms: median(&mut totals),
        stage_ms,
    })
}

/// One configuration measured at one frame size, with the copy it is compared with.
pub struct Measured {
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// The detector that ran.
    pub detector: DetectorKind,
    /// The colour-contrast choice.
    pub color_contrast: ColorContrast,
    /// `cfg.downscale` (0: the library's choice).
    pub downscale: u32,
    /// Whether the frames were unevenly lit ([`frames`]).
    pub glitter: bool,
    /// `cfg.threads`.
    pub threads: u32,
    /// Median milliseconds of one `memcpy` of a frame of this size.
    pub memcpy_ms: f64,
    /// The pipeline's times.
    pub row: Row,
}

/// Runs every detector at each size, downscale and colour-contrast choice, `runs`
/// pushes each after 10 of warm-up.
pub fn measure(
    sizes: &[(u32, u32)],
    detectors: &[DetectorKind],
    downscales: &[u32],
    colors: &[ColorContrast],
    threads: &[u32],
    runs: usize,
    glitter: bool,
) -> Result<Vec<Measured>, String> {
    let mut measured = Vec::new();
    for &(width, height) in sizes {
        let frames = frames(width, height, 12, glitter);
        let copy = memcpy_ms(&frames, runs.max(50));
        for &detector in detectors {
            for ((&downscale, &color_contrast), &threads) in downscales
                .iter()
                .flat_map(|d| colors.iter().map(move |c| (d, c)))
                .flat_map(|dc| threads.iter().map(move |t| (dc, t)))
            {
                let mut config = Config::new(width, height, PixelFormat::I420);
                config.detector = detector;
                config.downscale = downscale;
                config.color_contrast = color_contrast;
                config.threads = threads;
                measured.push(Measured {
                    width,
                    height,
                    detector,
                    color_contrast,
                    downscale,
                    glitter,
                    threads,
                    memcpy_ms: copy,
                    row: run(&config, &frames, 10, runs)?,
                });
            }
        }
    }
    Ok(measured)
}

/// The measurements as a Markdown table: a memcpy row per size, then one row per
/// configuration with its total, its ratio to the copy and every stage.
pub fn table(measured: &[Measured]) -> String {
    let mut out = String::from("| configuration | total ms | x memcpy |");
    for stage in Stage::ALL {
        out += &format!(" {} |", stage.name());
    }
    out += "\n|---|---:|---:|";
    out += &"---:|".repeat(Stage::ALL.len());
    out += "\n";
    let mut size = None;
    for m in measured {
        if size != Some((m.width, m.height)) {
            size = Some((m.width, m.height));
            out += &format!(
                "| memcpy of one {}x{} 4:2:0 frame | {:.3} | 1.0 |{}\n",
                m.width,
                m.height,
                m.memcpy_ms,
                " |".repeat(Stage::ALL.len())
            );
        }
        let color = match m.color_contrast {
            ColorContrast::Auto => "",
            ColorContrast::On => ", color contrast on",
            ColorContrast::Off => ", color contrast off",
        };
        let threads = match m.threads {
            1 => String::new(),
            n => format!(", {n} threads"),
        };
        out += &format!(
            "| {}{color}{threads} | {:.2} | {:.1} |",
            m.row.label,
            m.row.total_ms,
            m.row.total_ms / m.memcpy_ms
        );
        for ms in m.row.stage_ms {
            out += &format!(" {ms:.2} |");
        }
        out += "\n";
    }
    out
}

/// The measurements as a result file's JSON: one entry per configuration, the
/// provenance beside them.
pub fn json(measured: &[Measured], runs: usize) -> serde_json::Value {
    let rows: Vec<serde_json::Value> = measured
        .iter()
        .map(|m| {
            let stages: serde_json::Map<String, serde_json::Value> = Stage::ALL
                .iter()
                .map(|&stage| {
                    (
                        stage.name().to_string(),
                        m.row.stage_ms[stage as usize].into(),
                    )
                })
                .collect();
            serde_json::json!({
                "width": m.width,
                "height": m.height,
                "detector": m.detector.name(),
                "color_contrast": format!("{:?}", m.color_contrast).to_lowercase(),
                "downscale": m.downscale,
                "threads": m.threads,
                "light": if m.glitter { "glitter" } else { "even" },
                "label": m.row.label,
                "total_ms": m.row.total_ms,
                "memcpy_ms": m.memcpy_ms,
                "stage_ms": stages,
            })
        })
        .collect();
    serde_json::json!({
        "provenance": crate::results::provenance(),
        "runs": runs,
        "rows": rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every detector's row has one time per stage, none negative, and the stages add
    /// up to no more than the whole push (the table printed them shifted by one column
    /// and panicked when a stage was added without this module following).
    #[test]
    fn the_table_has_a_column_per_stage_for_every_detector() {
        let detectors = [DetectorKind::FrameDiff, DetectorKind::Autoencoder];
        let measured = measure(
            &[(320, 180)],
            &detectors,
            &[0],
            &[ColorContrast::Auto],
            &[1],
            3,
            false,
        )
        .unwrap();
        let table = table(&measured);
        let json = json(&measured, 3);
        assert_eq!(json["rows"].as_array().unwrap().len(), detectors.len());
        assert_eq!(json["rows"][1]["detector"], "autoencoder");
        let lines: Vec<&str> = table.lines().collect();
        let columns = lines[0].matches('|').count();
        assert_eq!(columns, 3 + Stage::ALL.len() + 1, "{table}");
        assert_eq!(lines.len(), 2 + 1 + detectors.len(), "{table}");
        for line in &lines[2..] {
            assert_eq!(line.matches('|').count(), columns, "{line}");
        }
        let frames = frames(320, 180, 12, false);
        let mut config = Config::new(320, 180, PixelFormat::I420);
        config.detector = DetectorKind::Autoencoder;
        let row = run(&config, &frames, 4, 3).unwrap();
        assert!(row.stage_ms.iter().all(|&ms| ms >= 0.0));
        assert!(
            row.stage_ms[Stage::Motion as usize] > 0.0,
            "motion is on by default"
        );
        // Each push's stages lie inside it (per push: medians of separate stages need
        // not add up to the median push on a busy machine).
        let mut pipeline = Pipeline::new(&config).unwrap();
        let mut times = StageTimes::default();
        for frame in &frames {
            let view = FrameView::packed(PixelFormat::I420, 320, 180, frame).unwrap();
            let start = Instant::now();
            pipeline.push_frame_timed(&view, None, &mut times).unwrap();
            let push = start.elapsed().as_secs_f64();
            let stages: f64 = Stage::ALL.iter().map(|&stage| times.get(stage)).sum();
            assert!(
                stages <= push + 1e-9,
                "stages {stages} s in a push of {push} s"
            );
        }
    }
}
