//! `mroi eval`: the paper's metrics through the library's own pipeline. For every
//! detector and every bandwidth share p = 5%, 15%, ..., 95%, one pipeline sees every
//! frame; an object is found when the union of the proposed rectangles covers at least
//! half of its box (ignored boxes, category 0, are not counted). Frames that only fill
//! a detector's history are skipped and counted.

use crate::dataset::{Dataset, GroundTruth, IGNORED};
use crate::metric::{is_found, BoxF};
use maritime_roi::{Config, DetectorKind, FrameView, Pipeline, Rect};
use std::fmt::Write as _;
use std::io::Write as _;

/// The bandwidth shares of R@p: 1% and 2% (below the paper's range: a radio link
/// carries a few percent of the video), then the paper's 5% ... 95%.
pub const SHARES: [f32; 12] = [
    0.01, 0.02, 0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95,
];
/// Index in [`SHARES`] of the paper's first share, 5%: the headline R@5, the share the
/// merged run, the pictures and the error statistics use.
pub const HEADLINE: usize = 2;

/// `R@5` for 0.05: a share's name in tables and JSON.
pub fn share_name(share: f32) -> String {
    format!("R@{}", (share * 100.0).round())
}

/// What to evaluate and how.
#[derive(Clone, Debug)]
pub struct Options {
    /// Detectors, in report order.
    pub detectors: Vec<DetectorKind>,
    /// Focal length in pixels for the horizon cutter (overrides the dataset's).
    pub focal_length_px: Option<f32>,
    /// Show a progress bar on standard error.
    pub progress: bool,
    /// Frames to keep for pictures (per detector).
    pub pictures: usize,
    /// Video frame numbers to keep pictures of instead (every one of them, in every
    /// sequence that has it); empty: the first [`Options::pictures`] of every 7th frame.
    pub picture_frames: Vec<i64>,
    /// The autoencoder's model (`None`: the library's built-in default).
    pub model: Option<maritime_roi::ModelSource>,
    /// Frame momentum (`None`: the library's default, 2).
    pub momentum: Option<u32>,
    /// Noise remover passes (`None`: the library's default, 3).
    pub noise_passes: Option<u32>,
    /// The grid's per-row calibration (`None`: the library's default).
    pub calibrate: Option<bool>,
    /// `Config::whole_objects` (None = the library's default).
    pub whole_objects: Option<u32>,
    /// Camera-motion compensation (`None`: the library's default).
    pub motion: Option<maritime_roi::Motion>,
    /// The colour contrast's weights of the error map (`None`: the library's default).
    pub color_contrast: Option<maritime_roi::ColorContrast>,
    /// The grid's local contrast in unevenly lit frames (`None`: the library's default).
    pub local_contrast: Option<maritime_roi::LocalContrast>,
    /// The autoencoder's online fit of its scale (`None`: the library's default).
    pub scale_fit: Option<bool>,
    /// `Config::merge` of the runs per share (`None`: off; the 5% run beside them
    /// always merges).
    pub merge: Option<bool>,
    /// `Config::max_rois` (`None`: the library's default, no limit).
    pub max_rois: Option<u32>,
    /// `Config::max_regions` (`None`: the library's default, off).
    pub max_regions: Option<u32>,
    /// Frames at the start of every sequence that are pushed but not scored, so that
    /// detectors with different histories are scored on the same frames.
    pub warmup: usize,
}

/// A frame kept for a picture: analysis luma, error map, rectangles and boxes.
pub struct Picture {
    /// The sequence it belongs to.
    pub sequence: String,
    /// Image id.
    pub id: u64,
    /// Analysis width and height.
    pub size: (usize, usize),
    /// Input pixels per analysis pixel.
    pub downscale: u32,
    /// Analysis luma.
    pub luma: Vec<u8>,
    /// The error map the grid saw (before the noise remover, detector units).
    pub error: Vec<f32>,
    /// Proposed rectangles at p = 5%, input pixels.
    pub rects: Vec<Rect>,
    /// Ground-truth boxes, input pixels.
    pub boxes: Vec<GroundTruth>,
}

