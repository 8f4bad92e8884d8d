//! `mroi encode-bench`: what the rectangles buy on the link. One labelled sequence is
//! encoded by `c_examples/roi_encode` (libx264, constant bitrate) without regions of
//! interest at a ladder of bitrates, with each detector's rectangles and with the
//! ground-truth boxes (the oracle) at the bitrates asked for; every stream is decoded
//! and compared with the input: whole-frame PSNR, PSNR and SSIM inside the truth boxes,
//! and the "equivalent bitrate" (the bitrate without ROI that gives the same box PSNR).
//! The no-ROI ladder runs x264 as a user without ROI would (its default AQ strength 1);
//! the ROI runs use `roi_encode`'s AQ strength 0.01, and a no-ROI run at that strength
//! beside each of them shows what the weaker AQ alone does.

use crate::composite::{rgb_to_i420, Rgb};
use crate::dataset::{Dataset, Sequence, IGNORED};
use crate::{attitude_csv, y4m};
use maritime_roi::PixelFormat;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// What to run.
pub struct EncodeBenchOptions {
    /// A labelled folder ([`Dataset::load`]); its longest sequence is encoded.
    pub dataset: PathBuf,
    /// The `roi_encode` program.
    pub roi_encode: PathBuf,
    /// Where the streams, decoded videos and the report go.
    pub out: PathBuf,
    /// Bitrates of the ROI runs, kbit/s.
    pub kbps: Vec<f64>,
    /// Bitrates of the no-ROI ladder (the equivalent-bitrate curve), kbit/s.
    pub ladder_kbps: Vec<f64>,
    /// Detectors (the library's names).
    pub detectors: Vec<String>,
    /// The sequence's frames to encode, `start..end` (tuning on one part, reporting on
    /// another).
    pub frames: std::ops::Range<usize>,
    /// Frame rate of the encoded video (the real time between the frames).
    pub fps: (u32, u32),
    /// Focal length for the horizon cutter (0: off).
    pub focal_length_px: f32,
    /// QP offset of the ROI runs' rectangles and of the oracle's boxes.
    pub qp_offset: i32,
    /// Further `roi_encode` options of the ROI runs (e.g. `--bandwidth 0.02`).
    pub roi_args: Vec<String>,
}

/// One encoded run's numbers.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// "no ROI", a detector's name or "oracle".
    pub label: String,
    /// The bitrate asked for.
    pub target_kbps: f64,
    /// The stream's bitrate.
    pub kbps: f64,
    /// Luma PSNR of the whole frames (from the mean squared error over all frames).
    pub frame_db: f64,
    /// Luma PSNR inside the truth boxes (all boxes' pixels of all frames).
    pub box_db: f64,
    /// Mean luma SSIM of the truth boxes.
    pub box_ssim: f64,
    /// Share of macroblocks with an offset, percent.
    pub offset_mb_percent: f64,
    /// Library and encoder milliseconds per frame (as `roi_encode` measured them).
    pub library_ms: f64,
    /// Encoder milliseconds per frame.
    pub encoder_ms: f64,
}

/// A truth box in whole pixels, inside the frame.
#[derive(Clone, Copy, Debug)]
struct PixelBox {
    x: usize,
    y: usize,
    w: usize,
    h: usize,
}

/// The frames of the sequence as I420 and their truth boxes.
struct Input {
    width: usize,
    height: usize,
    frames: Vec<Vec<u8>>,
    boxes: Vec<Vec<PixelBox>>,
}

