//! Merge and align: selected cells become rectangles in input pixels. With merging,
//! cells that touch (also at corners) become one rectangle, ranked by the mean score of
//! its cells and trimmed to `max_rois`; with a region limit (`max_regions`, for
//! encoders that take only a few rectangles), the best cells are covered by at most
//! that many rectangles whose union holds no more cells than were selected. Rectangles
//! are cut to the sea side of the horizon and optionally grown to the encoder's block
//! size.
//!
//! The region limit, greedy over the selected cells, best first: a cell inside a box
//! costs nothing; a cell touching boxes (also at a corner) grows the one it enlarges
//! least; the best other cells start new boxes while fewer than `max_regions` exist;
//! after that a cell grows the box that its addition enlarges least, if the union of the boxes then still holds no more cells than were selected,
//! and is passed over otherwise (a later cell may be cheaper). A box grown over another
//! absorbs it, freeing its place. So the budget stays an area (the bandwidth share), the
//! few boxes sit on the strongest places and grow over their neighbours, and isolated
//! weaker cells are given up first. Each box is scored by the mean of the selected
//! cells inside it.
//!
//! Merging labels the 8-connected components of the selected cells with a flood fill.
//! For bounding rectangles this is equivalent to Suzuki & Abe's border following
//! (OpenCV `findContours` + `boundingRect`): every 8-connected component has exactly one
//! outer border, whose bounding box is the component's. A component inside a hole of
//! another would be a separate inner contour there; its rectangle lies within the outer
//! one, so it is dropped here, as `RETR_EXTERNAL` does.

use crate::error::{try_alloc, Result};
use crate::grid::Grid;
use crate::horizon::SeaMask;

/// A proposed region in input pixels; `score` is the mean error of its cells.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rect {
    /// Left column.
    pub x: i32,
    /// Top row.
    pub y: i32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Mean error of the cells it covers (higher = more likely an object).
    pub score: f32,
}

impl Rect {
    /// Area in pixels.
    pub fn area(&self) -> u64 {
        self.width as u64 * self.height as u64
    }
}

/// A box in grid cells, `[col0, col1) x [row0, row1)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct CellBox {
    col0: u32,
    row0: u32,
    col1: u32,
    row1: u32,
    score: f32,
}

impl CellBox {
    /// The bounding box of both (score: 0, set later).
    fn union(&self, other: &CellBox) -> CellBox {
        CellBox {
            col0: self.col0.min(other.col0),
            row0: self.row0.min(other.row0),
            col1: self.col1.max(other.col1),
            row1: self.row1.max(other.row1),
            score: 0.0,
        }
    }

    fn contains(&self, other: &CellBox) -> bool {
        self.col0 <= other.col0
            && self.row0 <= other.row0
            && self.col1 >= other.col1
            && self.row1 >= other.row1
    }
}

/// Settings of the merge and align stages.
#[derive(Clone, Copy, Debug)]
pub struct MergeOptions {
    /// Merge touching cells.
    pub merge: bool,
    /// At most this many rectangles (0 = no limit).
    pub max_rois: usize,
    /// Cover the best cells with at most this many rectangles within the selection's
    /// area (0 = off).
    pub max_regions: usize,
    /// The region limit's area in cells (the bandwidth share's); its candidates, the
    /// selected cells, may be more.
    pub budget_cells: usize,
    /// Block size to grow rectangles to (0 = off).
    pub align_px: u32,
    /// Input frame size.
    pub frame_size: (u32, u32),
    /// Input pixels per analysis pixel.
    pub downscale: u32,
}

/// Reserved buffers of the merge stage.
pub struct Merger {
    selected: Vec<bool>,
    visited: Vec<bool>,
    stack: Vec<u32>,
    boxes: Vec<CellBox>,
}

impl Merger {
    /// Reserves buffers for a grid of `cells` cells.
    pub fn new(cells: usize) -> Result<Self> {
        let mut merger = Self {
            selected: try_alloc(cells, "merge flags")?,
            visited: try_alloc(cells, "merge flags")?,
            stack: Vec::new(),
            boxes: Vec::new(),
        };
        merger
            .stack
            .try_reserve_exact(cells)
            .and_then(|()| merger.boxes.try_reserve_exact(cells))
            .map_err(|_| crate::error!(OutOfMemory, "cannot reserve merge buffers"))?;
        Ok(merger)
    }

