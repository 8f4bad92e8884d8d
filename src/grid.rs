//! Grid and select: the mean error of every cell of an `m1 x m2` grid (in a frame with
//! unevenly lit water, how far it stands out from the cells around it), and the `k`
//! best cells for the bandwidth share, never a cell that lies wholly in the sky.

use crate::error::{try_alloc, Result};
use crate::fastmath::fast_exp2;
use crate::fastmath::fast_log2;
use crate::horizon::SeaMask;
use core::cmp::Ordering;

/// Cell edges over the analysis frame and over the input frame.
pub struct Grid {
    /// Columns (m1).
    pub cols: usize,
    /// Rows (m2).
    pub rows: usize,
    /// Analysis-pixel column edges, `cols + 1` entries.
    pub x_edges: Vec<u32>,
    /// Analysis-pixel row edges, `rows + 1` entries.
    pub y_edges: Vec<u32>,
    /// Input-pixel column edges (analysis edges times the downscale; the last is the width).
    pub input_x_edges: Vec<u32>,
    /// Input-pixel row edges.
    pub input_y_edges: Vec<u32>,
    /// Per cell, a typical error level in the detector's units ([`Grid::compute_scores`]),
    /// row-major; in an unevenly lit frame with [`Grid::local_contrast`], how far it
    /// stands out from its neighbourhood instead (at least 0).
    pub scores: Vec<f32>,
    /// `log2` of the mean error per cell, row-major; selection ranks by these.
    pub log_scores: Vec<f32>,
    /// Whether a cell has any sea pixel (cells wholly above the horizon are not).
    pub eligible: Vec<bool>,
    /// Cell indices, the selected ones first and best first after [`Grid::select`].
    order: Vec<u32>,
    /// How many cells of `order` the last [`Grid::select`] picked.
    selected_count: usize,
    /// Per cell column of the current row band, the largest value.
    band_max: Vec<f32>,
    /// Per analysis column of the current row band: the largest value, its cell's
    /// largest value, and the sum of `2^(v - cell max)`.
    column_max: Vec<f32>,
    column_reference: Vec<f32>,
    column_sum: Vec<f32>,
    /// Scale down rows of rougher water ([`Grid::compute_scores`]).
    pub calibrate: bool,
    /// Rank the cells by how far each stands out from the cells around it when the
    /// frame's water is unevenly lit ([`Grid::compute_scores`]).
    pub local_contrast: bool,
    /// The radius in cells of the square [`Grid::contrast_to_neighbourhood`] measures
    /// against: [`LOCAL_RADIUS`] rows of the paper's 27, scaled to this grid's rows.
    local_radius: usize,
    /// Whether the last frame's water was unevenly lit ([`Grid::measure_light`]).
    pub uneven_light: bool,
    /// The sea cells' mean analysis luma (grey levels), for their percentiles.
    light_values: Vec<f32>,
    /// Per cell, its log score's bin ([`Grid::contrast_to_neighbourhood`]; [`NO_BIN`]:
    /// not finite).
    bins: Vec<u16>,
    /// The bins' counts over one cell's window.
    histogram: Vec<u32>,
    /// One row's finite log scores, for its median.
    row_values: Vec<f32>,
    /// Per row of cells, the median log score (NaN: no sea in the row).
    row_medians: Vec<f32>,
    /// The finite row medians (reordered by the selection of their median).
    median_values: Vec<f32>,
    /// Whole objects first below this percentage of the cells ([`Grid::select`]); 0 =
    /// off.
    pub whole_objects: u32,
    /// Per cell, its candidate blob (`NOT_A_CANDIDATE` where it is none).
    blob_of: Vec<u32>,
    /// The flood fill's stack of cells, then the blobs in the order they are taken.
    fill_stack: Vec<u32>,
    /// Per blob (numbered best peak first): its cells among the candidates, and its
    /// best cell, then how many of its cells have been ranked so far.
    blob_cells: Vec<u32>,
    blob_ranked: Vec<u32>,
    /// Per blob, whether its core is taken.
    blob_taken: Vec<bool>,
    /// The selection being built, best first.
    picked: Vec<u32>,
}

/// The smallest spread [`Grid::contrast_to_neighbourhood`] divides by, in `log2` of the
/// error per factor of the noise remover's products: a neighbourhood of equal cells
/// (flat synthetic water) does not make a tiny difference count as a large one.
const MIN_SPREAD: f32 = 0.02;
/// [`Grid::local_radius`] for the paper's 27 rows of cells: an 11 x 11 square, a
/// quarter of the frame's width, so that an object covers a small part of it.
const LOCAL_RADIUS: usize = 5;
/// How many times brighter the brightest tenth of the water's cells must be than the
/// darkest for [`Grid::uneven_light`]: at most 2.6x on the shared frames without sun
/// glitter, at least 4.9x on those with it (`docs/decisions.md`, "Sun glitter").
const UNEVEN_LIGHT: f32 = 3.0;
/// The ratio below which light that was uneven in the frame before counts as even again.
/// Glitter that spreads over most of the frame evens the light out while it is still
/// there: 1.45-2.2 on the shared Seagull frames 469 and 493 cut to their glitter alone
/// (the middle 30-50% of their width), 1.24-1.77 on that sequence's dark water.
const STILL_UNEVEN_LIGHT: f32 = 1.4;
/// The least grey level [`Grid::measure_light`] takes the darkest tenth for, so that
/// noise on nearly black water does not count as uneven light.
const DARK_FLOOR: f32 = 16.0;
/// Histogram bins of [`Grid::contrast_to_neighbourhood`].
const CONTRAST_BINS: usize = 512;
/// The range of scores its bins cover below the frame's best, in `log2` of the error per
/// factor: a ratio of 2^8 between the best cell's error and the lowest bin's.
const CONTRAST_SPAN: f32 = 8.0;
/// [`Grid::bins`] of a cell without a finite score.
const NO_BIN: u16 = u16::MAX;