fn load_input(dataset: &Dataset, sequence: &Sequence) -> Result<Input, String> {
    let first = sequence.samples.first().ok_or("the sequence is empty")?;
    let (width, height) = (first.width as usize, first.height as usize);
    let mut input = Input {
        width,
        height,
        frames: Vec::new(),
        boxes: Vec::new(),
    };
    for sample in &sequence.samples {
        let (format, pixels) = dataset.pixels(sample)?;
        let yuv = match format {
            PixelFormat::I420 => pixels,
            PixelFormat::Rgb24 => rgb_to_i420(&Rgb {
                width,
                height,
                pixels,
            }),
            other => return Err(format!("unexpected pixel format {other:?}")),
        };
        input.frames.push(yuv);
        let boxes = sample.boxes.iter().filter(|b| b.category != IGNORED);
        input.boxes.push(
            boxes
                .filter_map(|b| {
                    let x0 = b.x.max(0.0).floor() as usize;
                    let y0 = b.y.max(0.0).floor() as usize;
                    let x1 = ((b.x + b.w).ceil() as usize).min(width);
                    let y1 = ((b.y + b.h).ceil() as usize).min(height);
                    (x1 > x0 && y1 > y0).then_some(PixelBox {
                        x: x0,
                        y: y0,
                        w: x1 - x0,
                        h: y1 - y0,
                    })
                })
                .collect(),
        );
    }
    Ok(input)
}

fn psnr(mse: f64) -> f64 {
    if mse <= 0.0 {
        99.0
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
}

/// SSIM of two luma windows (8x8 windows at a stride of 4, the usual constants), over
/// the region; regions smaller than a window are grown to 8x8 around their centre.
fn region_ssim(a: &[u8], b: &[u8], width: usize, height: usize, region: PixelBox) -> f64 {
    const WINDOW: usize = 8;
    let grow = |start: usize, len: usize, limit: usize| {
        if len >= WINDOW || limit < WINDOW {
            (start, len.min(limit))
        } else {
            let centre = start + len / 2;
            let start = centre.saturating_sub(WINDOW / 2).min(limit - WINDOW);
            (start, WINDOW)
        }
    };
    let (x0, w) = grow(region.x, region.w, width);
    let (y0, h) = grow(region.y, region.h, height);
    let (c1, c2) = ((0.01f64 * 255.0).powi(2), (0.03f64 * 255.0).powi(2));
    let (mut sum, mut windows) = (0.0, 0usize);
    let mut y = y0;
    while y + WINDOW <= y0 + h {
        let mut x = x0;
        while x + WINDOW <= x0 + w {
            let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for row in y..y + WINDOW {
                for col in x..x + WINDOW {
                    let (p, q) = (a[row * width + col] as f64, b[row * width + col] as f64);
                    (sa, sb) = (sa + p, sb + q);
                    (saa, sbb, sab) = (saa + p * p, sbb + q * q, sab + p * q);
                }
            }
            let n = (WINDOW * WINDOW) as f64;
            let (ma, mb) = (sa / n, sb / n);
            let (va, vb, cov) = (saa / n - ma * ma, sbb / n - mb * mb, sab / n - ma * mb);
            sum += ((2.0 * ma * mb + c1) * (2.0 * cov + c2))
                / ((ma * ma + mb * mb + c1) * (va + vb + c2));
            windows += 1;
            x += WINDOW / 2;
        }
        y += WINDOW / 2;
    }
    if windows == 0 {
        1.0
    } else {
        sum / windows as f64
    }
}

/// Frame PSNR, box PSNR and box SSIM of the decoded frames against the input.
fn quality(input: &Input, decoded: &[Vec<u8>]) -> Result<(f64, f64, f64), String> {
    if decoded.len() != input.frames.len() {
        return Err(format!(
            "{} frames decoded, {} encoded",
            decoded.len(),
            input.frames.len()
        ));
    }
    let (w, h) = (input.width, input.height);
    let (mut frame_se, mut box_se, mut box_px) = (0.0f64, 0.0f64, 0usize);
    let (mut ssim_sum, mut ssim_n) = (0.0, 0usize);
    for ((original, coded), boxes) in input.frames.iter().zip(decoded).zip(&input.boxes) {
        let (a, b) = (&original[..w * h], &coded[..w * h]);
        frame_se += a
            .iter()
            .zip(b)
            .map(|(&p, &q)| (p as f64 - q as f64).powi(2))
            .sum::<f64>();
        for region in boxes {
            for row in region.y..region.y + region.h {
                let line = row * w + region.x..row * w + region.x + region.w;
                box_se += a[line.clone()]
                    .iter()
                    .zip(&b[line])
                    .map(|(&p, &q)| (p as f64 - q as f64).powi(2))
                    .sum::<f64>();
            }
            box_px += region.w * region.h;
            ssim_sum += region_ssim(a, b, w, h, *region);
            ssim_n += 1;
        }
    }
    let frames = input.frames.len() as f64;
    Ok((
        psnr(frame_se / (frames * (w * h) as f64)),
        psnr(box_se / box_px.max(1) as f64),
        ssim_sum / ssim_n.max(1) as f64,
    ))
}

fn read_y4m(path: &Path) -> Result<Vec<Vec<u8>>, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut reader = y4m::Reader::new(std::io::BufReader::new(file)).map_err(|e| e.to_string())?;
    let mut frames = Vec::new();
    loop {
        let mut pixels = Vec::new();
        if !reader.read_frame(&mut pixels).map_err(|e| e.to_string())? {
            return Ok(frames);
        }
        frames.push(pixels);
    }
}

