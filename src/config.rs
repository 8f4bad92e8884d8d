//! The pipeline's configuration in Rust terms, its validation, and the sizes
//! derived from it (analysis resolution, grid, number of cells to select).

use crate::error;
use crate::error::Result;

/// Largest accepted frame width or height, in pixels.
pub const MAX_FRAME_SIDE: u32 = 16384;
/// Largest accepted integer downscale factor.
pub const MAX_DOWNSCALE: u32 = 16;
/// Largest accepted number of grid columns or rows.
pub const MAX_GRID_SIDE: u32 = 1024;
/// Largest accepted momentum (error maps averaged).
pub const MAX_MOMENTUM: u32 = 16;
/// Largest accepted number of noise-remover passes.
pub const MAX_NOISE_PASSES: u32 = 8;
/// Largest accepted detector history (frames).
pub const MAX_HISTORY: u32 = 64;
/// Largest accepted block alignment, in pixels.
pub const MAX_ALIGN: u32 = 512;
/// Most threads of a pipeline, the caller's included.
pub const MAX_THREADS: u32 = 8;
/// Analysis width that the automatic downscale aims for.
pub const AUTO_ANALYSIS_WIDTH: u32 = 960;
/// Default of [`Config::attitude_extrapolation_us`]: 100 ms, two samples at 20 Hz.
pub const DEFAULT_ATTITUDE_EXTRAPOLATION_US: u32 = 100_000;
/// Largest [`Config::attitude_extrapolation_us`]: 10 s.
pub const MAX_ATTITUDE_EXTRAPOLATION_US: u32 = 10_000_000;

/// Layout of the pixels of an input frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// One 8-bit luma plane.
    Gray8,
    /// Packed 8-bit R, G, B.
    Rgb24,
    /// Packed 8-bit B, G, R.
    Bgr24,
    /// 8-bit luma plane, then one plane of interleaved U, V at half resolution.
    Nv12,
    /// 8-bit luma plane, then U and V planes at half resolution.
    I420,
}

impl PixelFormat {
    /// Whether the chroma planes are subsampled 2x2 (so width and height must be even).
    pub fn is_420(self) -> bool {
        matches!(self, PixelFormat::Nv12 | PixelFormat::I420)
    }

    /// Number of planes the format uses.
    pub fn plane_count(self) -> usize {
        match self {
            PixelFormat::Gray8 | PixelFormat::Rgb24 | PixelFormat::Bgr24 => 1,
            PixelFormat::Nv12 => 2,
            PixelFormat::I420 => 3,
        }
    }

    /// Bytes of one row of plane `plane` for a frame `width` pixels wide.
    pub fn row_bytes(self, plane: usize, width: usize) -> usize {
        let half = width.div_ceil(2);
        match (self, plane) {
            (PixelFormat::Rgb24 | PixelFormat::Bgr24, 0) => width * 3,
            (_, 0) => width,
            (PixelFormat::Nv12, 1) => half * 2,
            (PixelFormat::I420, 1 | 2) => half,
            _ => 0,
        }
    }

    /// Rows of plane `plane` for a frame `height` pixels high.
    pub fn plane_rows(self, plane: usize, height: usize) -> usize {
        if plane == 0 {
            height
        } else {
            height.div_ceil(2)
        }
    }
}

/// Which detector produces the error map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DetectorKind {
    /// `|F_t - F_{t-1}|`.
    FrameDiff,
    /// `|F_t - mean of the previous k frames|`.
    MeanFilter,
    /// Zivkovic's adaptive Gaussian mixture (MOG2); distance to the background model.
    Gmm,
    /// `|F_t - autoencoder(F_t-n .. F_t-1)|` with an ONNX model.
    Autoencoder,
}

impl DetectorKind {
    /// Every classical detector, in a fixed order.
    pub const CLASSICAL: [DetectorKind; 3] = [
        DetectorKind::FrameDiff,
        DetectorKind::MeanFilter,
        DetectorKind::Gmm,
    ];
    /// Every detector.
    pub const ALL: [DetectorKind; 4] = [
        DetectorKind::FrameDiff,
        DetectorKind::MeanFilter,
        DetectorKind::Gmm,
        DetectorKind::Autoencoder,
    ];