/// One detector's results.
pub struct DetectorResult {
    /// Which detector.
    pub detector: DetectorKind,
    /// Objects found at each share of [`SHARES`].
    pub found: [usize; SHARES.len()],
    /// Objects counted (in evaluated frames, not ignored).
    pub objects: usize,
    /// Frames evaluated.
    pub frames: usize,
    /// Frames skipped while the detector filled its history.
    pub skipped: usize,
    /// Rectangles at p = 5% without merging, summed over frames.
    pub boxes_unmerged: usize,
    /// Rectangles at p = 5% with merging, summed over frames.
    pub boxes_merged: usize,
    /// Share of the frame the union of the rectangles at p = 5% (without merging)
    /// covers, summed over frames.
    pub area_share: f64,
    /// Error inside ground-truth boxes and elsewhere: sums and pixel counts.
    error_in: (f64, u64),
    error_out: (f64, u64),
    /// Recall at p = 5% with merging.
    pub found_merged: usize,
    /// Frames kept for pictures.
    pub pictures: Vec<Picture>,
    /// The same counts per sequence, in dataset order (sequences with a scored frame).
    pub sequences: Vec<SequenceResult>,
}

/// One detector's counts on one sequence.
#[derive(Clone, Debug)]
pub struct SequenceResult {
    /// The sequence's name (its video, or its image for a single image).
    pub name: String,
    /// Objects found at each share of [`SHARES`].
    pub found: [usize; SHARES.len()],
    /// Objects counted.
    pub objects: usize,
    /// Frames evaluated.
    pub frames: usize,
}

impl SequenceResult {
    /// Recall at share index `i`.
    pub fn recall(&self, i: usize) -> f64 {
        recall(self.found[i], self.objects)
    }

    /// Mean recall over the paper's shares, 5% ... 95%.
    pub fn average_recall(&self) -> f64 {
        average_recall(|i| self.recall(i))
    }

    /// The cells of its per-sequence table row after the names: ` R@1 | R@2 | R@5 | AR |
    /// frames | objects |`, recalls in percent.
    pub fn table_cells(&self) -> String {
        format!(
            " {:.1} | {:.1} | {:.1} | {:.1} | {} | {} |",
            100.0 * self.recall(0),
            100.0 * self.recall(1),
            100.0 * self.recall(HEADLINE),
            100.0 * self.average_recall(),
            self.frames,
            self.objects
        )
    }
}

/// `found` of `objects` as a fraction (0 without objects).
pub(crate) fn recall(found: usize, objects: usize) -> f64 {
    if objects == 0 {
        0.0
    } else {
        found as f64 / objects as f64
    }
}

/// The mean of `recall` (by share index) over the paper's shares, 5% ... 95% (AR).
pub(crate) fn average_recall(recall: impl Fn(usize) -> f64) -> f64 {
    let paper = HEADLINE..SHARES.len();
    paper.clone().map(recall).sum::<f64>() / paper.len() as f64
}

impl DetectorResult {
    fn new(detector: DetectorKind) -> Self {
        Self {
            detector,
            found: [0; SHARES.len()],
            objects: 0,
            frames: 0,
            skipped: 0,
            boxes_unmerged: 0,
            boxes_merged: 0,
            area_share: 0.0,
            error_in: (0.0, 0),
            error_out: (0.0, 0),
            found_merged: 0,
            pictures: Vec::new(),
            sequences: Vec::new(),
        }
    }

    /// Recall at share index `i`.
    pub fn recall(&self, i: usize) -> f64 {
        recall(self.found[i], self.objects)
    }

    /// Mean recall over the paper's shares, 5% ... 95% (the paper's AR).
    pub fn average_recall(&self) -> f64 {
        average_recall(|i| self.recall(i))
    }

    /// Recall at 5% with merging.
    pub fn recall_merged(&self) -> f64 {
        recall(self.found_merged, self.objects)
    }

    /// Mean error inside boxes (err_b), elsewhere (err_r); grey levels for frame
    /// differencing, the mean filter and the autoencoder, standard deviations for the
    /// mixture, units of its predicted scale for an autoencoder that predicts one.
    pub fn errors(&self) -> (f64, f64) {
        let mean = |(sum, count): (f64, u64)| if count == 0 { 0.0 } else { sum / count as f64 };
        (mean(self.error_in), mean(self.error_out))
    }

    fn per_frame(&self, total: usize) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            total as f64 / self.frames as f64
        }
    }

    /// Mean rectangles per frame at 5%: (without merging, with merging).
    pub fn mean_boxes(&self) -> (f64, f64) {
        (
            self.per_frame(self.boxes_unmerged),
            self.per_frame(self.boxes_merged),
        )
    }
}