/// The numbers of `roi_encode`'s last line: kbit/s, % of macroblocks offset, library
/// and encoder ms per frame.
fn parse_summary(stderr: &str) -> Result<(f64, f64, f64, f64), String> {
    let line = stderr
        .lines()
        .rfind(|l| l.starts_with("roi_encode: ") && l.contains(" kbit/s"))
        .ok_or_else(|| format!("no summary from roi_encode:\n{stderr}"))?;
    let before = |marker: &str| -> Result<f64, String> {
        let end = line
            .find(marker)
            .ok_or_else(|| format!("no {marker:?} in {line}"))?;
        let start = line[..end].rfind(' ').map_or(0, |i| i + 1);
        line[start..end]
            .trim_end_matches('%')
            .parse()
            .map_err(|e| format!("{line}: {e}"))
    };
    Ok((
        before(" kbit/s")?,
        before(" of macroblocks")?,
        before(" ms and encoder")?,
        before(" ms per frame")?,
    ))
}

/// The no-ROI bitrate giving `box_db`, interpolated linearly in log(bitrate) between
/// the ladder's points (sorted by bitrate); `None` when above the ladder's best.
pub fn equivalent_kbps(ladder: &[(f64, f64)], box_db: f64) -> Option<f64> {
    let first = ladder.first()?;
    if box_db <= first.1 {
        return Some(first.0);
    }
    for pair in ladder.windows(2) {
        let ((k0, d0), (k1, d1)) = (pair[0], pair[1]);
        if box_db <= d1 && d1 > d0 {
            let t = ((box_db - d0) / (d1 - d0)).clamp(0.0, 1.0);
            return Some((k0.ln() + t * (k1.ln() - k0.ln())).exp());
        }
    }
    None
}