    /// The short name used by the tools (`frame_diff`, `mean_filter`, `gmm`).
    pub fn name(self) -> &'static str {
        match self {
            DetectorKind::FrameDiff => "frame_diff",
            DetectorKind::MeanFilter => "mean_filter",
            DetectorKind::Gmm => "gmm",
            DetectorKind::Autoencoder => "autoencoder",
        }
    }

    /// Looks a detector up by its short name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|kind| kind.name() == name)
    }
}

/// Every setting of the pipeline. [`Config::new`] gives the paper's defaults.
#[derive(Clone, Debug)]
pub struct Config {
    /// Input frame width in pixels.
    pub width: u32,
    /// Input frame height in pixels.
    pub height: u32,
    /// Pixel format of every pushed frame.
    pub format: PixelFormat,
    /// Detector producing the error map.
    pub detector: DetectorKind,
    /// Integer factor from input to analysis resolution; 0 picks one (see [`Config::downscale_factor`]).
    pub downscale: u32,
    /// Grid columns (paper: 48).
    pub grid_cols: u32,
    /// Grid rows (paper: 27).
    pub grid_rows: u32,
    /// Share of the frame's area to propose, in (0, 1] (paper: 0.05).
    pub bandwidth: f32,
    /// At most this many rectangles; 0 = no limit beyond the selected cells.
    pub max_rois: u32,
    /// Cover the selected cells' budget with at most this many rectangles, their union
    /// no larger than the selection (for encoders that take only a few regions; see
    /// [`crate::merge`]); 0 = off.
    pub max_regions: u32,
    /// How far, in microseconds, a frame's attitude may be extrapolated past the
    /// attitude stream's first or last sample; frames further from every sample get no
    /// attitude (0 = interpolate only).
    pub attitude_extrapolation_us: u32,
    /// Merge selected cells that touch (also at corners) into one rectangle.
    pub merge: bool,
    /// Error maps averaged by the frame momentum (paper: 2).
    pub momentum: u32,
    /// Camera-motion compensation: move the detector's history (and the momentum's
    /// maps) by the global translation estimated between consecutive frames
    /// ([`crate::motion`]).
    pub motion: Motion,
    /// Colour contrast: multiply the error map by how far each place's colour stands
    /// out from its neighbourhood's ([`crate::color`]).
    pub color_contrast: ColorContrast,
    /// Where the frame's water is unevenly lit (sun glitter), rank each grid cell by
    /// how far its error stands out from the cells around it rather than by the error
    /// itself ([`crate::Grid::compute_scores`]).
    pub local_contrast: LocalContrast,
    /// Passes of the local noise remover (paper: 3).
    pub noise_passes: u32,
    /// Frames the mean filter averages (k); history of later detectors.
    pub history: u32,
    /// Focal length in input pixels; 0 = unknown (horizon cutter off).
    pub focal_length_px: f32,
    /// Extra input rows cut below the horizon line (negative keeps more).
    pub horizon_margin_px: f32,
    /// Grow rectangles outward to multiples of this many pixels; 0 = off.
    pub align_px: u32,
    /// Gaussian mixture: frames of history (learning rate 1/history).
    pub gmm_history: u32,
    /// Autoencoder: the ONNX model (`None` = the built-in default model).
    pub model: Option<ModelSource>,
    /// Vector instructions of the kernels (the results are the same either way).
    pub simd: Simd,
    /// Threads of the pipeline, the caller's included (1..=8): the helpers share the
    /// autoencoder's layers on the CPU and the rows of the stages around it.
    pub threads: u32,
    /// Scale down the rows of cells rougher than the frame's median row to it, so that a
    /// score means the same near the camera and far away ([`crate::Grid`] calibration).
    pub calibrate: bool,
    /// Whole objects first at budgets below this percentage of the cells (0..=100; 0 =
    /// off): the best `whole_objects`% of the cells are candidates, and the best half
    /// of each of their blobs is taken while it fits ([`crate::Grid::select`]). Off by
    /// default: 5 gains every detector recall at 1% and 2% pooled, but loses up to 23
    /// points of R@2 on some sequences (`docs/decisions.md`, "Selecting cells").
    pub whole_objects: u32,
    /// Autoencoder with a predicted scale: fit, frame by frame, how steeply this
    /// footage's error grows with the predicted scale and divide by the scale raised to
    /// that power ([`crate::model::error_map::ScaleFit`]); off: divide by the scale.
    /// On by default, chosen on the selection sequences (`docs/decisions.md`, "The
    /// predicted scale").
    pub scale_fit: bool,
}