/// The histogram of one window of bins ([`Grid::contrast_to_neighbourhood`]), with its
/// median tracked as the window slides: the median moves a few bins per step, so it is
/// found without scanning the histogram.
struct Window<'a> {
    histogram: &'a mut [u32],
    /// Values in the window.
    count: u32,
    /// The median's bin: the lowest bin with more than `count / 2` values at or below it.
    median_bin: usize,
    /// Values in the bins below `median_bin`.
    below: u32,
}

impl<'a> Window<'a> {
    /// An empty window over `histogram`, which is cleared.
    fn new(histogram: &'a mut [u32]) -> Self {
        histogram.fill(0);
        Self {
            histogram,
            count: 0,
            median_bin: 0,
            below: 0,
        }
    }

    /// Adds (`step` 1) or removes (-1) column `col` of the rows of cells in `band`
    /// (`cols` wide).
    fn add_column(&mut self, band: &[u16], cols: usize, col: usize, step: i32) {
        for line in band.chunks_exact(cols) {
            let bin = line[col];
            if bin == NO_BIN {
                continue;
            }
            let bin = bin as usize;
            self.histogram[bin] = self.histogram[bin].wrapping_add_signed(step);
            self.count = self.count.wrapping_add_signed(step);
            if bin < self.median_bin {
                self.below = self.below.wrapping_add_signed(step);
            }
        }
    }

    /// The median's bin (of the value of rank `count / 2`, as [`median_of_finite`]) and
    /// the median absolute deviation in bins: the least distance from it within which
    /// more than `count / 2` values lie. The window must not be empty.
    fn median_and_deviation(&mut self) -> (usize, usize) {
        let rank = self.count / 2;
        while self.below > rank {
            self.median_bin -= 1;
            self.below -= self.histogram[self.median_bin];
        }
        while self.below + self.histogram[self.median_bin] <= rank {
            self.below += self.histogram[self.median_bin];
            self.median_bin += 1;
        }
        let median = self.median_bin;
        let mut within = self.histogram[median];
        let mut distance = 0;
        while within <= rank {
            distance += 1;
            if distance <= median {
                within += self.histogram[median - distance];
            }
            if median + distance < self.histogram.len() {
                within += self.histogram[median + distance];
            }
        }
        (median, distance)
    }
}

/// [`Grid::blob_of`] of a cell that is not a candidate.
const NOT_A_CANDIDATE: u32 = u32::MAX;
/// [`Grid::blob_of`] of a candidate not labelled yet.
const UNLABELLED: u32 = u32::MAX - 1;

fn edges(count: usize, analysis: usize) -> impl Iterator<Item = u32> {
    (0..=count).map(move |i| (i * analysis / count) as u32)
}

impl Grid {
    /// Cell edges for a `cols x rows` grid over an analysis frame `downscale` times
    /// smaller than the `input_width x input_height` frame.
    pub fn new(
        cols: usize,
        rows: usize,
        analysis_size: (usize, usize),
        input_size: (u32, u32),
        downscale: u32,
    ) -> Result<Self> {
        let cells = cols * rows;
        let mut grid = Self {
            cols,
            rows,
            x_edges: try_alloc(cols + 1, "grid edges")?,
            y_edges: try_alloc(rows + 1, "grid edges")?,
            input_x_edges: try_alloc(cols + 1, "grid edges")?,
            input_y_edges: try_alloc(rows + 1, "grid edges")?,
            scores: try_alloc(cells, "grid scores")?,
            log_scores: try_alloc(cells, "grid scores")?,
            eligible: try_alloc(cells, "grid eligibility")?,
            order: try_alloc(cells, "grid order")?,
            selected_count: 0,
            band_max: try_alloc(cols, "grid sums")?,
            column_max: try_alloc(analysis_size.0, "grid sums")?,
            column_reference: try_alloc(analysis_size.0, "grid sums")?,
            column_sum: try_alloc(analysis_size.0, "grid sums")?,
            calibrate: false,
            local_contrast: false,
            local_radius: (LOCAL_RADIUS * rows).div_ceil(27).max(1),
            uneven_light: false,
            light_values: try_alloc(cells, "grid light")?,
            bins: try_alloc(cells, "grid neighbourhood")?,
            histogram: try_alloc(CONTRAST_BINS, "grid neighbourhood")?,
            row_values: try_alloc(cols, "grid calibration")?,
            row_medians: try_alloc(rows, "grid calibration")?,
            median_values: try_alloc(rows, "grid calibration")?,
            whole_objects: 0,
            blob_of: try_alloc(cells, "grid blobs")?,
            fill_stack: try_alloc(cells, "grid blobs")?,
            blob_cells: try_alloc(cells, "grid blobs")?,
            blob_ranked: try_alloc(cells, "grid blobs")?,
            blob_taken: try_alloc(cells, "grid blobs")?,
            picked: try_alloc(cells, "grid blobs")?,
        };
        for (dst, edge) in grid.x_edges.iter_mut().zip(edges(cols, analysis_size.0)) {
            *dst = edge;
        }
        for (dst, edge) in grid.y_edges.iter_mut().zip(edges(rows, analysis_size.1)) {
            *dst = edge;
        }
        for (dst, &edge) in grid.input_x_edges.iter_mut().zip(&grid.x_edges) {
            *dst = edge * downscale;
        }
        for (dst, &edge) in grid.input_y_edges.iter_mut().zip(&grid.y_edges) {
            *dst = edge * downscale;
        }
        grid.input_x_edges[cols] = input_size.0;
        grid.input_y_edges[rows] = input_size.1;
        Ok(grid)
    }

