//! Scoring a predictions file against annotations: what `mroi eval --predictions` and
//! the benchmark server (`mroi serve`) compute, with one code path.
//!
//! The file is `mroi eval --dump-rois`'s format: JSON lines, one per frame, with
//! `image_id`, optionally `detector` or `method` (one name for the whole file), and
//! `rois` as `[x, y, w, h, score]` in input pixels. R@p takes, in every frame, the
//! rectangles in order of falling score (ties in file order) as long as their union
//! covers at most p of the frame (rounded to whole cells of the paper's 48 x 27 grid,
//! [`budget`]), so a file of rectangles for 5% also gives R@1 and
//! R@2 (its best-scored part), and R@p above what its rectangles cover counts all of
//! them. An object is found as in `mroi eval` ([`crate::metric::is_found`]).

use crate::dataset::{Dataset, IGNORED};
use crate::eval::{average_recall, recall, share_name, SequenceResult, SHARES};
use crate::metric::{is_found, BoxF};
use serde_json::Value;
use std::collections::HashMap;
use std::fmt::Write as _;

/// Most rectangles one frame may have (a 48 x 27 grid has 1,296 cells; merged
/// rectangles are fewer): bounds the time one frame's scoring takes.
pub const MAX_RECTS_PER_FRAME: usize = 1000;

/// What is wrong with a predictions file, and on which line (1-based) where one line is
/// to blame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputError {
    /// The line, when one line is at fault.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl InputError {
    fn at(line: usize, message: impl Into<String>) -> Self {
        Self {
            line: Some(line),
            message: message.into(),
        }
    }

    fn whole(message: impl Into<String>) -> Self {
        Self {
            line: None,
            message: message.into(),
        }
    }
}

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

/// A proposed rectangle with its score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoredRect {
    /// Where, input pixels.
    pub rect: BoxF,
    /// How likely it holds something; higher first.
    pub score: f64,
}

/// One line of the file: a frame's rectangles.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePredictions {
    /// The image (COCO id, or frame number of a clip).
    pub image_id: u64,
    /// Its line in the file (1-based).
    pub line: usize,
    /// The rectangles as given.
    pub rects: Vec<ScoredRect>,
}

/// A parsed predictions file.
#[derive(Clone, Debug, PartialEq)]
pub struct Predictions {
    /// The method the file names (`method` or `detector`), if it names one.
    pub method: Option<String>,
    /// Its frames, in file order.
    pub frames: Vec<FramePredictions>,
}

fn finite(value: &Value) -> Option<f64> {
    value.as_f64().filter(|v| v.is_finite())
}

/// Parses a predictions file; every error names its line. Checks what the file alone
/// can show: JSON, fields, numbers (finite, width and height positive, x and y not
/// negative), one method name, each image once, at most [`MAX_RECTS_PER_FRAME`].
pub fn parse(text: &str) -> Result<Predictions, InputError> {
    let mut method: Option<(String, usize)> = None;
    let mut frames = Vec::new();
    let mut lines_of: HashMap<u64, usize> = HashMap::new();
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let json: Value = serde_json::from_str(raw)
            .map_err(|e| InputError::at(line, format!("not valid JSON: {e}")))?;
        if !json.is_object() {
            return Err(InputError::at(line, "not a JSON object"));
        }
        let image_id = json["image_id"]
            .as_u64()
            .ok_or_else(|| InputError::at(line, "no integer \"image_id\""))?;
        if let Some(first) = lines_of.insert(image_id, line) {
            return Err(InputError::at(
                line,
                format!("image {image_id} was already given on line {first}"),
            ));
        }
        let name = match (json.get("method"), json.get("detector")) {
            (Some(m), _) | (None, Some(m)) => Some(m.as_str().ok_or_else(|| {
                InputError::at(line, "\"method\" (or \"detector\") is not a string")
            })?),
            (None, None) => None,
        };
        match (&method, name) {
            (Some((first, first_line)), Some(name)) if first != name => {
                return Err(InputError::at(
                    line,
                    format!(
                        "method {name:?} differs from {first:?} on line {first_line}: one file holds one method"
                    ),
                ))
            }
            (None, Some(name)) => method = Some((name.to_string(), line)),
            _ => {}
        }
        let rois = json["rois"]
            .as_array()
            .ok_or_else(|| InputError::at(line, "no \"rois\" array"))?;
        if rois.len() > MAX_RECTS_PER_FRAME {
            return Err(InputError::at(
                line,
                format!(
                    "{} rectangles; at most {MAX_RECTS_PER_FRAME} per frame",
                    rois.len()
                ),
            ));
        }
        let rects = rois
            .iter()
            .enumerate()
            .map(|(i, roi)| {
                parse_rect(roi).map_err(|e| InputError::at(line, format!("roi {}: {e}", i + 1)))
            })
            .collect::<Result<_, _>>()?;
        frames.push(FramePredictions {
            image_id,
            line,
            rects,
        });
    }
    if frames.is_empty() {
        return Err(InputError::whole("the file holds no predictions"));
    }
    Ok(Predictions {
        method: method.map(|(name, _)| name),
        frames,
    })
}