/// Every detector's results on a dataset, and the rectangles behind R@5.
pub struct Report {
    /// Per detector.
    pub results: Vec<DetectorResult>,
    /// Frames in the dataset.
    pub frames: usize,
    /// For `--dump-rois`: (image id, detector, rectangles at 5%), evaluated frames only.
    pub dumped: Vec<(u64, DetectorKind, Vec<Rect>)>,
    /// Per sequence, the objects a selection of each share's cells can find at all
    /// ([`crate::metric::reachable`]), on the frames the first detector scored.
    pub reachable: Vec<SequenceResult>,
}

fn to_boxes(rects: &[Rect]) -> Vec<BoxF> {
    rects
        .iter()
        .map(|r| BoxF::new(r.x as f64, r.y as f64, r.width as f64, r.height as f64))
        .collect()
}

/// Pipelines of one detector for one sequence: one per share, and a merging one at 5%.
struct Runs {
    by_share: Vec<Pipeline>,
    merged: Pipeline,
}

fn config(
    options: &Options,
    detector: DetectorKind,
    (width, height): (u32, u32),
    format: maritime_roi::PixelFormat,
    focal: f32,
) -> Config {
    let mut config = Config::new(width, height, format);
    config.detector = detector;
    config.focal_length_px = focal;
    if detector == DetectorKind::Autoencoder {
        // The library re-targets the model to each sequence's analysis size at create.
        config.model = options.model.clone();
    }
    config.momentum = options.momentum.unwrap_or(config.momentum);
    config.noise_passes = options.noise_passes.unwrap_or(config.noise_passes);
    config.calibrate = options.calibrate.unwrap_or(config.calibrate);
    config.whole_objects = options.whole_objects.unwrap_or(config.whole_objects);
    config.motion = options.motion.unwrap_or(config.motion);
    config.color_contrast = options.color_contrast.unwrap_or(config.color_contrast);
    config.local_contrast = options.local_contrast.unwrap_or(config.local_contrast);
    config.scale_fit = options.scale_fit.unwrap_or(config.scale_fit);
    config.max_rois = options.max_rois.unwrap_or(config.max_rois);
    config.max_regions = options.max_regions.unwrap_or(config.max_regions);
    config
}

/// Runs the evaluation.
pub fn evaluate(dataset: &Dataset, options: &Options) -> Result<Report, String> {
    let mut results: Vec<DetectorResult> = options
        .detectors
        .iter()
        .map(|&d| DetectorResult::new(d))
        .collect();
    let mut dumped = Vec::new();
    let mut reachable = Vec::new();
    let total = dataset.frame_count();
    let focal = options
        .focal_length_px
        .or(dataset.focal_length_px)
        .unwrap_or(0.0);
    let mut done = 0;
    for sequence in &dataset.sequences {
        let Some(first) = sequence.samples.first() else {
            continue;
        };
        let mut runs: Vec<Option<Runs>> = (0..options.detectors.len()).map(|_| None).collect();
        let (cells, budgets) = cells_and_budgets(options, (first.width, first.height))?;
        let mut reached = SequenceResult {
            name: sequence.name.clone(),
            found: [0; SHARES.len()],
            objects: 0,
            frames: 0,
        };
        for (position, sample) in sequence.samples.iter().enumerate() {
            if (sample.width, sample.height) != (first.width, first.height) {
                return Err(format!(
                    "image {} is {}x{}, but its sequence {} is {}x{}",
                    sample.id,
                    sample.width,
                    sample.height,
                    sequence.name,
                    first.width,
                    first.height
                ));
            }
            let (format, pixels) = dataset.pixels(sample)?;
            let view = FrameView::packed(format, sample.width, sample.height, &pixels).ok_or_else(
                || {
                    format!(
                        "image {}: too few pixels for {}x{}",
                        sample.id, sample.width, sample.height
                    )
                },
            )?;
            for (index, &detector) in options.detectors.iter().enumerate() {
                let run = match &mut runs[index] {
                    Some(run) => run,
                    slot => {
                        let make = |share: f32, merge: bool| {
                            let size = (sample.width, sample.height);
                            let mut c = config(options, detector, size, format, focal);
                            c.bandwidth = share;
                            c.merge = merge || options.merge.unwrap_or(false);
                            Pipeline::new(&c).map_err(|e| format!("{}: {e}", sequence.name))
                        };
                        let by_share = SHARES
                            .iter()
                            .map(|&p| make(p, false))
                            .collect::<Result<_, _>>()?;
                        slot.insert(Runs {
                            by_share,
                            merged: make(SHARES[HEADLINE], true)?,
                        })
                    }
                };
                for pipeline in run
                    .by_share
                    .iter_mut()
                    .chain(std::iter::once(&mut run.merged))
                {
                    pipeline
                        .push_frame(&view, sample.attitude.as_ref())
                        .map_err(|e| format!("image {}: {e}", sample.id))?;
                }
                if position < options.warmup {
                    results[index].skipped += 1;
                    continue;
                }
                score_frame(&mut results[index], run, &sequence.name, sample, options);
                if run.by_share[HEADLINE].is_ready() {
                    let rois = run.by_share[HEADLINE].rois().to_vec();
                    dumped.push((sample.id, detector, rois));
                }
            }
            let scored = runs[0]
                .as_ref()
                .is_some_and(|run| run.by_share[HEADLINE].is_ready());
            if position >= options.warmup && scored {
                let objects = objects_of(sample);
                reached.frames += 1;
                reached.objects += objects.len();
                for (found, &budget) in reached.found.iter_mut().zip(&budgets) {
                    *found += crate::metric::reachable(&objects, &cells, budget);
                }
            }
            done += 1;
            if options.progress {
                progress(done, total);
            }
        }
        if reached.frames > 0 {
            reachable.push(reached);
        }
    }
    if options.progress {
        eprintln!();
    }
    Ok(Report {
        results,
        frames: total,
        dumped,
        reachable,
    })
}

