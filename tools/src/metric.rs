//! The paper's metric: an object is found when the union of the proposed rectangles
//! covers at least half of its box's area (coverage of the ground-truth box, not IoU).

/// An axis-aligned box `[x, x + w) x [y, y + h)` in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxF {
    /// Left.
    pub x: f64,
    /// Top.
    pub y: f64,
    /// Width.
    pub w: f64,
    /// Height.
    pub h: f64,
}

impl BoxF {
    /// A box from position and size.
    pub fn new(x: f64, y: f64, w: f64, h: f64) -> Self {
        Self { x, y, w, h }
    }

    /// Area (0 for an empty box).
    pub fn area(&self) -> f64 {
        self.w.max(0.0) * self.h.max(0.0)
    }

    fn intersect(&self, other: &BoxF) -> Option<BoxF> {
        let x0 = self.x.max(other.x);
        let y0 = self.y.max(other.y);
        let x1 = (self.x + self.w).min(other.x + other.w);
        let y1 = (self.y + self.h).min(other.y + other.h);
        (x1 > x0 && y1 > y0).then(|| BoxF::new(x0, y0, x1 - x0, y1 - y0))
    }
}

/// Share of `target`'s area covered by the union of `rects` (exact, by coordinate
/// compression over the rectangles that meet the box).
pub fn coverage(target: &BoxF, rects: &[BoxF]) -> f64 {
    let area = target.area();
    if area <= 0.0 {
        return 0.0;
    }
    let pieces: Vec<BoxF> = rects.iter().filter_map(|r| r.intersect(target)).collect();
    if pieces.is_empty() {
        return 0.0;
    }
    let mut xs: Vec<f64> = pieces.iter().flat_map(|p| [p.x, p.x + p.w]).collect();
    let mut ys: Vec<f64> = pieces.iter().flat_map(|p| [p.y, p.y + p.h]).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    ys.sort_by(f64::total_cmp);
    ys.dedup();
    let mut covered = 0.0;
    for xw in xs.windows(2) {
        for yw in ys.windows(2) {
            let (cx, cy) = (0.5 * (xw[0] + xw[1]), 0.5 * (yw[0] + yw[1]));
            let inside = pieces
                .iter()
                .any(|p| cx >= p.x && cx < p.x + p.w && cy >= p.y && cy < p.y + p.h);
            if inside {
                covered += (xw[1] - xw[0]) * (yw[1] - yw[0]);
            }
        }
    }
    covered / area
}

/// Whether the object in `target` counts as found by `rects` (coverage >= 50%).
pub fn is_found(target: &BoxF, rects: &[BoxF]) -> bool {
    coverage(target, rects) >= 0.5
}

/// What a demo run's rectangles cover of a clip's ground truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClipRecall {
    /// Objects (boxes, category 0 ignored) in frames that got rectangles.
    pub objects: usize,
    /// Of those, found by the paper's rule.
    pub found: usize,
    /// Frames with rectangles.
    pub frames: usize,
    /// Frames without any (the detector filling its history).
    pub frames_without: usize,
}