/// Runs every encode and returns the results, the no-ROI ladder first.
pub fn run(options: &EncodeBenchOptions) -> Result<Vec<RunResult>, String> {
    let dataset = Dataset::load(&options.dataset)?;
    let sequence = dataset
        .sequences
        .iter()
        .max_by_key(|s| s.samples.len())
        .ok_or("no sequence in the dataset")?;
    let mut sequence = sequence.clone();
    let end = options.frames.end.min(sequence.samples.len());
    if options.frames.start >= end {
        return Err(format!(
            "--frames {}..{} selects none of the {} frames",
            options.frames.start,
            options.frames.end,
            sequence.samples.len()
        ));
    }
    sequence.samples = sequence.samples[options.frames.start..end].to_vec();
    let sequence = &sequence;
    let input = load_input(&dataset, sequence)?;
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let clip = out.join("input.y4m");
    {
        let header = y4m::Header {
            width: input.width as u32,
            height: input.height as u32,
            chroma: y4m::Chroma::Yuv420,
            fps: options.fps,
        };
        let file = std::fs::File::create(&clip).map_err(|e| e.to_string())?;
        let mut writer =
            y4m::Writer::new(std::io::BufWriter::new(file), &header).map_err(|e| e.to_string())?;
        for frame in &input.frames {
            writer.write_frame(frame).map_err(|e| e.to_string())?;
        }
        writer.finish().map_err(|e| e.to_string())?;
    }
    let attitudes: Option<Vec<_>> = sequence.samples.iter().map(|s| s.attitude).collect();
    let attitude_path = out.join("attitude.csv");
    if let Some(attitudes) = &attitudes {
        std::fs::write(&attitude_path, attitude_csv::write(attitudes))
            .map_err(|e| e.to_string())?;
    }
    // The oracle: every truth box, at the ROI runs' offset.
    let offset = options.qp_offset;
    let mut oracle = String::new();
    for (index, boxes) in input.boxes.iter().enumerate() {
        let rects: Vec<String> = boxes
            .iter()
            .map(|b| format!("[{},{},{},{},{offset}]", b.x, b.y, b.w, b.h))
            .collect();
        let _ = writeln!(
            oracle,
            "{{\"frame\":{index},\"rois\":[{}]}}",
            rects.join(",")
        );
    }
    let oracle_path = out.join("oracle.jsonl");
    std::fs::write(&oracle_path, oracle).map_err(|e| e.to_string())?;

    let mut runs: Vec<(String, f64, Vec<String>)> = Vec::new();
    for &kbps in &options.ladder_kbps {
        // Without regions: x264's own adaptive quantisation at its default strength.
        let args = ["--no-roi", "--aq-strength", "1"].map(String::from);
        runs.push(("no ROI".into(), kbps, args.to_vec()));
    }
    for &kbps in &options.kbps {
        // Without regions but at the ROI runs' AQ strength: how much of their gain is
        // the weaker variance AQ alone.
        let args = ["--no-roi", "--aq-strength", "0.01"].map(String::from);
        runs.push(("no ROI, AQ 0.01".into(), kbps, args.to_vec()));
        for detector in &options.detectors {
            let mut args = vec!["--detector".to_string(), detector.clone()];
            args.extend(["--qp-offset".into(), offset.to_string()]);
            args.extend(options.roi_args.iter().cloned());
            if options.focal_length_px > 0.0 {
                args.extend(["--focal".into(), options.focal_length_px.to_string()]);
            }
            if attitudes.is_some() {
                args.extend(["--attitude".into(), attitude_path.display().to_string()]);
            }
            runs.push((detector.clone(), kbps, args));
        }
        let mut args = vec!["--rois-from".to_string(), oracle_path.display().to_string()];
        args.extend(["--qp-offset".into(), offset.to_string()]);
        args.extend(options.roi_args.iter().cloned());
        runs.push(("oracle".into(), kbps, args));
    }
    let mut results = Vec::new();
    for (label, kbps, args) in runs {
        let name: String = format!("{label}-{kbps}")
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '.' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        let (stream, decoded) = (
            out.join(format!("{name}.h264")),
            out.join(format!("{name}.y4m")),
        );
        let output = Command::new(&options.roi_encode)
            .arg(&clip)
            .arg(&stream)
            .args(["--kbps", &kbps.to_string(), "--decoded"])
            .arg(&decoded)
            .args(&args)
            .output()
            .map_err(|e| format!("cannot run {}: {e}", options.roi_encode.display()))?;
        let stderr = String::from_utf8_lossy(&output.stderr);
        if !output.status.success() {
            return Err(format!("roi_encode {args:?} failed:\n{stderr}"));
        }
        let (real_kbps, offset_mb_percent, library_ms, encoder_ms) = parse_summary(&stderr)?;
        let (frame_db, box_db, box_ssim) = quality(&input, &read_y4m(&decoded)?)?;
        std::fs::remove_file(&decoded).ok();
        eprintln!(
            "encode-bench: {label} at {kbps} kbit/s: {real_kbps:.0} kbit/s, box {box_db:.2} dB"
        );
        results.push(RunResult {
            label,
            target_kbps: kbps,
            kbps: real_kbps,
            frame_db,
            box_db,
            box_ssim,
            offset_mb_percent,
            library_ms,
            encoder_ms,
        });
    }
    Ok(results)
}