/// Appends `theirs` to `mine`, a name that `mine` already has marked with `label` (the
/// folder it came from).
fn append_sequences(mine: &mut Vec<SequenceResult>, theirs: Vec<SequenceResult>, label: &str) {
    for mut sequence in theirs {
        if mine.iter().any(|m| m.name == sequence.name) {
            sequence.name = format!("{} ({label})", sequence.name);
        }
        mine.push(sequence);
    }
}

/// The objects of a frame that the metric counts (category 0 ignored).
fn objects_of(sample: &crate::dataset::Sample) -> Vec<BoxF> {
    sample
        .boxes
        .iter()
        .filter(|b| b.category != IGNORED)
        .map(|b| BoxF::new(b.x, b.y, b.w, b.h))
        .collect()
}

/// The grid's cells on a frame of `size` (as the first detector's configuration places
/// them) and the cells each share selects.
fn cells_and_budgets(
    options: &Options,
    size: (u32, u32),
) -> Result<(Vec<BoxF>, [usize; SHARES.len()]), String> {
    let detector = options
        .detectors
        .first()
        .copied()
        .unwrap_or(DetectorKind::FrameDiff);
    let mut c = config(
        options,
        detector,
        size,
        maritime_roi::PixelFormat::Gray8,
        0.0,
    );
    let layout = c.layout().map_err(|e| e.to_string())?;
    let cells = crate::metric::grid_cells(
        size,
        layout.downscale,
        c.grid_cols as usize,
        c.grid_rows as usize,
    );
    let mut budgets = [0; SHARES.len()];
    for (budget, &share) in budgets.iter_mut().zip(&SHARES) {
        c.bandwidth = share;
        *budget = c.layout().map_err(|e| e.to_string())?.selected_cells;
    }
    Ok((cells, budgets))
}