/// Which vector instructions the kernels use; every choice gives bit-identical
/// results.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Simd {
    /// The widest the CPU has.
    #[default]
    Auto,
    /// None: the portable code of every kernel.
    Off,
}

/// Whether the camera's motion is compensated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Motion {
    /// The library's default for the detector, chosen by measurement on the tuning
    /// sequences (`docs/decisions.md`, "Camera motion"): on for the autoencoder, off for
    /// the classical detectors.
    #[default]
    Auto,
    /// The history as captured (the paper).
    Off,
    /// Compensated.
    On,
}

impl Motion {
    /// Whether `detector` runs with the compensation.
    pub fn is_on_for(self, detector: DetectorKind) -> bool {
        match self {
            Motion::Auto => detector == DetectorKind::Autoencoder,
            Motion::Off => false,
            Motion::On => true,
        }
    }
}

/// Whether the error map is weighed by the frame's colour contrast.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColorContrast {
    /// The library's default, chosen by measurement (`docs/decisions.md`, "The colour
    /// stage"): on
    /// for the autoencoder. Off for the classical detectors: it gains them as much
    /// recall, but costs far more than 10% of their whole pipeline (about 0.4-1 ms on
    /// 1.2-2.2 ms at 1080p and 4K on one core).
    #[default]
    Auto,
    /// The error map as the detector measures it (the paper).
    Off,
    /// Weighed (GRAY8 frames have no colour: then off).
    On,
}

impl ColorContrast {
    /// Whether `detector` runs with the colour contrast.
    pub fn is_on_for(self, detector: DetectorKind) -> bool {
        match self {
            ColorContrast::Auto => detector == DetectorKind::Autoencoder,
            ColorContrast::On => true,
            ColorContrast::Off => false,
        }
    }
}

/// Whether the grid ranks cells against their neighbourhood when the water is unevenly
/// lit ([`crate::Grid::measure_light`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LocalContrast {
    /// The library's default: on (for every detector), chosen by measurement
    /// (`docs/decisions.md`, "Sun glitter").
    #[default]
    Auto,
    /// Every cell ranked by its own error (the paper).
    Off,
    /// On.
    On,
}

impl LocalContrast {
    /// Whether the grid measures the light and, where it is uneven, the contrast.
    pub fn is_on(self) -> bool {
        self != LocalContrast::Off
    }
}

/// Where the autoencoder's ONNX model comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelSource {
    /// A file.
    Path(std::path::PathBuf),
    /// The file's bytes (firmware without a file system).
    Bytes(Vec<u8>),
}

impl Config {
    /// The paper's defaults for a frame of the given size and format, frame differencing.
    pub fn new(width: u32, height: u32, format: PixelFormat) -> Self {
        Self {
            width,
            height,
            format,
            detector: DetectorKind::FrameDiff,
            downscale: 0,
            grid_cols: 48,
            grid_rows: 27,
            bandwidth: 0.05,
            max_rois: 0,
            max_regions: 0,
            attitude_extrapolation_us: DEFAULT_ATTITUDE_EXTRAPOLATION_US,
            merge: false,
            momentum: 2,
            motion: Motion::Auto,
            color_contrast: ColorContrast::Auto,
            local_contrast: LocalContrast::Auto,
            noise_passes: 3,
            history: 4,
            focal_length_px: 0.0,
            horizon_margin_px: 0.0,
            align_px: 0,
            gmm_history: 500,
            model: None,
            simd: Simd::Auto,
            threads: 1,
            calibrate: false,
            whole_objects: 0,
            scale_fit: true,
        }
    }