fn parse_rect(roi: &Value) -> Result<ScoredRect, String> {
    let values = roi
        .as_array()
        .filter(|v| v.len() == 5)
        .ok_or("not an array [x, y, w, h, score]")?;
    let mut numbers = [0.0; 5];
    for (slot, (value, name)) in numbers
        .iter_mut()
        .zip(values.iter().zip(["x", "y", "w", "h", "score"]))
    {
        *slot = finite(value).ok_or(format!("{name} is not a finite number: {value}"))?;
    }
    let [x, y, w, h, score] = numbers;
    if x < 0.0 || y < 0.0 {
        return Err(format!("negative position ({x}, {y})"));
    }
    if w <= 0.0 || h <= 0.0 {
        return Err(format!("width and height must be positive, not {w} x {h}"));
    }
    Ok(ScoredRect {
        rect: BoxF::new(x, y, w, h),
        score,
    })
}

/// A frame of the benchmark: its size, its objects, and whether it is scored.
#[derive(Clone, Debug)]
struct BenchmarkFrame {
    sequence: usize,
    width: u32,
    height: u32,
    objects: Vec<BoxF>,
    scored: bool,
}

/// The annotations predictions are scored against (the server keeps them hidden).
#[derive(Clone, Debug)]
pub struct Benchmark {
    /// Frames at the start of each sequence that are not scored (they fill a
    /// detector's history); lines for them are accepted and left out.
    pub warmup: usize,
    /// Sequence names, in dataset order.
    pub sequences: Vec<String>,
    frames: HashMap<u64, BenchmarkFrame>,
    /// Scored image ids, in dataset order.
    scored: Vec<u64>,
}

impl Benchmark {
    /// The benchmark of the datasets' annotations (their pixels are not read), scoring
    /// each sequence from frame `warmup` on; image ids must be unique across them.
    pub fn new(datasets: &[Dataset], warmup: usize) -> Result<Self, String> {
        let mut benchmark = Self {
            warmup,
            sequences: Vec::new(),
            frames: HashMap::new(),
            scored: Vec::new(),
        };
        for dataset in datasets {
            for sequence in &dataset.sequences {
                let index = benchmark.sequences.len();
                benchmark.sequences.push(sequence.name.clone());
                for (position, sample) in sequence.samples.iter().enumerate() {
                    let frame = BenchmarkFrame {
                        sequence: index,
                        width: sample.width,
                        height: sample.height,
                        objects: sample
                            .boxes
                            .iter()
                            .filter(|b| b.category != IGNORED)
                            .map(|b| BoxF::new(b.x, b.y, b.w, b.h))
                            .collect(),
                        scored: position >= warmup,
                    };
                    if frame.scored {
                        benchmark.scored.push(sample.id);
                    }
                    if benchmark.frames.insert(sample.id, frame).is_some() {
                        return Err(format!(
                            "image id {} appears twice in the annotations",
                            sample.id
                        ));
                    }
                }
            }
        }
        if benchmark.scored.is_empty() {
            return Err(format!(
                "the annotations have no frame to score (warm-up {warmup} frames per sequence)"
            ));
        }
        Ok(benchmark)
    }

    /// Frames scored.
    pub fn scored_frames(&self) -> usize {
        self.scored.len()
    }