/// The report: a Markdown table of every run, with the equivalent bitrate of the ROI
/// runs on the no-ROI ladder.
pub fn markdown(results: &[RunResult]) -> String {
    let ladder = ladder(results);
    let max = ladder.last().map_or(0.0, |l| l.0);
    let mut text = String::from(
        "| run | target kbit/s | kbit/s | frame dB | box dB | box SSIM | macroblocks offset | library ms/frame | encoder ms/frame | equivalent kbit/s | x real |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in results {
        let (equivalent, ratio) = if r.label == "no ROI" {
            ("–".to_string(), "–".to_string())
        } else {
            match equivalent_kbps(&ladder, r.box_db) {
                Some(e) => (format!("{e:.0}"), format!("{:.2}", e / r.kbps)),
                None => (format!("> {max:.0}"), format!("> {:.1}", max / r.kbps)),
            }
        };
        let _ = writeln!(
            text,
            "| {} | {:.0} | {:.0} | {:.2} | {:.2} | {:.3} | {:.1}% | {:.1} | {:.1} | {equivalent} | {ratio} |",
            r.label,
            r.target_kbps,
            r.kbps,
            r.frame_db,
            r.box_db,
            r.box_ssim,
            r.offset_mb_percent,
            r.library_ms,
            r.encoder_ms
        );
    }
    text
}

/// The runs as a result file's JSON, with the equivalent bitrate of each ROI run on the
/// no-ROI ladder and the provenance.
pub fn json(options: &EncodeBenchOptions, results: &[RunResult]) -> serde_json::Value {
    let ladder = ladder(results);
    let runs: Vec<serde_json::Value> = results
        .iter()
        .map(|r| {
            let equivalent = (r.label != "no ROI")
                .then(|| equivalent_kbps(&ladder, r.box_db))
                .flatten();
            serde_json::json!({
                "label": r.label,
                "target_kbps": r.target_kbps,
                "kbps": r.kbps,
                "frame_db": r.frame_db,
                "box_db": r.box_db,
                "box_ssim": r.box_ssim,
                "offset_mb_percent": r.offset_mb_percent,
                "library_ms": r.library_ms,
                "encoder_ms": r.encoder_ms,
                "equivalent_kbps": equivalent,
            })
        })
        .collect();
    serde_json::json!({
        "provenance": crate::results::provenance(),
        "dataset": options.dataset.display().to_string(),
        "frames": format!(
            "{}..{}",
            options.frames.start,
            if options.frames.end == usize::MAX { String::new() } else { options.frames.end.to_string() }
        ),
        "fps": options.fps.0,
        "qp_offset": options.qp_offset,
        "runs": runs,
    })
}

/// The no-ROI runs as (kbit/s, box dB), by rate: the curve equivalent bitrates are read on.
fn ladder(results: &[RunResult]) -> Vec<(f64, f64)> {
    let mut ladder: Vec<(f64, f64)> = results
        .iter()
        .filter(|r| r.label == "no ROI")
        .map(|r| (r.kbps, r.box_db))
        .collect();
    ladder.sort_by(|a, b| a.0.total_cmp(&b.0));
    ladder
}