    /// The downscale factor in force: `downscale`, or for 0 the largest factor that keeps
    /// the analysis width at least [`AUTO_ANALYSIS_WIDTH`] (1 for frames narrower than that).
    pub fn downscale_factor(&self) -> u32 {
        if self.downscale != 0 {
            return self.downscale;
        }
        let by_width = (self.width / AUTO_ANALYSIS_WIDTH).max(1);
        // Keep at least one analysis pixel per grid cell.
        let mut factor = by_width.min(MAX_DOWNSCALE);
        while factor > 1
            && (self.width / factor < self.grid_cols.max(1)
                || self.height / factor < self.grid_rows.max(1))
        {
            factor -= 1;
        }
        factor
    }

    /// Checks every field and derives the sizes the pipeline needs.
    pub fn layout(&self) -> Result<Layout> {
        let in_range = |name: &str, value: u32, low: u32, high: u32| {
            if value < low || value > high {
                Err(error!(
                    InvalidArgument,
                    "{name} = {value} is outside [{low}, {high}]"
                ))
            } else {
                Ok(())
            }
        };
        in_range("width", self.width, 1, MAX_FRAME_SIDE)?;
        in_range("height", self.height, 1, MAX_FRAME_SIDE)?;
        if self.format.is_420() && (!self.width.is_multiple_of(2) || !self.height.is_multiple_of(2))
        {
            return Err(error!(
                InvalidArgument,
                "{:?} needs an even width and height, got {}x{}",
                self.format,
                self.width,
                self.height
            ));
        }
        in_range("downscale", self.downscale, 0, MAX_DOWNSCALE)?;
        in_range("grid_cols", self.grid_cols, 1, MAX_GRID_SIDE)?;
        in_range("grid_rows", self.grid_rows, 1, MAX_GRID_SIDE)?;
        in_range("momentum", self.momentum, 1, MAX_MOMENTUM)?;
        in_range("noise_passes", self.noise_passes, 0, MAX_NOISE_PASSES)?;
        in_range("history", self.history, 1, MAX_HISTORY)?;
        in_range("align_px", self.align_px, 0, MAX_ALIGN)?;
        in_range("gmm_history", self.gmm_history, 1, 1_000_000)?;
        in_range("threads", self.threads, 1, MAX_THREADS)?;
        in_range("whole_objects", self.whole_objects, 0, 100)?;
        in_range(
            "max_regions",
            self.max_regions,
            0,
            MAX_GRID_SIDE * MAX_GRID_SIDE,
        )?;
        in_range(
            "attitude_extrapolation_us",
            self.attitude_extrapolation_us,
            0,
            MAX_ATTITUDE_EXTRAPOLATION_US,
        )?;
        if !(self.bandwidth > 0.0 && self.bandwidth <= 1.0) {
            return Err(error!(
                InvalidArgument,
                "bandwidth = {} must be in (0, 1]", self.bandwidth
            ));
        }
        if !(self.focal_length_px.is_finite() && self.focal_length_px >= 0.0) {
            return Err(error!(
                InvalidArgument,
                "focal_length_px = {} must be finite and >= 0 (0 = unknown)", self.focal_length_px
            ));
        }
        if !(self.horizon_margin_px.is_finite()
            && self.horizon_margin_px.abs() <= MAX_FRAME_SIDE as f32)
        {
            return Err(error!(
                InvalidArgument,
                "horizon_margin_px = {} must be finite and within +-{}",
                self.horizon_margin_px,
                MAX_FRAME_SIDE
            ));
        }
        let downscale = self.downscale_factor();
        let analysis_width = self.width / downscale;
        let analysis_height = self.height / downscale;
        if analysis_width < self.grid_cols || analysis_height < self.grid_rows {
            return Err(error!(
                InvalidArgument,
                "analysis resolution {analysis_width}x{analysis_height} (downscale {downscale}) \
                 is smaller than the {}x{} grid",
                self.grid_cols,
                self.grid_rows
            ));
        }
        let cells = self.grid_cols * self.grid_rows;
        let selected = ((self.bandwidth as f64) * cells as f64).round().max(1.0) as u32;
        Ok(Layout {
            downscale,
            analysis_width: analysis_width as usize,
            analysis_height: analysis_height as usize,
            cells: cells as usize,
            selected_cells: selected.min(cells) as usize,
        })
    }
}