    /// Scores every cell from the noise remover's `log2` map (analysis resolution,
    /// `width` wide; `-inf` = no error): the cell's mean of `2^log`, computed as a
    /// log-sum-exp so that it never under- or overflows; [`Grid::log_scores`] get the
    /// `log2` of the means. The map holds products of `degree` factors of `error + floor`
    /// (`degree = 5^passes`), so [`Grid::scores`] get each mean's `degree`-th root less
    /// `floor`: a typical error level of the cell in the detector's own units, ranked
    /// like the means.
    #[inline(always)]
    pub fn compute_scores(&mut self, log_map: &[f32], width: usize, degree: f32, floor: f32) {
        for row in 0..self.rows {
            let (y0, y1) = (self.y_edges[row] as usize, self.y_edges[row + 1] as usize);
            let band = &log_map[y0 * width..y1 * width];
            // Pass 1: the largest value of every cell (column maxima over the band first,
            // so that the inner loops run over whole rows and vectorise).
            self.column_max.fill(f32::NEG_INFINITY);
            for line in band.chunks_exact(width) {
                for (max, &v) in self.column_max.iter_mut().zip(line) {
                    *max = max.max(v);
                }
            }
            for col in 0..self.cols {
                let (x0, x1) = (self.x_edges[col] as usize, self.x_edges[col + 1] as usize);
                let cell_max = self.column_max[x0..x1]
                    .iter()
                    .fold(f32::NEG_INFINITY, |m, &v| m.max(v));
                self.band_max[col] = cell_max;
                // Cells without any value are skipped below by a reference of +inf.
                let reference = if cell_max == f32::NEG_INFINITY {
                    f32::INFINITY
                } else {
                    cell_max
                };
                self.column_reference[x0..x1].fill(reference);
            }
            // Pass 2: the sum of 2^(v - cell max) per column, then per cell.
            self.column_sum.fill(0.0);
            for line in band.chunks_exact(width) {
                for ((sum, &v), &reference) in self
                    .column_sum
                    .iter_mut()
                    .zip(line)
                    .zip(&self.column_reference)
                {
                    *sum += fast_exp2(v - reference);
                }
            }
            for col in 0..self.cols {
                let (x0, x1) = (self.x_edges[col] as usize, self.x_edges[col + 1] as usize);
                let area = (x1 - x0) * (y1 - y0);
                let max = self.band_max[col];
                let sum: f32 = self.column_sum[x0..x1].iter().sum();
                self.log_scores[row * self.cols + col] = if max == f32::NEG_INFINITY {
                    f32::NEG_INFINITY
                } else {
                    max + fast_log2(sum) - fast_log2(area as f32)
                };
            }
        }
        if self.calibrate {
            self.calibrate_rows();
        }
        if self.local_contrast && self.uneven_light {
            self.contrast_to_neighbourhood(degree);
            for (score, &z) in self.scores.iter_mut().zip(&self.log_scores) {
                *score = z.max(0.0);
            }
            return;
        }
        let inv_degree = 1.0 / degree;
        for (score, &log_score) in self.scores.iter_mut().zip(&self.log_scores) {
            *score = (fast_exp2(log_score * inv_degree) - floor).max(0.0);
        }
    }

    /// Measures the light of the frame's water from its analysis luma (`width` wide)
    /// into [`Grid::uneven_light`]: whether the brightest tenth of the eligible cells'
    /// mean grey levels ([`Grid::compute_eligibility`] first) is at least
    /// [`UNEVEN_LIGHT`] times the darkest tenth's (that one counted as at least
    /// [`DARK_FLOOR`]), or, where the frame before was unevenly lit, at least
    /// [`STILL_UNEVEN_LIGHT`] times. Sun glitter makes part of the water many times
    /// brighter than the rest, and every detector's error there many times larger;
    /// water under an even sky varies far less (at most 2.6x on the shared frames without
    /// glitter). As the glitter spreads over the whole frame the ratio falls again, so
    /// once the light is uneven it takes a nearly even frame to end it.
    pub fn measure_light(&mut self, luma: &[u8], width: usize) {
        let mut count = 0;
        for row in 0..self.rows {
            let (y0, y1) = (self.y_edges[row] as usize, self.y_edges[row + 1] as usize);
            self.column_sum.fill(0.0);
            for line in luma[y0 * width..y1 * width].chunks_exact(width) {
                for (sum, &v) in self.column_sum.iter_mut().zip(line) {
                    *sum += v as f32;
                }
            }
            for col in 0..self.cols {
                if !self.eligible[row * self.cols + col] {
                    continue;
                }
                let (x0, x1) = (self.x_edges[col] as usize, self.x_edges[col + 1] as usize);
                let area = ((x1 - x0) * (y1 - y0)).max(1) as f32;
                self.light_values[count] = self.column_sum[x0..x1].iter().sum::<f32>() / area;
                count += 1;
            }
        }
        let threshold = match self.uneven_light {
            true => STILL_UNEVEN_LIGHT,
            false => UNEVEN_LIGHT,
        };
        self.uneven_light = false;
        if count == 0 {
            return;
        }
        let values = &mut self.light_values[..count];
        let (_, &mut dark, _) = values.select_nth_unstable_by(count / 10, f32::total_cmp);
        let (_, &mut bright, _) =
            values.select_nth_unstable_by(count - 1 - count / 10, f32::total_cmp);
        self.uneven_light = bright >= threshold * dark.max(DARK_FLOOR);
    }