    /// Turns the selected cells (best first) into rectangles, best first, in `out`
    /// (whose capacity must be at least the number of grid cells).
    pub fn run(
        &mut self,
        grid: &Grid,
        selected: &[u32],
        mask: &SeaMask,
        options: &MergeOptions,
        out: &mut Vec<Rect>,
    ) {
        self.boxes.clear();
        if options.max_regions > 0 {
            self.cover_with_regions(grid, selected, options.max_regions, options.budget_cells);
        } else if options.merge {
            self.merge_components(grid, selected);
        } else {
            for &cell in selected {
                let (col, row) = (cell % grid.cols as u32, cell / grid.cols as u32);
                self.boxes.push(CellBox {
                    col0: col,
                    row0: row,
                    col1: col + 1,
                    row1: row + 1,
                    score: grid.scores[cell as usize],
                });
            }
        }
        out.clear();
        let limit = if options.max_rois == 0 {
            usize::MAX
        } else {
            options.max_rois
        };
        for cell_box in &self.boxes {
            if out.len() >= limit {
                break;
            }
            if let Some(rect) = to_rect(cell_box, grid, mask, options) {
                out.push(rect);
            }
        }
    }

    /// The boxes of the region limit (module documentation) in `self.boxes`, best first.
    fn cover_with_regions(
        &mut self,
        grid: &Grid,
        selected: &[u32],
        max_regions: usize,
        budget: usize,
    ) {
        let cols = grid.cols as u32;
        // The union of the boxes, cell by cell, and its area.
        let covered = &mut self.visited;
        covered.fill(false);
        let mut area = 0;
        for &cell in selected {
            if covered[cell as usize] {
                continue;
            }
            let (col, row) = (cell % cols, cell / cols);
            let single = CellBox {
                col0: col,
                row0: row,
                col1: col + 1,
                row1: row + 1,
                score: 0.0,
            };
            // A cell touching a box (also at a corner) belongs to its blob: it grows that
            // box; any other starts a box while there is room.
            let touches = |b: &CellBox| {
                col + 1 >= b.col0 && col <= b.col1 && row + 1 >= b.row0 && row <= b.row1
            };
            let touching = self.boxes.iter().any(touches);
            if !touching && self.boxes.len() < max_regions && area < budget {
                self.boxes.push(single);
                covered[cell as usize] = true;
                area += 1;
                continue;
            }
            // The box whose growth to this cell adds the fewest cells, within the budget.
            let mut cheapest: Option<(usize, usize)> = None;
            for (index, cell_box) in self.boxes.iter().enumerate() {
                if touching && !touches(cell_box) {
                    continue;
                }
                let limit = cheapest.map_or(budget - area, |(_, added)| added.saturating_sub(1));
                if let Some(added) = uncovered_cells(covered, cols, &cell_box.union(&single), limit)
                {
                    if cheapest.is_none_or(|(_, best)| added < best) {
                        cheapest = Some((index, added));
                    }
                }
            }
            let Some((index, added)) = cheapest else {
                continue;
            };
            let grown = self.boxes[index].union(&single);
            paint(covered, cols, &grown);
            area += added;
            self.boxes[index] = grown;
            // Boxes the grown one now holds add nothing: their places are free again.
            let mut kept = 0;
            for other in 0..self.boxes.len() {
                let candidate = self.boxes[other];
                if other == index || !grown.contains(&candidate) {
                    self.boxes[kept] = candidate;
                    kept += 1;
                }
            }
            self.boxes.truncate(kept);
        }
        // Each box's score: the mean of the selected cells inside it.
        for cell_box in &mut self.boxes {
            let (mut sum, mut count) = (0.0f32, 0u32);
            for &cell in selected {
                let (col, row) = (cell % cols, cell / cols);
                if (cell_box.col0..cell_box.col1).contains(&col)
                    && (cell_box.row0..cell_box.row1).contains(&row)
                {
                    sum += grid.scores[cell as usize];
                    count += 1;
                }
            }
            cell_box.score = sum / count.max(1) as f32;
        }
        sort_best_first(&mut self.boxes);
    }