/// The rate-quality plot: box PSNR against bitrate (log scale), one line per run label.
pub fn rate_quality_svg(results: &[RunResult], title: &str) -> String {
    let (width, height, margin) = (640.0, 420.0, 56.0);
    let kbps: Vec<f64> = results.iter().map(|r| r.kbps).collect();
    let dbs: Vec<f64> = results.iter().map(|r| r.box_db).collect();
    let (k0, k1) = (
        kbps.iter().cloned().fold(f64::MAX, f64::min).ln(),
        kbps.iter().cloned().fold(0.0, f64::max).ln(),
    );
    let (d0, d1) = (
        dbs.iter().cloned().fold(f64::MAX, f64::min).floor(),
        dbs.iter().cloned().fold(0.0, f64::max).ceil(),
    );
    let x = |k: f64| margin + (k.ln() - k0) / (k1 - k0).max(1e-9) * (width - 2.0 * margin);
    let y = |d: f64| height - margin - (d - d0) / (d1 - d0).max(1e-9) * (height - 2.0 * margin);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{margin}\" y=\"20\" font-size=\"14\">{title}</text>\n"
    );
    let _ = writeln!(
        svg,
        "<line x1=\"{margin}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"black\"/><line x1=\"{margin}\" y1=\"{margin}\" x2=\"{margin}\" y2=\"{0}\" stroke=\"black\"/>",
        height - margin,
        width - margin
    );
    let _ = writeln!(
        svg,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">kbit/s (log scale)</text><text x=\"14\" y=\"{}\" transform=\"rotate(-90 14 {})\" text-anchor=\"middle\">PSNR inside the truth boxes, dB</text>",
        width / 2.0,
        height - 14.0,
        height / 2.0,
        height / 2.0
    );
    let mut tick = 100.0f64;
    while tick <= 12800.0 {
        if tick.ln() >= k0 - 1e-9 && tick.ln() <= k1 + 1e-9 {
            let _ = writeln!(
                svg,
                "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{tick}</text>",
                x(tick),
                height - margin + 16.0
            );
        }
        tick *= 2.0;
    }
    let mut db: f64 = d0;
    while db <= d1 {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{db}</text><line x1=\"{margin}\" y1=\"{1:.1}\" x2=\"{}\" y2=\"{1:.1}\" stroke=\"#ddd\"/>",
            margin - 6.0,
            y(db),
            width - margin
        );
        db += 2.0;
    }
    let colours = [
        "black", "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
    ];
    let mut labels: Vec<&str> = Vec::new();
    for r in results {
        if !labels.contains(&r.label.as_str()) {
            labels.push(&r.label);
        }
    }
    for (index, label) in labels.iter().enumerate() {
        let colour = colours[index % colours.len()];
        let mut points: Vec<(f64, f64)> = results
            .iter()
            .filter(|r| r.label == *label)
            .map(|r| (x(r.kbps), y(r.box_db)))
            .collect();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        let path: Vec<String> = points
            .iter()
            .map(|(px, py)| format!("{px:.1},{py:.1}"))
            .collect();
        let _ = writeln!(
            svg,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\" points=\"{}\"/>",
            path.join(" ")
        );
        for (px, py) in &points {
            let _ = writeln!(
                svg,
                "<circle cx=\"{px:.1}\" cy=\"{py:.1}\" r=\"3\" fill=\"{colour}\"/>"
            );
        }
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" fill=\"{colour}\">{label}</text>",
            margin + 10.0,
            margin + 16.0 * index as f64
        );
    }
    svg + "</svg>\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equivalent_bitrate_interpolates_in_log_rate_and_says_when_off_the_ladder() {
        let ladder = [(100.0, 20.0), (400.0, 24.0), (1600.0, 26.0)];
        assert_eq!(equivalent_kbps(&ladder, 19.0), Some(100.0));
        let half = equivalent_kbps(&ladder, 22.0).unwrap();
        assert!((half - 200.0).abs() < 1e-9, "{half}");
        assert!((equivalent_kbps(&ladder, 26.0).unwrap() - 1600.0).abs() < 1e-9);
        assert_eq!(equivalent_kbps(&ladder, 27.0), None);
    }

    #[test]
    fn ssim_is_one_for_equal_regions_and_lower_for_noise() {
        let (w, h) = (32, 32);
        let a: Vec<u8> = (0..w * h).map(|i| ((i * 37) % 251) as u8).collect();
        let mut b = a.clone();
        let region = PixelBox {
            x: 4,
            y: 4,
            w: 20,
            h: 20,
        };
        assert!((region_ssim(&a, &b, w, h, region) - 1.0).abs() < 1e-12);
        for (i, v) in b.iter_mut().enumerate() {
            *v = v.wrapping_add((i % 7) as u8 * 9);
        }
        assert!(region_ssim(&a, &b, w, h, region) < 0.9);
        // A region smaller than a window is measured on the 8x8 window around it.
        let small = PixelBox {
            x: 30,
            y: 0,
            w: 2,
            h: 3,
        };
        assert!((region_ssim(&a, &a, w, h, small) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_summary_line_of_roi_encode_parses() {
        let line = "[libx264] info\nroi_encode: 60 frames, 413.2 kbit/s (target 400), 5.73% of macroblocks offset, library 21.30 ms and encoder 30.10 ms per frame, stream to x.h264\n";
        assert_eq!(parse_summary(line).unwrap(), (413.2, 5.73, 21.3, 30.1));
    }
}