    /// Replaces every cell's log score by how far it stands out from the cells around
    /// it: `(score - median) / spread` over the finite scores of the square of
    /// `2 * local_radius + 1` cells centred on it (cut at the grid's edges), the spread
    /// being their median absolute deviation from that median, at least [`MIN_SPREAD`]
    /// per factor of the noise remover's products (`degree`). Sun glitter spreads a high
    /// but uneven error over a wide area, so its cells stand out little from one another;
    /// an object is small against its neighbourhood and stands out from it however calm
    /// or rough the water around it is.
    ///
    /// The median and the deviation come from a histogram of the window's scores in
    /// [`CONTRAST_BINS`] bins over the frame's top [`CONTRAST_SPAN`] (lower scores count
    /// in the lowest bin), slid along each row of cells with its median tracked
    /// ([`Window`]): a bin's width is below the smallest spread, and the cost is a few
    /// operations per cell.
    fn contrast_to_neighbourhood(&mut self, degree: f32) {
        let (cols, rows, radius) = (self.cols, self.rows, self.local_radius);
        let top = self
            .log_scores
            .iter()
            .filter(|v| v.is_finite())
            .fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        if top == f32::NEG_INFINITY {
            return;
        }
        let low = top - CONTRAST_SPAN * degree;
        let per_bin = (CONTRAST_SPAN * degree / (CONTRAST_BINS - 1) as f32).max(f32::MIN_POSITIVE);
        for (bin, &score) in self.bins.iter_mut().zip(&self.log_scores) {
            *bin = match score.is_finite() {
                true => (((score - low) / per_bin).max(0.0) as usize).min(CONTRAST_BINS - 1) as u16,
                false => NO_BIN,
            };
        }
        let min_spread = MIN_SPREAD * degree;
        for row in 0..rows {
            let band =
                &self.bins[row.saturating_sub(radius) * cols..(row + radius + 1).min(rows) * cols];
            let mut window = Window::new(&mut self.histogram);
            for col in 0..radius.min(cols) {
                window.add_column(band, cols, col, 1);
            }
            for col in 0..cols {
                if col + radius < cols {
                    window.add_column(band, cols, col + radius, 1);
                }
                if col > radius {
                    window.add_column(band, cols, col - radius - 1, -1);
                }
                let cell = row * cols + col;
                let score = self.log_scores[cell];
                if !score.is_finite() {
                    continue;
                }
                // The cell itself is in its window, so the window is never empty.
                let (median_bin, distance) = window.median_and_deviation();
                let median = low + (median_bin as f32 + 0.5) * per_bin;
                let spread = (distance as f32 * per_bin).max(min_spread);
                // The windows count the bins, so the cell's score can be replaced now.
                self.log_scores[cell] = (score - median) / spread;
            }
        }
    }

    /// Scales down the rows of cells whose water is rougher than the frame's: every cell
    /// of a row whose median cell error is above the median of the rows' medians is
    /// divided by that excess (in log2 units, subtracted); calmer rows are left as they
    /// are, so their small ripples are not blown up. Perspective makes waves near the
    /// camera larger in pixels than far away and every detector's error grows with
    /// them; a row of cells lies at one distance (for a level camera), and objects fill
    /// few cells of a row, so its median is the typical error of the water there.
    fn calibrate_rows(&mut self) {
        let mut rows_with_sea = 0;
        for (row, scores) in self.log_scores.chunks_exact(self.cols).enumerate() {
            self.row_medians[row] = match median_of_finite(scores, &mut self.row_values) {
                Some(median) => {
                    self.median_values[rows_with_sea] = median;
                    rows_with_sea += 1;
                    median
                }
                None => f32::NAN,
            };
        }
        if rows_with_sea == 0 {
            return;
        }
        // The row medians are finite: their median is selected in place.
        let (_, &mut frame_median, _) = self.median_values[..rows_with_sea]
            .select_nth_unstable_by(rows_with_sea / 2, f32::total_cmp);
        for (scores, &median) in self
            .log_scores
            .chunks_exact_mut(self.cols)
            .zip(&self.row_medians)
        {
            if median > frame_median {
                for score in scores {
                    *score -= median - frame_median;
                }
            }
        }
    }