/// Scores the C demo's `rois.jsonl` (one line per frame: `frame`, `rois` as
/// `[x, y, w, h, score]`) against a clip's `truth.jsonl` (`frame`, `boxes`).
pub fn clip_recall(truth_jsonl: &str, rois_jsonl: &str) -> Result<ClipRecall, String> {
    use serde_json::Value;
    let parse = |text: &str, what: &str| -> Result<Vec<Value>, String> {
        text.lines()
            .filter(|l| !l.trim().is_empty())
            .enumerate()
            .map(|(i, l)| {
                serde_json::from_str(l).map_err(|e| format!("{what} line {}: {e}", i + 1))
            })
            .collect()
    };
    let number = |v: &Value| v.as_f64().ok_or("a coordinate is not a number".to_string());
    let truth = parse(truth_jsonl, "truth")?;
    let mut result = ClipRecall::default();
    for line in parse(rois_jsonl, "rois")? {
        let frame = line["frame"].as_u64().ok_or("a rois line has no frame")?;
        let rects = line["rois"]
            .as_array()
            .ok_or("a rois line has no rois")?
            .iter()
            .map(|r| {
                Ok(BoxF::new(
                    number(&r[0])?,
                    number(&r[1])?,
                    number(&r[2])?,
                    number(&r[3])?,
                ))
            })
            .collect::<Result<Vec<_>, String>>()?;
        if rects.is_empty() {
            result.frames_without += 1;
            continue;
        }
        result.frames += 1;
        let Some(boxes) = truth
            .iter()
            .find(|t| t["frame"].as_u64() == Some(frame))
            .and_then(|t| t["boxes"].as_array())
        else {
            continue;
        };
        for b in boxes.iter().filter(|b| b["category"].as_u64() != Some(0)) {
            let target = BoxF::new(
                number(&b["x"])?,
                number(&b["y"])?,
                number(&b["w"])?,
                number(&b["h"])?,
            );
            result.objects += 1;
            result.found += usize::from(is_found(&target, &rects));
        }
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_and_overlapping_cover() {
        let target = BoxF::new(10.0, 10.0, 10.0, 10.0);
        assert_eq!(coverage(&target, &[]), 0.0);
        assert_eq!(coverage(&target, &[BoxF::new(0.0, 0.0, 100.0, 100.0)]), 1.0);
        // Left half.
        assert!((coverage(&target, &[BoxF::new(0.0, 0.0, 15.0, 100.0)]) - 0.5).abs() < 1e-12);
        // Two overlapping rectangles are not counted twice.
        let two = [
            BoxF::new(0.0, 0.0, 15.0, 100.0),
            BoxF::new(12.0, 0.0, 3.0, 100.0),
        ];
        assert!((coverage(&target, &two) - 0.5).abs() < 1e-12);
        // Quarter from one, quarter from another, disjoint: half -> found.
        let quarters = [
            BoxF::new(10.0, 10.0, 5.0, 5.0),
            BoxF::new(15.0, 15.0, 5.0, 5.0),
        ];
        assert!((coverage(&target, &quarters) - 0.5).abs() < 1e-12);
        assert!(is_found(&target, &quarters));
        assert!(!is_found(&target, &quarters[..1]));
    }

    #[test]
    fn boxes_at_the_frame_edge_and_empty_boxes() {
        let edge = BoxF::new(0.0, 0.0, 4.0, 4.0);
        assert_eq!(coverage(&edge, &[BoxF::new(0.0, 0.0, 2.0, 4.0)]), 0.5);
        assert_eq!(
            coverage(
                &BoxF::new(5.0, 5.0, 0.0, 3.0),
                &[BoxF::new(0.0, 0.0, 9.0, 9.0)]
            ),
            0.0
        );
    }

    #[test]
    fn clip_recall_counts_objects_in_frames_with_rectangles() {
        let truth =
            "{\"frame\":0,\"boxes\":[{\"x\":0,\"y\":0,\"w\":10,\"h\":10,\"category\":1}]}\n\
                     {\"frame\":1,\"boxes\":[{\"x\":0,\"y\":0,\"w\":10,\"h\":10,\"category\":1},\
                     {\"x\":50,\"y\":50,\"w\":10,\"h\":10,\"category\":2},\
                     {\"x\":90,\"y\":90,\"w\":5,\"h\":5,\"category\":0}]}\n";
        let rois = "{\"frame\":0,\"rois\":[]}\n{\"frame\":1,\"rois\":[[0,0,10,6,0.5],[200,200,4,4,0.1]]}\n";
        let recall = clip_recall(truth, rois).unwrap();
        assert_eq!(
            recall,
            ClipRecall {
                objects: 2,
                found: 1,
                frames: 1,
                frames_without: 1
            }
        );
        assert!(clip_recall(truth, "{\"frame\":1}").is_err());
    }
}