fn score_frame(
    result: &mut DetectorResult,
    run: &Runs,
    sequence: &str,
    sample: &crate::dataset::Sample,
    options: &Options,
) {
    let headline = &run.by_share[HEADLINE];
    if !headline.is_ready() {
        result.skipped += 1;
        return;
    }
    result.frames += 1;
    let objects = objects_of(sample);
    result.objects += objects.len();
    if result.sequences.last().is_none_or(|s| s.name != sequence) {
        result.sequences.push(SequenceResult {
            name: sequence.to_string(),
            found: [0; SHARES.len()],
            objects: 0,
            frames: 0,
        });
    }
    let by_sequence = result.sequences.last_mut().unwrap();
    by_sequence.frames += 1;
    by_sequence.objects += objects.len();
    for (i, pipeline) in run.by_share.iter().enumerate() {
        let proposals = to_boxes(pipeline.rois());
        let found = objects.iter().filter(|o| is_found(o, &proposals)).count();
        result.found[i] += found;
        by_sequence.found[i] += found;
    }
    let merged = to_boxes(run.merged.rois());
    result.found_merged += objects.iter().filter(|o| is_found(o, &merged)).count();
    result.boxes_unmerged += headline.rois().len();
    result.boxes_merged += run.merged.rois().len();
    let frame = BoxF::new(0.0, 0.0, sample.width as f64, sample.height as f64);
    result.area_share += crate::metric::coverage(&frame, &to_boxes(headline.rois()));

    // err_b / err_r on the error map the grid saw, in grey levels or sigmas.
    let layout = headline.layout();
    let (width, d) = (layout.analysis_width, layout.downscale as f64);
    let scale = if headline.error_is_intensity() {
        255.0
    } else {
        1.0
    };
    let mut inside = vec![false; layout.analysis_pixels()];
    for o in &objects {
        let (x0, x1) = (
            (o.x / d).floor() as usize,
            (((o.x + o.w) / d).ceil() as usize).min(width),
        );
        let (y0, y1) = (
            (o.y / d).floor() as usize,
            (((o.y + o.h) / d).ceil() as usize).min(layout.analysis_height),
        );
        for y in y0..y1 {
            inside[y * width + x0.min(x1)..y * width + x1].fill(true);
        }
    }
    for (&e, &is_in) in headline.error_map().iter().zip(&inside) {
        let target = if is_in {
            &mut result.error_in
        } else {
            &mut result.error_out
        };
        target.0 += (e * scale) as f64;
        target.1 += 1;
    }
    let keep = match options.picture_frames.is_empty() {
        true => result.pictures.len() < options.pictures && result.frames % 7 == 1,
        false => options.picture_frames.contains(&sample.frame_no),
    };
    if keep {
        result.pictures.push(Picture {
            sequence: sequence.to_string(),
            id: sample.id,
            size: (layout.analysis_width, layout.analysis_height),
            downscale: layout.downscale,
            luma: analysis_luma(headline.analysis_frame(), layout.analysis_pixels()),
            error: headline.error_map().to_vec(),
            rects: headline.rois().to_vec(),
            boxes: sample.boxes.clone(),
        });
    }
}

/// The analysis frame's luma: the frame itself, or for an RGB model's three planes
/// their BT.601 luma with the library's weights.
fn analysis_luma(frame: &[u8], pixels: usize) -> Vec<u8> {
    if frame.len() < 3 * pixels {
        return frame[..pixels].to_vec();
    }
    let (r, rest) = frame.split_at(pixels);
    let (g, b) = rest.split_at(pixels);
    r.iter()
        .zip(g)
        .zip(b)
        .map(|((&r, &g), &b)| ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8)
        .collect()
}

fn progress(done: usize, total: usize) {
    let width = 40;
    let filled = done * width / total.max(1);
    eprint!(
        "\r[{}{}] {done}/{total} frames",
        "#".repeat(filled),
        ".".repeat(width - filled)
    );
    let _ = std::io::stderr().flush();
}

impl Report {
    /// Adds the results of `other` (the same detectors on another folder); a sequence
    /// whose name this report already holds (frames of one video split between folders)
    /// is renamed `NAME (label)`, so that the per-sequence table and JSON keep both.
    pub fn absorb(&mut self, other: Report, label: &str) {
        for (mine, theirs) in self.results.iter_mut().zip(other.results) {
            for (a, b) in mine.found.iter_mut().zip(theirs.found) {
                *a += b;
            }
            mine.objects += theirs.objects;
            mine.frames += theirs.frames;
            mine.skipped += theirs.skipped;
            mine.boxes_unmerged += theirs.boxes_unmerged;
            mine.boxes_merged += theirs.boxes_merged;
            mine.area_share += theirs.area_share;
            mine.error_in.0 += theirs.error_in.0;
            mine.error_in.1 += theirs.error_in.1;
            mine.error_out.0 += theirs.error_out.0;
            mine.error_out.1 += theirs.error_out.1;
            mine.found_merged += theirs.found_merged;
            mine.pictures.extend(theirs.pictures);
            append_sequences(&mut mine.sequences, theirs.sequences, label);
        }
        self.frames += other.frames;
        self.dumped.extend(other.dumped);
        append_sequences(&mut self.reachable, other.reachable, label);
    }