    /// Marks the cells that contain at least one sea pixel of `mask`.
    pub fn compute_eligibility(&mut self, mask: &SeaMask) {
        if !mask.active {
            self.eligible.fill(true);
            return;
        }
        for row in 0..self.rows {
            let (y0, y1) = (self.y_edges[row], self.y_edges[row + 1]);
            for col in 0..self.cols {
                let (x0, x1) = (self.x_edges[col] as usize, self.x_edges[col + 1] as usize);
                self.eligible[row * self.cols + col] = mask.start[x0..x1]
                    .iter()
                    .zip(&mask.end[x0..x1])
                    .any(|(&start, &end)| start < y1 && end > y0 && start < end);
            }
        }
    }

    /// Picks the `k` best eligible cells (fewer if fewer are eligible): their indices,
    /// best first, ties broken by the lower index, are then [`Grid::selected`].
    ///
    /// With [`Grid::whole_objects`] = P and `k` below P% of the cells, the best P% of
    /// the cells are candidates instead, and their 8-connected blobs stand for objects:
    /// the metric finds an object when half of its box is covered, so a blob's best half
    /// (its core, rounded up) finds it and the rest of it adds nothing. Blobs are taken
    /// by their best cell's score over the square root of their core's size
    /// ([`Grid::scores`]; between the best peak first and the most peak per cell,
    /// `docs/decisions.md`, "Selecting cells"), each whole core if it still fits in `k` (else the
    /// next blob is tried), the cores' cells best first; what is left of `k` goes to the
    /// other candidates, best first. The selection is then in that order.
    pub fn select(&mut self, k: usize) -> &[u32] {
        let percent = self.whole_objects as usize;
        let share = (percent * self.cols * self.rows + 50) / 100;
        if percent == 0 || share <= k {
            return self.select_best(k);
        }
        // The candidates are every eligible cell where fewer than `share` are.
        let candidates = self.select_best(share).len();
        let k = k.min(candidates);
        if candidates > k {
            self.prefer_whole_objects(candidates, k);
        }
        self.selected_count = k;
        self.selected()
    }

    /// Reorders `order[..candidates]` (best first) so that its first `k` cells are the
    /// whole-object selection of [`Grid::select`].
    fn prefer_whole_objects(&mut self, candidates: usize, k: usize) {
        self.blob_of.fill(NOT_A_CANDIDATE);
        for &cell in &self.order[..candidates] {
            self.blob_of[cell as usize] = UNLABELLED;
        }
        // Label the blobs from the best cell down, so blob numbers follow peaks.
        let mut blobs = 0;
        for at in 0..candidates {
            let seed = self.order[at] as usize;
            if self.blob_of[seed] != UNLABELLED {
                continue;
            }
            let blob = blobs as u32;
            blobs += 1;
            self.blob_of[seed] = blob;
            self.fill_stack[0] = seed as u32;
            let mut stacked = 1;
            let mut size = 0;
            while stacked > 0 {
                stacked -= 1;
                let cell = self.fill_stack[stacked] as usize;
                size += 1;
                let (row, col) = (cell / self.cols, cell % self.cols);
                for dr in -1isize..=1 {
                    for dc in -1isize..=1 {
                        let (r, c) = (row as isize + dr, col as isize + dc);
                        if r < 0 || c < 0 || r >= self.rows as isize || c >= self.cols as isize {
                            continue;
                        }
                        let next = r as usize * self.cols + c as usize;
                        if self.blob_of[next] == UNLABELLED {
                            self.blob_of[next] = blob;
                            self.fill_stack[stacked] = next as u32;
                            stacked += 1;
                        }
                    }
                }
            }
            self.blob_cells[blob as usize] = size;
            self.blob_ranked[blob as usize] = seed as u32;
        }
        // Take the cores that fit, by the peak's score in the detector's units over the
        // square root of the core's size (ties to the better peak).
        let core = |cells: u32| cells.div_ceil(2) as usize;
        let priority = |blob: usize| {
            self.scores[self.blob_ranked[blob] as usize]
                / (core(self.blob_cells[blob]) as f32).sqrt()
        };
        for blob in 0..blobs {
            self.fill_stack[blob] = blob as u32;
        }
        self.fill_stack[..blobs].sort_unstable_by(|&a, &b| {
            priority(b as usize)
                .total_cmp(&priority(a as usize))
                .then(a.cmp(&b))
        });
        let mut left = k;
        for &blob in &self.fill_stack[..blobs] {
            let need = core(self.blob_cells[blob as usize]);
            self.blob_taken[blob as usize] = need <= left;
            if need <= left {
                left -= need;
            }
        }
        // The taken cores' cells best first, then the other candidates best first.
        self.blob_ranked[..blobs].fill(0);
        let mut picked = 0;
        let mut rest = k - left;
        for at in 0..candidates {
            let cell = self.order[at];
            let blob = self.blob_of[cell as usize] as usize;
            let rank = self.blob_ranked[blob] as usize;
            self.blob_ranked[blob] += 1;
            if self.blob_taken[blob] && rank < core(self.blob_cells[blob]) {
                self.picked[picked] = cell;
                picked += 1;
            } else if rest < k {
                self.picked[rest] = cell;
                rest += 1;
            }
        }
        self.order[..k].copy_from_slice(&self.picked[..k]);
    }