    /// The scored frames in dataset order: (image id, sequence index, objects).
    pub fn scored(&self) -> impl Iterator<Item = (u64, usize, usize)> + '_ {
        self.scored.iter().map(|id| {
            let frame = &self.frames[id];
            (*id, frame.sequence, frame.objects.len())
        })
    }

    /// Objects in the scored frames.
    pub fn objects(&self) -> usize {
        self.scored
            .iter()
            .map(|id| self.frames[id].objects.len())
            .sum()
    }

    /// Checks a parsed file against the annotations: every image known, every
    /// rectangle inside its frame, no scored frame missing.
    pub fn check(&self, predictions: &Predictions) -> Result<(), InputError> {
        let mut given = std::collections::HashSet::new();
        for frame in &predictions.frames {
            let Some(known) = self.frames.get(&frame.image_id) else {
                return Err(InputError::at(
                    frame.line,
                    format!("image {} is not in the benchmark", frame.image_id),
                ));
            };
            let (width, height) = (known.width as f64, known.height as f64);
            for (i, r) in frame.rects.iter().enumerate() {
                let b = r.rect;
                if b.x + b.w > width || b.y + b.h > height {
                    return Err(InputError::at(
                        frame.line,
                        format!(
                            "roi {}: [{}, {}, {}, {}] reaches past the {}x{} frame of image {}",
                            i + 1,
                            b.x,
                            b.y,
                            b.w,
                            b.h,
                            known.width,
                            known.height,
                            frame.image_id
                        ),
                    ));
                }
            }
            given.insert(frame.image_id);
        }
        let missing: Vec<u64> = self
            .scored
            .iter()
            .copied()
            .filter(|id| !given.contains(id))
            .collect();
        if let Some(first) = missing.first() {
            let examples: Vec<String> = missing.iter().take(5).map(u64::to_string).collect();
            return Err(InputError::whole(format!(
                "{} of the {} scored frames have no line (the first: image {first}; images {}{})",
                missing.len(),
                self.scored.len(),
                examples.join(", "),
                if missing.len() > 5 { ", ..." } else { "" }
            )));
        }
        Ok(())
    }

    /// Parses, checks and scores a file.
    pub fn evaluate(&self, text: &str) -> Result<(Predictions, Scores), InputError> {
        let predictions = parse(text)?;
        self.check(&predictions)?;
        let scores = self.score(&predictions);
        Ok((predictions, scores))
    }

    /// Scores a checked file (lines for frames outside the benchmark's scored ones are
    /// left out and counted).
    pub fn score(&self, predictions: &Predictions) -> Scores {
        let mut scores = Scores {
            found: [0; SHARES.len()],
            objects: 0,
            frames: 0,
            rects: 0,
            lines_not_scored: 0,
            sequences: self
                .sequences
                .iter()
                .map(|name| SequenceResult {
                    name: name.clone(),
                    found: [0; SHARES.len()],
                    objects: 0,
                    frames: 0,
                })
                .collect(),
        };
        for frame in &predictions.frames {
            let known = match self.frames.get(&frame.image_id) {
                Some(known) if known.scored => known,
                _ => {
                    scores.lines_not_scored += 1;
                    continue;
                }
            };
            let found = found_by_share(known, &frame.rects);
            let sequence = &mut scores.sequences[known.sequence];
            for (i, n) in found.iter().enumerate() {
                scores.found[i] += n;
                sequence.found[i] += n;
            }
            scores.objects += known.objects.len();
            sequence.objects += known.objects.len();
            sequence.frames += 1;
            scores.frames += 1;
            scores.rects += frame.rects.len();
        }
        scores.sequences.retain(|s| s.frames > 0);
        scores
    }
}

/// Cells of the paper's grid (48 x 27): a share's budget is a whole number of them.
pub const GRID_CELLS: f64 = 48.0 * 27.0;

/// The area share `p` allows in a frame of `area` pixels: p of the frame rounded to the
/// nearest whole cell of the 48 x 27 grid, as the library counts its cells (at 5%, 65
/// cells: 5.015% of the frame), so the library's own rectangles at a share fit its
/// budget (exactly where the frame divides into 48 x 27 cells, as 1920x1080 and
/// 3840x2160 do).
pub fn budget(p: f32, area: f64) -> f64 {
    area * (p as f64 * GRID_CELLS).round() / GRID_CELLS
}

