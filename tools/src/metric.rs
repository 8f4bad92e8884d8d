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

/// The grid's cells as rectangles of the input frame, row by row: `cols x rows` cells
/// over the analysis frame (`input / downscale`, rounded down), their edges scaled back
/// by `downscale`, the last column and row reaching the frame's edge (as the library's
/// grid places them).
pub fn grid_cells(input: (u32, u32), downscale: u32, cols: usize, rows: usize) -> Vec<BoxF> {
    let edges = |count: usize, size: u32| -> Vec<f64> {
        let analysis = (size / downscale) as usize;
        let mut edges: Vec<f64> = (0..=count)
            .map(|i| ((i * analysis / count) as u32 * downscale) as f64)
            .collect();
        edges[count] = size as f64;
        edges
    };
    let (xs, ys) = (edges(cols, input.0), edges(rows, input.1));
    let mut cells = Vec::with_capacity(cols * rows);
    for y in ys.windows(2) {
        for x in xs.windows(2) {
            cells.push(BoxF::new(x[0], y[0], x[1] - x[0], y[1] - y[0]));
        }
    }
    cells
}

/// How many of `objects` a selection of at most `budget` of `cells` can find: each
/// object needs the cells that overlap it most until they cover half of it, and the
/// objects that need the fewest cells not yet chosen are taken first. A greedy
/// selection, so a lower bound of the best any detector can do (the true best is at most
/// slightly higher, where objects share cells): what the metric leaves reachable at a
/// budget, e.g. a boat of 70 cells cannot be found with 26.
pub fn reachable(objects: &[BoxF], cells: &[BoxF], budget: usize) -> usize {
    let needs: Vec<Vec<usize>> = objects
        .iter()
        .filter_map(|object| {
            let mut overlaps: Vec<(f64, usize)> = cells
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.intersect(object).map(|p| (p.area(), i)))
                .collect();
            overlaps.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            let mut covered = 0.0;
            let mut need = Vec::new();
            for (area, cell) in overlaps {
                need.push(cell);
                covered += area;
                if covered >= 0.5 * object.area() {
                    return Some(need);
                }
            }
            None
        })
        .collect();
    let mut chosen = vec![false; cells.len()];
    let mut used = 0;
    let mut left: Vec<&Vec<usize>> = needs.iter().collect();
    let mut found = 0;
    loop {
        let new_cells = |need: &Vec<usize>| need.iter().filter(|&&c| !chosen[c]).count();
        let Some((at, cost)) = left
            .iter()
            .enumerate()
            .map(|(at, need)| (at, new_cells(need)))
            .min_by_key(|&(at, cost)| (cost, at))
        else {
            return found;
        };
        if used + cost > budget {
            return found;
        }
        for &cell in left.swap_remove(at) {
            chosen[cell] = true;
        }
        used += cost;
        found += 1;
    }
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
    fn grid_cells_tile_the_frame_as_the_library_grid_does() {
        // 1000 x 500 at downscale 2: analysis 500 x 250, 3 x 2 cells; edges 0, 166,
        // 333, 500 and 0, 125, 250 there, doubled, the last at the frame's edge.
        let cells = grid_cells((1000, 500), 2, 3, 2);
        assert_eq!(cells.len(), 6);
        assert_eq!(cells[0], BoxF::new(0.0, 0.0, 332.0, 250.0));
        assert_eq!(cells[2], BoxF::new(666.0, 0.0, 334.0, 250.0));
        assert_eq!(cells[5], BoxF::new(666.0, 250.0, 334.0, 250.0));
        let area: f64 = cells.iter().map(BoxF::area).sum();
        assert_eq!(area, 1000.0 * 500.0);
    }

    #[test]
    fn reachable_takes_the_cheapest_objects_and_counts_shared_cells_once() {
        let cells = grid_cells((100, 100), 1, 10, 10);
        let swimmer = BoxF::new(1.0, 1.0, 5.0, 5.0); // inside one cell
        let boat = BoxF::new(40.0, 40.0, 40.0, 20.0); // 8 cells: 4 cover half
        let beside = BoxF::new(2.0, 2.0, 6.0, 6.0); // the swimmer's cell covers most of it
        let empty = BoxF::new(50.0, 5.0, 0.0, 4.0);
        let objects = [boat, swimmer, beside, empty];
        assert_eq!(reachable(&objects, &cells, 0), 0);
        assert_eq!(
            reachable(&objects, &cells, 1),
            2,
            "one cell finds the swimmer and its neighbour"
        );
        assert_eq!(reachable(&objects, &cells, 4), 2);
        assert_eq!(reachable(&objects, &cells, 5), 3);
        assert_eq!(
            reachable(&objects, &cells, 100),
            3,
            "an empty box is never found"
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