/// Sizes derived from a valid [`Config`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Integer factor from input to analysis pixels.
    pub downscale: u32,
    /// Analysis width: input width / downscale (remainder columns are not analysed).
    pub analysis_width: usize,
    /// Analysis height: input height / downscale.
    pub analysis_height: usize,
    /// Grid cells, columns x rows.
    pub cells: usize,
    /// Cells selected per frame: round(bandwidth * cells), at least 1.
    pub selected_cells: usize,
}

impl Layout {
    /// Analysis pixels per frame.
    pub fn analysis_pixels(&self) -> usize {
        self.analysis_width * self.analysis_height
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ErrorKind;

    #[test]
    fn paper_defaults_select_65_cells() {
        let layout = Config::new(1920, 1080, PixelFormat::Nv12).layout().unwrap();
        assert_eq!(layout.cells, 48 * 27);
        assert_eq!(layout.selected_cells, 65);
        assert_eq!(layout.downscale, 2);
        assert_eq!((layout.analysis_width, layout.analysis_height), (960, 540));
    }

    #[test]
    fn auto_motion_compensates_for_the_autoencoder_only() {
        assert!(Motion::Auto.is_on_for(DetectorKind::Autoencoder));
        for detector in DetectorKind::CLASSICAL {
            assert!(!Motion::Auto.is_on_for(detector), "{detector:?}");
            assert!(Motion::On.is_on_for(detector), "{detector:?}");
        }
        assert!(!Motion::Off.is_on_for(DetectorKind::Autoencoder));
        assert_eq!(Config::new(64, 64, PixelFormat::Gray8).motion, Motion::Auto);
    }

    #[test]
    fn auto_downscale_targets_960_columns() {
        let factor = |w, h| Config::new(w, h, PixelFormat::Gray8).downscale_factor();
        assert_eq!(factor(3840, 2160), 4);
        assert_eq!(factor(1920, 1080), 2);
        assert_eq!(factor(1230, 933), 1);
        assert_eq!(factor(640, 480), 1);
        let mut explicit = Config::new(3840, 2160, PixelFormat::Gray8);
        explicit.downscale = 1;
        assert_eq!(explicit.downscale_factor(), 1);
    }

    #[test]
    fn rejects_out_of_range_fields() {
        let base = Config::new(640, 480, PixelFormat::Nv12);
        let cases: [fn(&mut Config); 19] = [
            |c| c.width = 0,
            |c| c.height = MAX_FRAME_SIDE + 1,
            |c| c.width = 641,
            |c| c.bandwidth = 0.0,
            |c| c.bandwidth = f32::NAN,
            |c| c.bandwidth = 1.5,
            |c| c.momentum = 0,
            |c| c.grid_cols = 0,
            |c| c.grid_cols = 700,
            |c| c.focal_length_px = f32::INFINITY,
            |c| c.focal_length_px = -1.0,
            |c| c.horizon_margin_px = f32::NAN,
            |c| c.gmm_history = 0,
            |c| c.threads = 0,
            |c| c.threads = 9,
            |c| c.downscale = 17,
            |c| c.downscale = 16,
            |c| c.whole_objects = 101,
            |c| c.attitude_extrapolation_us = MAX_ATTITUDE_EXTRAPOLATION_US + 1,
        ];
        for (index, mutate) in cases.iter().enumerate() {
            let mut config = base.clone();
            mutate(&mut config);
            let err = config.layout().unwrap_err();
            assert_eq!(err.kind, ErrorKind::InvalidArgument, "case {index}: {err}");
        }
    }
}