    /// Per sequence, R@1, R@2 and R@5 that a selection of the budget's cells can reach
    /// at all ([`Report::reachable`]), Markdown.
    pub fn reachable_table(&self) -> String {
        let mut out = String::from(
            "| sequence | R@1 | R@2 | R@5 | frames | objects |\n|---|---:|---:|---:|---:|---:|\n",
        );
        for s in &self.reachable {
            let _ = writeln!(
                out,
                "| {} | {:.1} | {:.1} | {:.1} | {} | {} |",
                s.name,
                100.0 * s.recall(0),
                100.0 * s.recall(1),
                100.0 * s.recall(HEADLINE),
                s.frames,
                s.objects
            );
        }
        out
    }

    /// The table of the paper's metrics, Markdown.
    pub fn table(&self) -> String {
        let mut out = String::from("| detector |");
        for p in SHARES {
            let _ = write!(out, " {} |", share_name(p));
        }
        out += " AR | #B | R@5 merged | #B merged | err_b | err_r | delta | frames | skipped | objects |\n|---|";
        out += &"---:|".repeat(SHARES.len() + 10);
        out += "\n";
        for r in &self.results {
            let _ = write!(out, "| {} |", r.detector.name());
            for i in 0..SHARES.len() {
                let _ = write!(out, " {:.1} |", 100.0 * r.recall(i));
            }
            let (unmerged, merged) = r.mean_boxes();
            let (err_b, err_r) = r.errors();
            let _ = writeln!(
                out,
                " {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {} | {} | {} |",
                100.0 * r.average_recall(),
                unmerged,
                100.0 * r.recall_merged(),
                merged,
                err_b,
                err_r,
                err_b - err_r,
                r.frames,
                r.skipped,
                r.objects
            );
        }
        out
    }

    /// The per-sequence table, Markdown: R@1, R@2, R@5 and AR of every detector on
    /// every sequence that had a scored frame (single images, which fill no history,
    /// have none), sequences in dataset order.
    pub fn sequence_table(&self) -> String {
        let mut out = String::from(
            "| sequence | detector | R@1 | R@2 | R@5 | AR | frames | objects |\n|---|---|---:|---:|---:|---:|---:|---:|\n",
        );
        let mut names: Vec<&str> = Vec::new();
        for r in &self.results {
            for s in &r.sequences {
                if !names.contains(&s.name.as_str()) {
                    names.push(&s.name);
                }
            }
        }
        for name in names {
            for r in &self.results {
                let Some(s) = r.sequences.iter().find(|s| s.name == name) else {
                    continue;
                };
                let _ = writeln!(out, "| {name} | {} |{}", r.detector.name(), s.table_cells());
            }
        }
        out
    }