/// Objects found at each share of [`SHARES`] by the frame's rectangles.
fn found_by_share(frame: &BenchmarkFrame, rects: &[ScoredRect]) -> [usize; SHARES.len()] {
    let mut order: Vec<usize> = (0..rects.len()).collect();
    order.sort_by(|&a, &b| rects[b].score.total_cmp(&rects[a].score));
    let ranked: Vec<BoxF> = order.iter().map(|&i| rects[i].rect).collect();
    let area = frame.width as f64 * frame.height as f64;
    let budgets = SHARES.map(|p| budget(p, area));
    // The union's area after each rectangle, up to the largest budget.
    let mut covered = Vec::with_capacity(ranked.len());
    let mut total = 0.0;
    for (k, rect) in ranked.iter().enumerate() {
        total += rect.area() - overlap_area(rect, &ranked[..k]);
        covered.push(total);
        if total > budgets[SHARES.len() - 1] {
            break;
        }
    }
    budgets.map(|budget| {
        let taken = covered.partition_point(|&c| c <= budget);
        frame
            .objects
            .iter()
            .filter(|o| is_found(o, &ranked[..taken]))
            .count()
    })
}

/// Area of `rect` that `others` cover (their union, clipped to it): a sweep over the
/// x slabs of their edges, merging y intervals in each.
fn overlap_area(rect: &BoxF, others: &[BoxF]) -> f64 {
    let pieces: Vec<(f64, f64, f64, f64)> = others
        .iter()
        .filter_map(|o| {
            let x0 = rect.x.max(o.x);
            let y0 = rect.y.max(o.y);
            let x1 = (rect.x + rect.w).min(o.x + o.w);
            let y1 = (rect.y + rect.h).min(o.y + o.h);
            (x1 > x0 && y1 > y0).then_some((x0, x1, y0, y1))
        })
        .collect();
    if pieces.is_empty() {
        return 0.0;
    }
    let mut xs: Vec<f64> = pieces.iter().flat_map(|p| [p.0, p.1]).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut area = 0.0;
    let mut spans: Vec<(f64, f64)> = Vec::with_capacity(pieces.len());
    for slab in xs.windows(2) {
        spans.clear();
        spans.extend(
            pieces
                .iter()
                .filter(|p| p.0 <= slab[0] && p.1 >= slab[1])
                .map(|p| (p.2, p.3)),
        );
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (mut length, mut end) = (0.0, f64::NEG_INFINITY);
        for &(y0, y1) in &spans {
            if y1 > end {
                length += y1 - y0.max(end);
                end = y1;
            }
        }
        area += length * (slab[1] - slab[0]);
    }
    area
}

/// A file's scores: counts pooled over the scored frames, and per sequence.
#[derive(Clone, Debug)]
pub struct Scores {
    /// Objects found at each share of [`SHARES`].
    pub found: [usize; SHARES.len()],
    /// Objects in the scored frames.
    pub objects: usize,
    /// Frames scored.
    pub frames: usize,
    /// Rectangles in the scored frames.
    pub rects: usize,
    /// Lines for frames that are not scored (warm-up frames), left out.
    pub lines_not_scored: usize,
    /// Per sequence with a scored frame, in benchmark order.
    pub sequences: Vec<SequenceResult>,
}

impl Scores {
    /// Recall at share index `i` of [`SHARES`].
    pub fn recall(&self, i: usize) -> f64 {
        recall(self.found[i], self.objects)
    }

    /// Mean recall over the paper's shares, 5% ... 95% (AR).
    pub fn average_recall(&self) -> f64 {
        average_recall(|i| self.recall(i))
    }