    /// The plain selection of [`Grid::select`]: the `k` best eligible cells, best first.
    fn select_best(&mut self, k: usize) -> &[u32] {
        let mut count = 0;
        for (cell, &eligible) in self.eligible.iter().enumerate() {
            if eligible {
                self.order[count] = cell as u32;
                count += 1;
            }
        }
        let scores = &self.log_scores;
        let better = |a: &u32, b: &u32| -> Ordering {
            scores[*b as usize]
                .total_cmp(&scores[*a as usize])
                .then(a.cmp(b))
        };
        let candidates = &mut self.order[..count];
        let k = k.min(count);
        if k > 0 {
            if k < count {
                candidates.select_nth_unstable_by(k - 1, better);
            }
            candidates[..k].sort_unstable_by(better);
        }
        self.selected_count = k;
        self.selected()
    }

    /// The cells picked by the last [`Grid::select`], best first.
    pub fn selected(&self) -> &[u32] {
        &self.order[..self.selected_count]
    }
}

/// The median (the upper one of an even count) of the finite values, using `scratch`
/// (at least as long as `values`); `None` when none is finite.
fn median_of_finite(values: &[f32], scratch: &mut [f32]) -> Option<f32> {
    let mut count = 0;
    for &value in values {
        if value.is_finite() {
            scratch[count] = value;
            count += 1;
        }
    }
    if count == 0 {
        return None;
    }
    let (_, &mut median, _) = scratch[..count].select_nth_unstable_by(count / 2, f32::total_cmp);
    Some(median)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::horizon::{Attitude, Horizon};

    fn log2_map(values: &[f32]) -> Vec<f32> {
        values.iter().map(|v| v.log2()).collect()
    }

    /// A 48 x 27 grid of 2 x 2 pixel cells: sun glitter over the left half (log errors
    /// 4..7, uneven from cell to cell), calm water right (0 +- 0.05) with one object of
    /// log error 3 at row 13, column 36; the luma bright (200) under the glitter and
    /// `right_luma` elsewhere. Returns the grid's two best cells.
    fn glitter_and_object(local_contrast: bool, right_luma: u8) -> Vec<u32> {
        let (cols, rows) = (48, 27);
        let (width, height) = (2 * cols, 2 * rows);
        let mut map = vec![0.0f32; width * height];
        let mut luma = vec![right_luma; width * height];
        for y in 0..height {
            for x in 0..width {
                let (row, col) = (y / 2, x / 2);
                let hash = ((row * 7919 + col * 104_729) % 61) as f32 / 60.0;
                map[y * width + x] = if col < cols / 2 {
                    luma[y * width + x] = 200;
                    4.0 + 3.0 * hash
                } else if (row, col) == (13, 36) {
                    3.0
                } else {
                    0.05 * (2.0 * hash - 1.0)
                };
            }
        }
        let mut grid = Grid::new(
            cols,
            rows,
            (width, height),
            (width as u32, height as u32),
            1,
        )
        .unwrap();
        grid.local_contrast = local_contrast;
        grid.eligible.fill(true);
        grid.measure_light(&luma, width);
        grid.compute_scores(&map, width, 1.0, 0.0);
        grid.select(2).to_vec()
    }

    #[test]
    fn unevenly_lit_water_ranks_cells_against_their_neighbourhood() {
        let object = 13 * 48 + 36;
        let plain = glitter_and_object(false, 40);
        assert!(
            !plain.contains(&object),
            "the glitter outranks the object: {plain:?}"
        );
        let contrast = glitter_and_object(true, 40);
        assert_eq!(contrast[0], object, "{contrast:?}");
        // Evenly lit (right half as bright as the glitter): ranked by the error itself.
        assert_eq!(glitter_and_object(true, 200), plain);
        assert_eq!(glitter_and_object(true, 100), plain);
    }

    #[test]
    fn the_sliding_histogram_gives_the_exact_median_and_deviation_within_a_bin() {
        let (cols, rows) = (48, 27);
        let mut grid = Grid::new(cols, rows, (cols, rows), (cols as u32, rows as u32), 1).unwrap();
        let mut state = 12345u32;
        for score in grid.log_scores.iter_mut() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let unit = (state >> 8) as f32 / (1u32 << 24) as f32;
            // A tenth of the cells in the sky; the rest 0..4, a few far below.
            *score = match (state >> 4) % 10 {
                0 => f32::NEG_INFINITY,
                1 => -20.0 * unit,
                _ => 4.0 * unit,
            };
        }
        let raw = grid.log_scores.clone();
        grid.contrast_to_neighbourhood(1.0);
        let r = grid.local_radius;
        for row in 0..rows {
            for col in 0..cols {
                let score = raw[row * cols + col];
                if !score.is_finite() {
                    assert_eq!(grid.log_scores[row * cols + col], score);
                    continue;
                }
                let mut window: Vec<f32> = (row.saturating_sub(r)..(row + r + 1).min(rows))
                    .flat_map(|y| {
                        (col.saturating_sub(r)..(col + r + 1).min(cols)).map(move |x| (y, x))
                    })
                    .map(|(y, x)| raw[y * cols + x])
                    .filter(|v| v.is_finite())
                    .collect();
                window.sort_by(f32::total_cmp);
                let median = window[window.len() / 2];
                let mut deviations: Vec<f32> = window.iter().map(|v| (v - median).abs()).collect();
                deviations.sort_by(f32::total_cmp);
                let spread = deviations[deviations.len() / 2].max(MIN_SPREAD);
                let exact = (score - median) / spread;
                let got = grid.log_scores[row * cols + col];
                assert!(
                    (got - exact).abs() <= 0.05 * (1.0 + exact.abs()),
                    "cell ({row}, {col}): {got} against {exact}"
                );
            }
        }
    }

    #[test]
    fn the_light_is_uneven_only_where_the_bright_tenth_is_three_times_the_dark() {
        let mut grid = Grid::new(4, 5, (4, 5), (4, 5), 1).unwrap();
        grid.eligible.fill(true);
        let mut uneven = |luma: &[u8]| {
            grid.measure_light(luma, 4);
            grid.uneven_light
        };
        // Nearly black water counts as grey level 16: noise there is not uneven light.
        let mut dark = [2u8; 20];
        dark[..4].fill(40);
        assert!(!uneven(&dark));
        let mut luma = [50u8; 20];
        assert!(!uneven(&luma));
        luma[..4].fill(149); // 2.98x
        assert!(!uneven(&luma));
        luma[..4].fill(150);
        assert!(uneven(&luma));
        // Cells in the sky (not eligible) do not count: the rest is even.
        grid.eligible[..4].fill(false);
        grid.measure_light(&luma, 4);
        assert!(!grid.uneven_light);
    }

    #[test]
    fn uneven_light_lasts_while_the_glitter_spreads_and_ends_when_the_light_is_even() {
        let mut grid = Grid::new(4, 5, (4, 5), (4, 5), 1).unwrap();
        grid.eligible.fill(true);
        let mut uneven = |bright_cells: usize, bright: u8, dark: u8| {
            let mut luma = [dark; 20];
            luma[..bright_cells].fill(bright);
            grid.measure_light(&luma, 4);
            grid.uneven_light
        };
        // 2x: even light, however long it lasts.
        assert!(!uneven(4, 100, 50));
        assert!(!uneven(4, 100, 50));
        // Glitter comes in (4x), then covers more and more of the water: the darkest
        // tenth brightens, the ratio falls to 2x and 1.5x, and the light counts as uneven
        // until it is nearly even (1.2x).
        assert!(uneven(4, 200, 50));
        assert!(uneven(12, 200, 100));
        assert!(uneven(17, 200, 133));
        assert!(!uneven(17, 200, 167));
        assert!(!uneven(12, 200, 100), "it takes 3x again to start");
    }

    #[test]
    fn calibration_scales_down_rough_rows_and_leaves_calm_ones() {
        // 4 x 3 cells of 2 x 2 pixels: a calm top row with one object (error 8), a middle
        // row of 2, and rough water near the camera (bottom row, 16 everywhere).
        let (cols, rows) = (4, 3);
        let cell_errors = [
            1.0, 8.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 16.0, 16.0, 16.0, 16.0f32,
        ];
        let mut map = vec![0.0f32; 8 * 6];
        for y in 0..6 {
            for x in 0..8 {
                map[y * 8 + x] = cell_errors[(y / 2) * cols + x / 2].log2();
            }
        }
        let mut plain = Grid::new(cols, rows, (8, 6), (8, 6), 1).unwrap();
        plain.compute_scores(&map, 8, 1.0, 0.0);
        plain.eligible.fill(true);
        assert_eq!(plain.select(1), [8], "rough water outranks the object");
        let mut calibrated = Grid::new(cols, rows, (8, 6), (8, 6), 1).unwrap();
        calibrated.calibrate = true;
        calibrated.compute_scores(&map, 8, 1.0, 0.0);
        calibrated.eligible.fill(true);
        assert_eq!(calibrated.select(1), [1], "the object ranks first");
        // The rows' medians are 1, 2 and 16; the frame's (the median of those) is 2: the
        // calm rows keep their scores, the rough one comes down to 2.
        for cell in 0..8 {
            assert!((calibrated.scores[cell] - plain.scores[cell]).abs() < 1e-4);
        }
        for cell in 8..12 {
            assert!(
                (calibrated.scores[cell] - 2.0).abs() < 1e-4,
                "{}",
                calibrated.scores[cell]
            );
        }
    }

    #[test]
    fn cell_means_and_edges() {
        // 8x4 analysis map, 4x2 grid, each cell 2x2.
        let map: Vec<f32> = (1..=32).map(|i| i as f32).collect();
        let mut grid = Grid::new(4, 2, (8, 4), (17, 9), 2).unwrap();
        grid.compute_scores(&log2_map(&map), 8, 1.0, 0.0);
        // Cell (0,0): 1, 2, 9, 10 -> 5.5; cell 7: 23, 24, 31, 32 -> 27.5.
        assert!((grid.log_scores[0] - 5.5f32.log2()).abs() < 1e-5);
        assert!((grid.log_scores[7] - 27.5f32.log2()).abs() < 1e-5);
        assert!((grid.scores[0] - 5.5).abs() < 1e-4);
        assert!((grid.scores[7] - 27.5).abs() < 1e-4);
        // As products of 25 factors with a floor of 0.5: the 25th root less the floor.
        grid.compute_scores(&log2_map(&map), 8, 25.0, 0.5);
        assert!((grid.scores[0] - (5.5f32.powf(1.0 / 25.0) - 0.5)).abs() < 1e-5);
        assert_eq!(grid.input_x_edges, [0, 4, 8, 12, 17]);
        assert_eq!(grid.input_y_edges, [0, 4, 9]);
    }

    #[test]
    fn uneven_cells_cover_every_pixel_once() {
        let map = vec![0.0f32; 50 * 27];
        let mut grid = Grid::new(48, 27, (50, 27), (50, 27), 1).unwrap();
        grid.compute_scores(&map, 50, 1.0, 0.0);
        assert!(grid.log_scores.iter().all(|&s| s.abs() < 1e-6));
        assert_eq!(*grid.x_edges.last().unwrap(), 50);
    }

    #[test]
    fn means_far_beyond_f32_range_still_rank() {
        // log2 values of -400 and -300: 2^-400 is not an f32, yet the cells order.
        let mut map = vec![-400.0f32; 4];
        map[2] = -300.0;
        map[3] = f32::NEG_INFINITY;
        let mut grid = Grid::new(4, 1, (4, 1), (4, 1), 1).unwrap();
        grid.compute_scores(&map, 4, 125.0, 0.0);
        assert_eq!(grid.log_scores[..3], [-400.0, -400.0, -300.0]);
        assert_eq!(grid.log_scores[3], f32::NEG_INFINITY);
        grid.eligible.fill(true);
        assert_eq!(grid.select(4), &[2, 0, 1, 3]);
    }

    #[test]
    fn selects_the_best_cells_best_first_with_stable_ties() {
        let mut grid = Grid::new(3, 2, (3, 2), (3, 2), 1).unwrap();
        grid.log_scores
            .copy_from_slice(&[0.5, 0.9, 0.1, 0.9, 0.0, 0.7]);
        grid.eligible.fill(true);
        assert_eq!(grid.select(3), &[1, 3, 5]);
        assert_eq!(grid.select(10), &[1, 3, 5, 0, 2, 4]);
        grid.eligible[1] = false;
        assert_eq!(grid.select(2), &[3, 5]);
    }

    #[test]
    fn whole_objects_take_the_best_half_of_each_blob_that_fits() {
        // 10 x 10 cells. A boat of 3 x 3 cells with the best scores, a swimmer of one
        // cell and a buoy of two cells elsewhere; the rest is calm water.
        let mut grid = Grid::new(10, 10, (10, 10), (10, 10), 1).unwrap();
        grid.log_scores.fill(0.0);
        for (i, cell) in [11, 12, 13, 21, 22, 23, 31, 32, 33].iter().enumerate() {
            grid.log_scores[*cell] = 9.0 - 0.1 * i as f32;
        }
        grid.log_scores[77] = 5.0; // the swimmer
        grid.log_scores[55] = 4.5; // the buoy, with its neighbour
        grid.log_scores[56] = 3.0;
        grid.scores.copy_from_slice(&grid.log_scores.clone());
        grid.eligible.fill(true);
        // Plain: the budget of 3 goes to the boat, whose 9 cells it cannot half cover.
        assert_eq!(grid.select(3), &[11, 12, 13]);
        grid.whole_objects = 12; // 12 of 100 cells are candidates: every blob.
                                 // The boat's core (5 cells) does not fit in 3; the swimmer's (1) and the buoy's
                                 // (1) do, and the boat's best cell takes what is left.
        assert_eq!(grid.select(3), &[77, 55, 11]);
        // The swimmer (score 5 for a core of one cell) and the buoy (4.5 for one) come
        // before the boat (9 for five: 9 / sqrt(5) = 4.02): with 6, the boat's core no
        // longer fits after them.
        assert_eq!(grid.select(6), &[77, 55, 11, 12, 13, 21]);
        // With 7 every core fits, best cells first.
        assert_eq!(grid.select(7), &[11, 12, 13, 21, 22, 77, 55]);
        // At the candidates' share or above, the plain selection.
        let plain: Vec<u32> = {
            let mut other = Grid::new(10, 10, (10, 10), (10, 10), 1).unwrap();
            other.log_scores.copy_from_slice(&grid.log_scores);
            other.scores.copy_from_slice(&grid.scores);
            other.eligible.fill(true);
            other.select(12).to_vec()
        };
        assert_eq!(grid.select(12), plain.as_slice());
        // Cells outside the sea are never candidates.
        grid.eligible[77] = false;
        assert_eq!(grid.select(3), &[55, 11, 12]);
    }

    #[test]
    fn cells_wholly_in_the_sky_are_never_selected() {
        // Horizon through the middle row of a 40x20 frame; the sky has the largest error.
        let horizon = Horizon::new(
            &Attitude {
                altitude_m: 0.0,
                pitch_rad: 0.0,
                roll_rad: 0.0,
                yaw_rad: 0.0,
            },
            30.0,
            40.0,
            20.0,
        )
        .unwrap();
        let mut mask = SeaMask::new(40, 20).unwrap();
        mask.update(Some(&horizon), 40.0, 20.0, 1, 0.0);
        let mut grid = Grid::new(4, 4, (40, 20), (40, 20), 1).unwrap();
        grid.compute_eligibility(&mask);
        let mut map = vec![0.1f32; 800];
        map[..400].fill(1.0);
        grid.compute_scores(&log2_map(&map), 40, 1.0, 0.0);
        let selected = grid.select(16).to_vec();
        assert_eq!(selected.len(), 8);
        assert!(selected.iter().all(|&cell| cell >= 8), "{selected:?}");
    }
}