    fn merge_components(&mut self, grid: &Grid, selected: &[u32]) {
        let (cols, rows) = (grid.cols as i64, grid.rows as i64);
        self.selected.fill(false);
        self.visited.fill(false);
        for &cell in selected {
            self.selected[cell as usize] = true;
        }
        // Seeds in selection order, so equal-score components keep a stable order.
        for &seed in selected {
            if self.visited[seed as usize] {
                continue;
            }
            self.visited[seed as usize] = true;
            self.stack.clear();
            self.stack.push(seed);
            let (mut sum, mut count) = (0.0f32, 0u32);
            let mut bounds = CellBox {
                col0: u32::MAX,
                row0: u32::MAX,
                col1: 0,
                row1: 0,
                score: 0.0,
            };
            while let Some(cell) = self.stack.pop() {
                let (col, row) = ((cell as i64) % cols, (cell as i64) / cols);
                sum += grid.scores[cell as usize];
                count += 1;
                bounds.col0 = bounds.col0.min(col as u32);
                bounds.row0 = bounds.row0.min(row as u32);
                bounds.col1 = bounds.col1.max(col as u32 + 1);
                bounds.row1 = bounds.row1.max(row as u32 + 1);
                for (dc, dr) in [
                    (-1, -1),
                    (0, -1),
                    (1, -1),
                    (-1, 0),
                    (1, 0),
                    (-1, 1),
                    (0, 1),
                    (1, 1),
                ] {
                    let (c, r) = (col + dc, row + dr);
                    if c < 0 || r < 0 || c >= cols || r >= rows {
                        continue;
                    }
                    let next = (r * cols + c) as usize;
                    if self.selected[next] && !self.visited[next] {
                        self.visited[next] = true;
                        self.stack.push(next as u32);
                    }
                }
            }
            bounds.score = sum / count as f32;
            self.boxes.push(bounds);
        }
        // Drop boxes that lie within another (components in holes of others).
        let mut kept = 0;
        for index in 0..self.boxes.len() {
            let candidate = self.boxes[index];
            let inside = self.boxes.iter().enumerate().any(|(other, b)| {
                other != index && b.contains(&candidate) && (b != &candidate || other < index)
            });
            if !inside {
                self.boxes[kept] = candidate;
                kept += 1;
            }
        }
        self.boxes.truncate(kept);
        sort_best_first(&mut self.boxes);
    }
}

/// The cells of `cell_box` not yet `covered` (a grid `cols` wide), or `None` when more
/// than `limit`.
fn uncovered_cells(covered: &[bool], cols: u32, cell_box: &CellBox, limit: usize) -> Option<usize> {
    let mut count = 0;
    for row in cell_box.row0..cell_box.row1 {
        for col in cell_box.col0..cell_box.col1 {
            count += usize::from(!covered[(row * cols + col) as usize]);
        }
        if count > limit {
            return None;
        }
    }
    Some(count)
}

/// Marks the cells of `cell_box` covered (a grid `cols` wide).
fn paint(covered: &mut [bool], cols: u32, cell_box: &CellBox) {
    for row in cell_box.row0..cell_box.row1 {
        for col in cell_box.col0..cell_box.col1 {
            covered[(row * cols + col) as usize] = true;
        }
    }
}

/// Sorts boxes by score, best first; ties top-left first.
fn sort_best_first(boxes: &mut [CellBox]) {
    boxes.sort_unstable_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.row0.cmp(&b.row0))
            .then(a.col0.cmp(&b.col0))
    });
}