    /// The machine-readable result: per detector `R@5` ... `R@95` and `AR` as fractions,
    /// box counts, errors and frame counts.
    pub fn json(&self, dataset: &str) -> serde_json::Value {
        let mut detectors = serde_json::Map::new();
        for r in &self.results {
            let mut entry = serde_json::Map::new();
            for (i, p) in SHARES.iter().enumerate() {
                entry.insert(share_name(*p), r.recall(i).into());
            }
            let (unmerged, merged) = r.mean_boxes();
            let (err_b, err_r) = r.errors();
            entry.insert("AR".into(), r.average_recall().into());
            entry.insert("R@5_merged".into(), r.recall_merged().into());
            entry.insert("boxes_per_frame".into(), unmerged.into());
            entry.insert("boxes_per_frame_merged".into(), merged.into());
            entry.insert(
                "area_share".into(),
                (r.area_share / r.frames.max(1) as f64).into(),
            );
            entry.insert("err_b".into(), err_b.into());
            entry.insert("err_r".into(), err_r.into());
            entry.insert("delta".into(), (err_b - err_r).into());
            entry.insert("objects".into(), r.objects.into());
            entry.insert("frames_evaluated".into(), r.frames.into());
            entry.insert("frames_skipped".into(), r.skipped.into());
            let sequences: serde_json::Map<String, serde_json::Value> = r
                .sequences
                .iter()
                .map(|s| {
                    let mut by_share = serde_json::Map::new();
                    for (i, p) in SHARES.iter().enumerate() {
                        by_share.insert(share_name(*p), s.recall(i).into());
                    }
                    by_share.insert("AR".into(), s.average_recall().into());
                    by_share.insert("objects".into(), s.objects.into());
                    by_share.insert("frames_evaluated".into(), s.frames.into());
                    (s.name.clone(), by_share.into())
                })
                .collect();
            entry.insert("sequences".into(), sequences.into());
            detectors.insert(r.detector.name().into(), entry.into());
        }
        let reachable: serde_json::Map<String, serde_json::Value> = self
            .reachable
            .iter()
            .map(|s| {
                let by_share: serde_json::Map<String, serde_json::Value> = SHARES
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (share_name(*p), s.recall(i).into()))
                    .collect();
                (s.name.clone(), by_share.into())
            })
            .collect();
        serde_json::json!({
            "dataset": dataset,
            "frames": self.frames,
            "shares": SHARES.iter().map(|&p| p as f64).collect::<Vec<_>>(),
            "metric": "an object is found when the union of the rectangles covers >= 50% of its box; category 0 ignored",
            "detectors": detectors,
            "reachable": reachable,
        })
    }

    /// `--dump-rois`: one JSON line per evaluated frame and detector, the rectangles at 5%.
    pub fn dump_lines(&self) -> String {
        let mut out = String::new();
        for (id, detector, rects) in &self.dumped {
            let list: Vec<serde_json::Value> = rects
                .iter()
                .map(|r| serde_json::json!([r.x, r.y, r.width, r.height, r.score]))
                .collect();
            let line = serde_json::json!({"image_id": id, "detector": detector.name(), "bandwidth": 0.05, "rois": list});
            out += &line.to_string();
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::{analysis_luma, DetectorResult, Report, SequenceResult};
    use maritime_roi::DetectorKind;

    fn report(name: &str, found: usize) -> Report {
        let mut result = DetectorResult::new(DetectorKind::FrameDiff);
        let mut sequence = SequenceResult {
            name: name.into(),
            found: [0; super::SHARES.len()],
            objects: 10,
            frames: 1,
        };
        sequence.found[super::HEADLINE] = found;
        result.sequences.push(sequence);
        let reachable = result.sequences.clone();
        Report {
            results: vec![result],
            frames: 1,
            dumped: Vec::new(),
            reachable,
        }
    }

    #[test]
    fn two_folders_of_one_video_keep_a_row_each() {
        // The North Sea video's frames 0-40 and 41-59 in two folders: both sequences
        // are named after the video.
        let mut pooled = report("NorthSea.MP4", 3);
        pooled.absorb(report("NorthSea.MP4", 7), "ns-val");
        pooled.absorb(report("other.MP4", 5), "third");
        let table = pooled.sequence_table();
        assert!(
            table.contains("| NorthSea.MP4 | frame_diff | 0.0 | 0.0 | 30.0 |"),
            "{table}"
        );
        assert!(
            table.contains("| NorthSea.MP4 (ns-val) | frame_diff | 0.0 | 0.0 | 70.0 |"),
            "{table}"
        );
        assert!(table.contains("| other.MP4 | frame_diff |"), "{table}");
        let json = pooled.json("x");
        let sequences = &json["detectors"]["frame_diff"]["sequences"];
        assert_eq!(sequences.as_object().unwrap().len(), 3);
        assert_eq!(sequences["NorthSea.MP4 (ns-val)"]["R@5"], 0.7);
        assert_eq!(json["reachable"]["NorthSea.MP4 (ns-val)"]["R@5"], 0.7);
        assert!(pooled
            .reachable_table()
            .contains("| NorthSea.MP4 (ns-val) | 0.0 | 0.0 | 70.0 | 1 | 10 |"));
    }

    #[test]
    fn pictures_of_an_rgb_model_show_its_frames_luma() {
        // One luma plane passes through; three planes become BT.601 luma.
        assert_eq!(analysis_luma(&[1, 2, 3], 3), [1, 2, 3]);
        // Planes R, G, B of three pixels: red, green, blue.
        let planes = [255, 0, 0, 0, 255, 0, 0, 0, 255];
        assert_eq!(analysis_luma(&planes, 3), [77, 149, 29]);
    }
}