    /// Mean rectangles per scored frame.
    pub fn boxes_per_frame(&self) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            self.rects as f64 / self.frames as f64
        }
    }

    /// Machine-readable: `R@1` ... `R@95` and `AR` as fractions, the found counts
    /// behind them, boxes per frame, frames and objects, and the same per sequence.
    pub fn json(&self) -> Value {
        let by_share = |found: &[usize; SHARES.len()], recall: &dyn Fn(usize) -> f64| {
            let mut entry = serde_json::Map::new();
            for (i, p) in SHARES.iter().enumerate() {
                entry.insert(share_name(*p), recall(i).into());
            }
            entry.insert("found".into(), found.to_vec().into());
            entry
        };
        let mut entry = by_share(&self.found, &|i| self.recall(i));
        entry.insert("AR".into(), self.average_recall().into());
        entry.insert("boxes_per_frame".into(), self.boxes_per_frame().into());
        entry.insert("objects".into(), self.objects.into());
        entry.insert("frames_evaluated".into(), self.frames.into());
        entry.insert("lines_not_scored".into(), self.lines_not_scored.into());
        let sequences: serde_json::Map<String, Value> = self
            .sequences
            .iter()
            .map(|s| {
                let mut e = by_share(&s.found, &|i| s.recall(i));
                e.insert("AR".into(), s.average_recall().into());
                e.insert("objects".into(), s.objects.into());
                e.insert("frames_evaluated".into(), s.frames.into());
                (s.name.clone(), e.into())
            })
            .collect();
        entry.insert("sequences".into(), sequences.into());
        entry.insert(
            "shares".into(),
            SHARES.iter().map(|&p| p as f64).collect::<Vec<_>>().into(),
        );
        entry.into()
    }

    /// The pooled row and the per-sequence rows, Markdown (as `mroi eval` prints them).
    pub fn table(&self, method: &str) -> String {
        let mut out = String::from("| method |");
        for p in SHARES {
            let _ = write!(out, " {} |", share_name(p));
        }
        out += " AR | #B | frames | objects |\n|---|";
        out += &"---:|".repeat(SHARES.len() + 4);
        out += "\n";
        let _ = write!(out, "| {method} |");
        for i in 0..SHARES.len() {
            let _ = write!(out, " {:.1} |", 100.0 * self.recall(i));
        }
        let _ = writeln!(
            out,
            " {:.1} | {:.1} | {} | {} |",
            100.0 * self.average_recall(),
            self.boxes_per_frame(),
            self.frames,
            self.objects
        );
        out += "\n| sequence | R@1 | R@2 | R@5 | AR | frames | objects |\n|---|---:|---:|---:|---:|---:|---:|\n";
        for s in &self.sequences {
            let _ = writeln!(out, "| {} |{}", s.name, s.table_cells());
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{GroundTruth, Pixels, Sample, Sequence};

    fn benchmark() -> Benchmark {
        let sample = |id: u64, boxes: Vec<GroundTruth>| Sample {
            id,
            width: 100,
            height: 100,
            pixels: Pixels::Y4mFrame(0),
            boxes,
            attitude: None,
            frame_no: id as i64,
        };
        let object = |x: f64, y: f64| GroundTruth {
            x,
            y,
            w: 10.0,
            h: 10.0,
            category: 1,
        };
        let dataset = Dataset::from_sequences(vec![Sequence {
            name: "clip".into(),
            samples: vec![
                sample(1, vec![object(0.0, 0.0)]),
                sample(2, vec![object(0.0, 0.0), object(50.0, 50.0)]),
                sample(3, vec![object(0.0, 0.0)]),
            ],
        }]);
        Benchmark::new(&[dataset], 1).unwrap()
    }

    #[test]
    fn the_best_scored_rectangles_within_each_share() {
        let benchmark = benchmark();
        // Frame 2: a 10x10 rectangle (1% of the frame) on each object; the second scored
        // higher. At 1% only it counts, at 2% both. Frame 3: one rectangle of 5%, on the
        // object: found from 5% on. Frame 1 is warm-up: left out.
        let text = "{\"image_id\":1,\"rois\":[[0,0,100,100,1]]}\n\
                    {\"image_id\":2,\"method\":\"m\",\"rois\":[[0,0,10,10,0.5],[50,50,10,10,0.9]]}\n\
                    \n{\"image_id\":3,\"rois\":[[0,0,50,10,0.1]]}\n";
        let (predictions, scores) = benchmark.evaluate(text).unwrap();
        assert_eq!(predictions.method.as_deref(), Some("m"));
        assert_eq!(
            (scores.objects, scores.frames, scores.lines_not_scored),
            (3, 2, 1)
        );
        assert_eq!(&scores.found[..4], &[1, 2, 3, 3]);
        assert_eq!(scores.rects, 3);
        assert_eq!(scores.sequences.len(), 1);
        assert_eq!(scores.sequences[0].found, scores.found);
        assert!((scores.recall(1) - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn budgets_are_whole_cells_of_the_48_by_27_grid() {
        let full_hd = 1920.0 * 1080.0;
        // 40x40-pixel cells: 13, 26 and 65 of them at 1%, 2% and 5%.
        assert_eq!(budget(0.01, full_hd), 13.0 * 1600.0);
        assert_eq!(budget(0.02, full_hd), 26.0 * 1600.0);
        assert_eq!(budget(0.05, full_hd), 65.0 * 1600.0);
        assert_eq!(budget(0.95, full_hd), 1231.0 * 1600.0);
    }

    #[test]
    fn overlapping_rectangles_count_their_union_against_the_budget() {
        let benchmark = benchmark();
        // Two 10x10 rectangles, the second half over the first: together 150 px =
        // 1.5%, so at 1% only the first (score 1.0) counts.
        let text = "{\"image_id\":2,\"rois\":[[50,50,10,10,1.0],[5,0,10,10,0.5]]}\n\
                    {\"image_id\":3,\"rois\":[[0,0,10,10,0.9],[5,0,10,10,0.8]]}\n";
        let (_, scores) = benchmark.evaluate(text).unwrap();
        // Frame 3: union 150 px: 1% takes the first (on the object), 2% both.
        assert_eq!(&scores.found[..2], &[2, 3]);
        let square = BoxF::new(0.0, 0.0, 10.0, 10.0);
        assert_eq!(
            overlap_area(&square, &[BoxF::new(5.0, 0.0, 10.0, 10.0)]),
            50.0
        );
        let two = [
            BoxF::new(5.0, 0.0, 10.0, 10.0),
            BoxF::new(0.0, 5.0, 10.0, 10.0),
        ];
        assert_eq!(overlap_area(&square, &two), 75.0);
    }

    #[test]
    fn bad_files_are_refused_with_their_line() {
        let benchmark = benchmark();
        let error = |text: &str| benchmark.evaluate(text).unwrap_err();
        let ok2 = "{\"image_id\":2,\"rois\":[]}";
        let ok3 = "{\"image_id\":3,\"rois\":[]}";
        assert_eq!(error(&format!("{ok2}\n{{\"image_id\":3,")).line, Some(2));
        assert!(error(&format!("{ok2}\n{{\"image_id\":3,"))
            .message
            .contains("not valid JSON"));
        assert_eq!(
            error(&format!("{ok2}\n{ok3}\n{{\"image_id\":9,\"rois\":[]}}")).line,
            Some(3)
        );
        assert!(
            error(&format!("{ok2}\n{ok3}\n{{\"image_id\":9,\"rois\":[]}}"))
                .message
                .contains("image 9 is not in the benchmark")
        );
        let missing = error(ok2);
        assert_eq!(missing.line, None);
        assert!(missing.message.contains("image 3"), "{missing}");
        assert_eq!(
            error(&format!("{ok2}\n{ok2}")).to_string(),
            "line 2: image 2 was already given on line 1"
        );
        for roi in [
            "[1,1,-4,4,0]",
            "[-1,1,4,4,0]",
            "[1,1,4,4]",
            "[1,1,4,\"NaN\",0]",
            "[1,1,4,0,0]",
        ] {
            let text = format!("{ok2}\n{{\"image_id\":3,\"rois\":[[0,0,1,1,1],{roi}]}}");
            let e = error(&text);
            assert_eq!(e.line, Some(2), "{roi}: {e}");
            assert!(e.message.starts_with("roi 2:"), "{roi}: {e}");
        }
        let past = error(&format!(
            "{ok2}\n{{\"image_id\":3,\"rois\":[[95,0,10,10,1]]}}"
        ));
        assert!(
            past.message.contains("reaches past the 100x100 frame"),
            "{past}"
        );
        let methods = error("{\"image_id\":2,\"method\":\"a\",\"rois\":[]}\n{\"image_id\":3,\"method\":\"b\",\"rois\":[]}");
        assert_eq!(methods.line, Some(2));
        assert_eq!(error("\n\n").message, "the file holds no predictions");
        let many = format!(
            "{{\"image_id\":2,\"rois\":[{}]}}",
            vec!["[0,0,1,1,0]"; MAX_RECTS_PER_FRAME + 1].join(",")
        );
        assert!(error(&many).message.contains("at most"));
    }
}