/// A cell box in input pixels, cut to the sea rows of its columns and aligned.
fn to_rect(
    cell_box: &CellBox,
    grid: &Grid,
    mask: &SeaMask,
    options: &MergeOptions,
) -> Option<Rect> {
    let (width, height) = options.frame_size;
    let mut x0 = grid.input_x_edges[cell_box.col0 as usize];
    let mut x1 = grid.input_x_edges[cell_box.col1 as usize];
    let mut y0 = grid.input_y_edges[cell_box.row0 as usize];
    let mut y1 = grid.input_y_edges[cell_box.row1 as usize];
    if mask.active {
        // Cut the box to the sea rows common to its analysis columns. Where the horizon
        // crosses the box so steeply that no row is sea in every column, keep only the
        // columns that see sea inside the box.
        let d = options.downscale;
        let rows = height / d;
        let (a0, a1) = (
            grid.x_edges[cell_box.col0 as usize],
            grid.x_edges[cell_box.col1 as usize],
        );
        let (box_top, box_bottom) = (
            grid.y_edges[cell_box.row0 as usize],
            grid.y_edges[cell_box.row1 as usize],
        );
        let sea_rows = |x: u32| {
            (
                mask.start[x as usize].max(box_top),
                mask.end[x as usize].min(box_bottom),
            )
        };
        let common = |from: u32, to: u32| {
            (from..to).fold((box_top, box_bottom), |(top, bottom), x| {
                let (start, end) = sea_rows(x);
                (top.max(start), bottom.min(end))
            })
        };
        let (mut c0, mut c1) = (a0, a1);
        let (mut top, mut bottom) = common(c0, c1);
        if top >= bottom {
            let mut with_sea = (a0..a1).filter(|&x| sea_rows(x).0 < sea_rows(x).1);
            let first = with_sea.next()?;
            let last = with_sea.next_back().unwrap_or(first);
            (c0, c1) = (first, last + 1);
            (top, bottom) = common(c0, c1);
            if top >= bottom {
                return None;
            }
            x0 = if c0 == a0 { x0 } else { c0 * d };
            x1 = if c1 == a1 { x1 } else { c1 * d };
        }
        y0 = y0.max(top * d);
        y1 = y1.min(if bottom >= rows { height } else { bottom * d });
    }
    if options.align_px > 1 {
        let a = options.align_px;
        x0 = x0 / a * a;
        y0 = y0 / a * a;
        x1 = x1.div_ceil(a).saturating_mul(a).min(width);
        y1 = y1.div_ceil(a).saturating_mul(a).min(height);
    }
    Some(Rect {
        x: x0 as i32,
        y: y0 as i32,
        width: x1 - x0,
        height: y1 - y0,
        score: cell_box.score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_with_scores(cols: usize, rows: usize, scores: &[f32]) -> Grid {
        let mut grid = Grid::new(
            cols,
            rows,
            (cols * 10, rows * 10),
            (cols as u32 * 10, rows as u32 * 10),
            1,
        )
        .unwrap();
        grid.scores.copy_from_slice(scores);
        grid.eligible.fill(true);
        grid
    }

    fn options(merge: bool, max_rois: usize, align_px: u32, size: (u32, u32)) -> MergeOptions {
        MergeOptions {
            merge,
            max_rois,
            max_regions: 0,
            budget_cells: 0,
            align_px,
            frame_size: size,
            downscale: 1,
        }
    }

    fn inactive_mask(width: usize, height: usize) -> SeaMask {
        SeaMask::new(width, height).unwrap()
    }

    #[test]
    fn unmerged_cells_become_cell_rectangles_best_first() {
        let grid = grid_with_scores(3, 2, &[0.1, 0.9, 0.0, 0.5, 0.0, 0.0]);
        let mut merger = Merger::new(6).unwrap();
        let mut out = Vec::with_capacity(6);
        merger.run(
            &grid,
            &[1, 3],
            &inactive_mask(30, 20),
            &options(false, 0, 0, (30, 20)),
            &mut out,
        );
        assert_eq!(
            out,
            [
                Rect {
                    x: 10,
                    y: 0,
                    width: 10,
                    height: 10,
                    score: 0.9
                },
                Rect {
                    x: 0,
                    y: 10,
                    width: 10,
                    height: 10,
                    score: 0.5
                },
            ]
        );
    }

    #[test]
    fn corner_touching_cells_merge_and_rank_by_mean_score() {
        // 4x3 grid; cells 0 and 5 touch at a corner; cell 3 is alone.
        #[rustfmt::skip]
        let scores = [
            0.8, 0.0, 0.0, 0.9,
            0.0, 0.2, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0,
        ];
        let grid = grid_with_scores(4, 3, &scores);
        let mut merger = Merger::new(12).unwrap();
        let mut out = Vec::with_capacity(12);
        merger.run(
            &grid,
            &[3, 0, 5],
            &inactive_mask(40, 30),
            &options(true, 0, 0, (40, 30)),
            &mut out,
        );
        assert_eq!(out.len(), 2);
        assert_eq!(
            out[0],
            Rect {
                x: 30,
                y: 0,
                width: 10,
                height: 10,
                score: 0.9
            }
        );
        assert_eq!(
            (out[1].x, out[1].y, out[1].width, out[1].height),
            (0, 0, 20, 20)
        );
        assert!((out[1].score - 0.5).abs() < 1e-6);
        // Trimmed to max_rois.
        merger.run(
            &grid,
            &[3, 0, 5],
            &inactive_mask(40, 30),
            &options(true, 1, 0, (40, 30)),
            &mut out,
        );
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn the_region_limit_merges_the_nearest_boxes_and_keeps_the_union_within_the_budget() {
        // 10 x 4 grid: blob A = cells (0,0) and (1,0), B = (3,0), C = (9,3); budget 4.
        let mut scores = [0.0f32; 40];
        let cells = [0u32, 1, 3, 39];
        for (cell, score) in cells.iter().zip([0.9, 0.8, 0.7, 0.6]) {
            scores[*cell as usize] = score;
        }
        let grid = grid_with_scores(10, 4, &scores);
        let mut merger = Merger::new(40).unwrap();
        let mut out = Vec::with_capacity(40);
        let mut limited = options(false, 0, 0, (100, 40));
        limited.max_regions = 2;
        limited.budget_cells = 4;
        merger.run(&grid, &cells, &inactive_mask(100, 40), &limited, &mut out);
        // Covering C as well would need a third box or 2 + 1 + 1 + the gap's cells:
        // the best three cells fit in A and B (3 cells), all four do not.
        let boxes: Vec<_> = out.iter().map(|r| (r.x, r.y, r.width, r.height)).collect();
        assert_eq!(boxes, [(0, 0, 20, 10), (30, 0, 10, 10)]);
        assert!((out[0].score - 0.85).abs() < 1e-6 && (out[1].score - 0.7).abs() < 1e-6);
        // One region: A and B merged (the cheapest union, 4 cells), C left out.
        limited.max_regions = 1;
        merger.run(&grid, &cells, &inactive_mask(100, 40), &limited, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(
            (out[0].x, out[0].y, out[0].width, out[0].height),
            (0, 0, 40, 10)
        );
        assert!((out[0].score - 0.8).abs() < 1e-6);
        // Enough regions: every component its own box, as merging gives.
        limited.max_regions = 8;
        merger.run(&grid, &cells, &inactive_mask(100, 40), &limited, &mut out);
        assert_eq!(out.len(), 3);
    }

    #[test]
    fn components_in_holes_are_dropped() {
        // A ring of cells around a centre cell: the centre is its own component.
        let mut scores = [0.0f32; 25];
        let ring = [6, 7, 8, 11, 13, 16, 17, 18];
        for &cell in &ring {
            scores[cell] = 0.5;
        }
        scores[12] = 0.0;
        let grid = grid_with_scores(5, 5, &scores);
        let mut merger = Merger::new(25).unwrap();
        let mut out = Vec::with_capacity(25);
        let mut selected = ring.to_vec();
        selected.push(12);
        let selected: Vec<u32> = selected.into_iter().map(|c| c as u32).collect();
        merger.run(
            &grid,
            &selected,
            &inactive_mask(50, 50),
            &options(true, 0, 0, (50, 50)),
            &mut out,
        );
        // Cell 12 touches the ring (8-connectivity), so it all is one component here;
        // a gap of one cell separates a true island:
        assert_eq!(out.len(), 1);
        assert_eq!(
            (out[0].x, out[0].y, out[0].width, out[0].height),
            (10, 10, 30, 30)
        );

        let mut scores = [0.0f32; 49];
        let ring: Vec<u32> = (0..49u32)
            .filter(|&c| {
                let (x, y) = (c % 7, c / 7);
                (x == 1 || x == 5 || y == 1 || y == 5)
                    && (1..=5).contains(&x)
                    && (1..=5).contains(&y)
            })
            .collect();
        for &cell in &ring {
            scores[cell as usize] = 0.5;
        }
        scores[24] = 0.9;
        let grid = grid_with_scores(7, 7, &scores);
        let mut merger = Merger::new(49).unwrap();
        let mut out = Vec::with_capacity(49);
        let mut selected = vec![24u32];
        selected.extend(&ring);
        merger.run(
            &grid,
            &selected,
            &inactive_mask(70, 70),
            &options(true, 0, 0, (70, 70)),
            &mut out,
        );
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(
            (out[0].x, out[0].y, out[0].width, out[0].height),
            (10, 10, 50, 50)
        );
    }

    #[test]
    fn align_grows_outward_and_stays_in_the_frame() {
        let grid = Grid::new(3, 3, (100, 90), (100, 90), 1).unwrap();
        let mut grid = grid;
        grid.scores[4] = 1.0;
        grid.scores[8] = 0.5;
        grid.eligible.fill(true);
        let mut merger = Merger::new(9).unwrap();
        let mut out = Vec::with_capacity(9);
        merger.run(
            &grid,
            &[4, 8],
            &inactive_mask(100, 90),
            &options(false, 0, 16, (100, 90)),
            &mut out,
        );
        // Cell 4 spans [33, 66) x [30, 60) -> [32, 80) x [16, 64).
        assert_eq!(
            (out[0].x, out[0].y, out[0].width, out[0].height),
            (32, 16, 48, 48)
        );
        // Cell 8 spans [66, 100) x [60, 90) -> [64, 100) x [48, 90), clamped to the frame.
        assert_eq!(
            (out[1].x, out[1].y, out[1].width, out[1].height),
            (64, 48, 36, 42)
        );
    }
}
