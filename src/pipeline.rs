//! The whole per-frame pipeline, owning every buffer it needs (reserved in
//! [`Pipeline::new`]): ingest -> camera-motion compensation -> detector -> colour
//! contrast -> momentum -> sky mask -> noise remover -> grid -> select -> merge / align.
//! This is the safe Rust API; the C API wraps it.

use crate::attitude::{AttitudeSample, AttitudeSource, AttitudeStream, CameraPose, FrameAttitude};
use crate::backend::Backend;
use crate::color::ColorContrastMap;
use crate::config::{Config, DetectorKind, Layout};
use crate::cpu::CpuLevel;
use crate::denoise::NoiseRemover;
use crate::detector::Detector;
use crate::error;
use crate::error::{try_alloc, Result};
use crate::grid::Grid;
use crate::horizon::{Attitude, Horizon, SeaMask, SkyHistory};
use crate::ingest::{FrameView, Ingest};
use crate::merge::{MergeOptions, Merger, Rect};
use crate::momentum::Momentum;
use crate::motion::MotionEstimator;
use crate::qp_map::{self, QpMapSpec};
use crate::threads::Pool;

/// How many times the selection's cells the region limit chooses its cells from.
const REGION_CANDIDATES: usize = 2;

/// One region-of-interest proposer: feed it frames, read rectangles.
pub struct Pipeline {
    config: Config,
    layout: Layout,
    ingest: Ingest,
    detector: Detector,
    /// The camera-motion estimator, when `config.motion` is on.
    motion: Option<MotionEstimator>,
    /// Where the estimator's plane starts in an analysis frame (luma; green for RGB).
    motion_plane: usize,
    /// The colour contrast, when `config.color_contrast` is on (and the frames have colour).
    color: Option<ColorContrastMap>,
    momentum: Momentum,
    /// The final error map of the last frame (analysis resolution).
    map: Vec<f32>,
    noise: NoiseRemover,
    mask: SeaMask,
    skies: SkyHistory,
    grid: Grid,
    merger: Merger,
    merge_options: MergeOptions,
    rois: Vec<Rect>,
    frames_pushed: u64,
    ready: bool,
    /// The attitude samples pushed with [`Pipeline::push_attitude`].
    stream: AttitudeStream,
    /// The last frame's time and attitude.
    last_frame: (i64, FrameAttitude),
    /// The vector level of every kernel (at [`CpuLevel::Avx2`] and above the per-frame
    /// stages run compiled for AVX2: same results, twice the lanes).
    cpu: CpuLevel,
    /// The helper threads of `config.threads`, which share the model's layers and the
    /// stages' rows.
    pool: Pool,
}

// A pipeline may move between threads (a context is used by one thread at a time, not
// always the same one): checked at compile time.
const _: () = {
    const fn assert_send<T: Send>() {}
    assert_send::<Pipeline>()
};

impl Pipeline {
    /// Validates the configuration and reserves every buffer; the autoencoder runs on
    /// the built-in CPU executor.
    pub fn new(config: &Config) -> Result<Self> {
        Self::with_backend(config, None)
    }

    /// As [`Pipeline::new`], with the autoencoder's model run by `backend` instead of
    /// the CPU executor (ignored by the other detectors). The backend's `init` is called
    /// here; it is dropped with the pipeline.
    pub fn with_backend(config: &Config, backend: Option<Box<dyn Backend + Send>>) -> Result<Self> {
        let layout = config.layout()?;
        let (w, h) = (layout.analysis_width, layout.analysis_height);
        let pixels = layout.analysis_pixels();
        let cpu = CpuLevel::for_config(config.simd);
        let backend = backend.filter(|_| config.detector == DetectorKind::Autoencoder);
        let model = match config.detector {
            DetectorKind::Autoencoder => {
                Some(crate::model::load(config, &layout, backend.is_some())?)
            }
            _ => None,
        };
        let channels = model.as_ref().map_or(1, |m| m.info.channels);
        let detector = Detector::new(config, &layout, cpu, model, backend)?;
        let skies = SkyHistory::new(w, detector.frames_compared())?;
        let mut grid = Grid::new(
            config.grid_cols as usize,
            config.grid_rows as usize,
            (w, h),
            (config.width, config.height),
            layout.downscale,
        )?;
        grid.calibrate = config.calibrate;
        grid.whole_objects = config.whole_objects;
        grid.local_contrast = config.local_contrast.is_on();
        let mut rois = Vec::new();
        rois.try_reserve_exact(layout.cells)
            .map_err(|_| error!(OutOfMemory, "cannot reserve {} rectangles", layout.cells))?;
        let motion = match config.motion.is_on_for(config.detector) {
            true => Some(MotionEstimator::new(w, h)?),
            false => None,
        };
        let color = match config.color_contrast.is_on_for(config.detector) {
            true => Some(ColorContrastMap::new(
                config.format,
                &layout,
                config.threads as usize,
            )?)
            .filter(|c| c.is_active()),
            false => None,
        };
        Ok(Self {
            ingest: Ingest::new(config, &layout, channels, config.threads as usize)?,
            color,
            detector,
            motion,
            motion_plane: if channels == 3 { pixels } else { 0 },
            momentum: Momentum::new(pixels, config.momentum as usize)?,
            map: try_alloc(pixels, "error map")?,
            noise: NoiseRemover::new(w, h, config.noise_passes)?,
            mask: SeaMask::new(w, h)?,
            skies,
            grid,
            merger: Merger::new(layout.cells)?,
            merge_options: MergeOptions {
                merge: config.merge,
                max_rois: config.max_rois as usize,
                max_regions: config.max_regions as usize,
                budget_cells: layout.selected_cells,
                align_px: config.align_px,
                frame_size: (config.width, config.height),
                downscale: layout.downscale,
            },
            rois,
            frames_pushed: 0,
            ready: false,
            stream: AttitudeStream::new(config.attitude_extrapolation_us),
            last_frame: (
                0,
                FrameAttitude {
                    pose: None,
                    source: AttitudeSource::None,
                    age_us: -1,
                },
            ),
            cpu,
            pool: Pool::new(config.threads as usize)?,
            config: config.clone(),
            layout,
        })
    }

    /// Processes one frame. A rejected frame (wrong size, format, strides, an infinite
    /// attitude value, or a failing backend hook) changes nothing. Its attitude is
    /// `attitude`, or where that is `None` or has NaN in it, the attitude stream's at
    /// the frame's `timestamp_us` ([`Pipeline::push_attitude`]); without either the
    /// horizon cutter is off for this frame.
    pub fn push_frame(&mut self, frame: &FrameView<'_>, attitude: Option<&Attitude>) -> Result<()> {
        self.check(frame, attitude)?;
        let frame_attitude = self.frame_attitude(frame, attitude);
        self.run_stages(frame, frame_attitude.pose.as_ref(), &mut NoTimer)?;
        self.taken(frame, frame_attitude);
        Ok(())
    }

    /// Adds a sample to the attitude stream (checked; a refused sample changes nothing).
    pub fn push_attitude(&mut self, sample: &AttitudeSample) -> Result<()> {
        self.stream.push(sample)
    }

    /// The last frame's time (`timestamp_us`) and attitude.
    pub fn last_frame(&self) -> (i64, &FrameAttitude) {
        (self.last_frame.0, &self.last_frame.1)
    }

    /// A frame's attitude: its own, else the stream's at its time.
    fn frame_attitude(&self, frame: &FrameView<'_>, attitude: Option<&Attitude>) -> FrameAttitude {
        match attitude.and_then(Attitude::pose) {
            Some(pose) => FrameAttitude {
                pose: Some(pose),
                source: AttitudeSource::Frame,
                age_us: 0,
            },
            None => self.stream.at(frame.timestamp_us),
        }
    }

    /// Records a frame the stages took.
    fn taken(&mut self, frame: &FrameView<'_>, attitude: FrameAttitude) {
        self.stream.note_frame(frame.timestamp_us);
        self.last_frame = (frame.timestamp_us, attitude);
    }

    /// Every check of a pushed frame; nothing is changed before they all pass.
    fn check(&self, frame: &FrameView<'_>, attitude: Option<&Attitude>) -> Result<()> {
        frame.check(&self.config)?;
        if let Some(a) = attitude {
            let fields = [a.altitude_m, a.pitch_rad, a.roll_rad, a.yaw_rad];
            if fields.iter().any(|v| v.is_infinite()) {
                return Err(error!(
                    InvalidArgument,
                    "attitude holds an infinite value (altitude {}, pitch {}, roll {}, yaw {}); \
                     use NaN for unknown",
                    a.altitude_m,
                    a.pitch_rad,
                    a.roll_rad,
                    a.yaw_rad
                ));
            }
        }
        Ok(())
    }

    /// [`Pipeline::push_frame`], also recording how long each stage took (for benchmarks).
    pub fn push_frame_timed(
        &mut self,
        frame: &FrameView<'_>,
        attitude: Option<&Attitude>,
        times: &mut StageTimes,
    ) -> Result<()> {
        self.check(frame, attitude)?;
        times.seconds = [0.0; Stage::ALL.len()];
        times.last = std::time::Instant::now();
        let frame_attitude = self.frame_attitude(frame, attitude);
        self.run_stages(frame, frame_attitude.pose.as_ref(), times)?;
        self.taken(frame, frame_attitude);
        Ok(())
    }

    /// Runs every stage, with the stages compiled for AVX2 where the CPU has it (and
    /// `simd` is not off): the same operations in the same order, so the same results.
    fn run_stages(
        &mut self,
        frame: &FrameView<'_>,
        pose: Option<&CameraPose>,
        timer: &mut impl StageTimer,
    ) -> Result<()> {
        #[cfg(x86_kernels)]
        if self.cpu >= CpuLevel::Avx2 {
            // SAFETY: the level is only this high when the CPU has AVX2.
            return unsafe { self.run_stages_avx2(frame, pose, timer) };
        }
        self.stages(frame, pose, timer)
    }

    #[cfg(x86_kernels)]
    #[target_feature(enable = "avx2")]
    unsafe fn run_stages_avx2(
        &mut self,
        frame: &FrameView<'_>,
        pose: Option<&CameraPose>,
        timer: &mut impl StageTimer,
    ) -> Result<()> {
        self.stages(frame, pose, timer)
    }

    /// Runs every stage. Only the detector can fail (a backend hook's error); it then
    /// restores its own history, and nothing else has changed yet. Inlined into both
    /// [`Pipeline::run_stages`] variants, as are the stages' hot loops.
    #[inline(always)]
    fn stages(
        &mut self,
        frame: &FrameView<'_>,
        pose: Option<&CameraPose>,
        timer: &mut impl StageTimer,
    ) -> Result<()> {
        self.ingest.run(
            frame,
            self.detector.next_frame_mut(),
            &mut self.pool,
            self.cpu,
        );
        timer.lap(Stage::Ingest);
        let (analysis_width, pixels) = (self.layout.analysis_width, self.layout.analysis_pixels());
        let plane = self.motion_plane..self.motion_plane + pixels;
        let mut shift = (0, 0);
        if let Some(motion) = &mut self.motion {
            let frame = &self.detector.next_frame_mut()[plane.clone()];
            shift = motion.estimate_on(frame, &mut self.pool, self.cpu);
            self.detector.compensate(shift, analysis_width);
        }
        timer.lap(Stage::Motion);
        let error_map = self.momentum.next_map_mut();
        let ready = self.detector.process(error_map, &mut self.pool)?;
        if let Some(motion) = &mut self.motion {
            motion.commit(&self.detector.newest_frame()[plane]);
        }
        timer.lap(Stage::Detector);
        self.frames_pushed += 1;
        self.ready = ready;
        self.rois.clear();
        let (width, height) = (self.config.width as f64, self.config.height as f64);
        let horizon = pose
            .and_then(|p| Horizon::from_pose(p, self.config.focal_length_px as f64, width, height));
        self.mask.update(
            horizon.as_ref(),
            width,
            height,
            self.layout.downscale as usize,
            self.config.horizon_margin_px as f64,
        );
        self.skies.push(&self.mask, self.layout.analysis_height);
        timer.lap(Stage::Horizon);
        if !self.ready {
            return Ok(());
        }
        if let Some(color) = &mut self.color {
            color.apply(
                frame,
                self.momentum.next_map_mut(),
                &mut self.pool,
                self.cpu,
            );
        }
        timer.lap(Stage::Color);
        if let Some(motion) = &self.motion {
            let frames = self.detector.frames_compared();
            motion.discount_unseen(self.momentum.next_map_mut(), frames);
        }
        self.skies.apply_union(self.momentum.next_map_mut());
        self.momentum.shift_history(shift, analysis_width);
        self.momentum
            .push_and_average(&mut self.map, &mut self.pool, self.cpu);
        self.mask.apply(&mut self.map, analysis_width);
        timer.lap(Stage::Momentum);
        let floor = self.detector.error_floor();
        self.noise.run(&self.map, floor, &mut self.pool, self.cpu);
        self.mask
            .fill_sky(self.noise.log_map_mut(), analysis_width, f32::NEG_INFINITY);
        timer.lap(Stage::NoiseRemover);
        self.grid.compute_eligibility(&self.mask);
        if self.grid.local_contrast {
            let plane = self.motion_plane..self.motion_plane + pixels;
            self.grid
                .measure_light(&self.detector.newest_frame()[plane], analysis_width);
        }
        self.grid.compute_scores(
            self.noise.log_map(),
            analysis_width,
            self.noise.degree(),
            floor,
        );
        // The region limit spends the same area on the best of twice as many candidates
        // (cells next to its boxes cost less than isolated ones).
        let candidates = match self.merge_options.max_regions {
            0 => self.layout.selected_cells,
            _ => (REGION_CANDIDATES * self.layout.selected_cells).min(self.layout.cells),
        };
        self.grid.select(candidates);
        timer.lap(Stage::Grid);
        self.merger.run(
            &self.grid,
            self.grid.selected(),
            &self.mask,
            &self.merge_options,
            &mut self.rois,
        );
        timer.lap(Stage::Merge);
        Ok(())
    }

    /// Rectangles of the last frame, best first, in input pixels (empty while the
    /// detector fills its history).
    pub fn rois(&self) -> &[Rect] {
        &self.rois
    }

    /// The last frame's rectangles as a map of QP offsets, one per block of the encoder's
    /// grid ([`qp_map::write`]: blocks a rectangle overlaps get its offset, others 0;
    /// all 0 while the detector fills its history). A spec that does not fit the frame or
    /// `map` is rejected before anything is written. Never allocates.
    pub fn qp_map(&self, spec: &QpMapSpec, map: &mut [i8]) -> Result<()> {
        spec.check((self.config.width, self.config.height), map.len())?;
        qp_map::write(&self.rois, spec, map);
        Ok(())
    }

    /// The last frame's rectangles as a segment map ([`qp_map::write_segments`]); the
    /// number of segments used. Checked before anything is written; never allocates.
    pub fn segment_map(
        &self,
        spec: &QpMapSpec,
        max_segments: u32,
        map: &mut [u8],
        seg_qp: &mut [i8],
    ) -> Result<usize> {
        spec.check((self.config.width, self.config.height), map.len())?;
        if !(1..=qp_map::MAX_SEGMENTS).contains(&max_segments) {
            return Err(error!(
                InvalidArgument,
                "max_segments = {max_segments} must be 1..={}",
                qp_map::MAX_SEGMENTS
            ));
        }
        if seg_qp.len() < max_segments as usize {
            return Err(error!(
                InvalidArgument,
                "seg_qp holds {} offsets, max_segments = {max_segments}",
                seg_qp.len()
            ));
        }
        Ok(qp_map::write_segments(
            &self.rois,
            spec,
            max_segments,
            map,
            seg_qp,
        ))
    }

    /// The last frame's horizon, input rows at x = 0 and x = width, if it was known.
    pub fn horizon_line(&self) -> Option<(f32, f32)> {
        let (left, right) = self.mask.line;
        (self.mask.active && left.is_finite() && right.is_finite()).then_some((left, right))
    }

    /// Whether the last frame produced an error map (the detector's history is full).
    pub fn is_ready(&self) -> bool {
        self.ready
    }

    /// The last frame's error map after momentum and the sky mask, before the noise
    /// remover (the detector's units), analysis resolution, row-major.
    pub fn error_map(&self) -> &[f32] {
        &self.map
    }

    /// The last frame's noise-removed error as `log2` of the products (`-inf` in the
    /// sky), analysis resolution, row-major: what the grid scores.
    pub fn noise_removed_log2(&self) -> &[f32] {
        self.noise.log_map()
    }

    /// The last frame's mean error per grid cell, row-major.
    pub fn cell_scores(&self) -> &[f32] {
        &self.grid.scores
    }

    /// Whether [`Pipeline::error_map`] is in intensity (`1.0` = 255 grey levels: frame
    /// differencing, mean filter, autoencoder) rather than in standard deviations (the
    /// mixture; an autoencoder that predicts its scale: units of that scale).
    pub fn error_is_intensity(&self) -> bool {
        self.detector.error_is_intensity()
    }

    /// The newest analysis frame: luma, or for an RGB model its red, green and blue
    /// planes one after the other.
    pub fn analysis_frame(&self) -> &[u8] {
        self.detector.newest_frame()
    }

    /// Frames accepted so far.
    pub fn frames_pushed(&self) -> u64 {
        self.frames_pushed
    }

    /// The configuration in force.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Sizes derived from the configuration.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The vector level its kernels run at.
    pub fn cpu_level(&self) -> CpuLevel {
        self.cpu
    }
}

/// A stage of the per-frame pipeline, for [`StageTimes`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Horizon line and sky masks.
    Horizon,
    /// Frame ingest and downscale.
    Ingest,
    /// Camera-motion estimate and the shift of the detector's history.
    Motion,
    /// The detector's error map.
    Detector,
    /// The colour contrast's weights of the error map.
    Color,
    /// Frame momentum and sky masking.
    Momentum,
    /// Local noise remover.
    NoiseRemover,
    /// Grid scores and selection.
    Grid,
    /// Merge, horizon cut and align.
    Merge,
}

impl Stage {
    /// Every stage, in the order the tables list them (the horizon first, though it
    /// runs after the detector: see [`Pipeline::push_frame_timed`]).
    pub const ALL: [Stage; 9] = [
        Stage::Horizon,
        Stage::Ingest,
        Stage::Motion,
        Stage::Detector,
        Stage::Color,
        Stage::Momentum,
        Stage::NoiseRemover,
        Stage::Grid,
        Stage::Merge,
    ];

    /// A short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Horizon => "horizon",
            Stage::Ingest => "ingest",
            Stage::Motion => "motion",
            Stage::Detector => "detector",
            Stage::Color => "color",
            Stage::Momentum => "momentum",
            Stage::NoiseRemover => "noise remover",
            Stage::Grid => "grid + select",
            Stage::Merge => "merge + align",
        }
    }
}

/// Seconds spent in each stage by the last [`Pipeline::push_frame_timed`].
#[derive(Clone, Copy, Debug)]
pub struct StageTimes {
    /// Seconds per stage, indexed like [`Stage::ALL`].
    pub seconds: [f64; Stage::ALL.len()],
    last: std::time::Instant,
}

impl Default for StageTimes {
    fn default() -> Self {
        Self {
            seconds: [0.0; Stage::ALL.len()],
            last: std::time::Instant::now(),
        }
    }
}

impl StageTimes {
    /// Seconds spent in `stage`.
    pub fn get(&self, stage: Stage) -> f64 {
        self.seconds[stage as usize]
    }
}

trait StageTimer {
    fn lap(&mut self, stage: Stage);
}

struct NoTimer;

impl StageTimer for NoTimer {
    #[inline(always)]
    fn lap(&mut self, _stage: Stage) {}
}

impl StageTimer for StageTimes {
    fn lap(&mut self, stage: Stage) {
        let now = std::time::Instant::now();
        self.seconds[stage as usize] = now.duration_since(self.last).as_secs_f64();
        self.last = now;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ColorContrast, PixelFormat};

    const W: usize = 256;
    const H: usize = 144;

    /// A 256x144 NV12 frame: flat water of one hue, and two 16x16 squares whose luma
    /// blinks alike (frame differencing sees the same in both), the left one of the
    /// water's chroma, the right one red.
    fn frame(t: u32) -> Vec<u8> {
        let square = |x: usize, y: usize| (64..80).contains(&y) && [64, 176].contains(&(x & !15));
        let mut data: Vec<u8> = (0..W * H)
            .map(|i| match square(i % W, i / W) {
                true => [100, 200][t as usize % 2],
                false => 120,
            })
            .collect();
        for cy in 0..H / 2 {
            for cx in 0..W / 2 {
                let red = (88..96).contains(&cx) && (32..40).contains(&cy);
                data.extend(if red { [90, 200] } else { [110, 140] });
            }
        }
        data
    }

    /// The cell scores of the two squares' cells after a few frames.
    fn square_scores(detector: DetectorKind, color: ColorContrast) -> (f32, f32) {
        let mut config = Config::new(W as u32, H as u32, PixelFormat::Nv12);
        config.detector = detector;
        config.color_contrast = color;
        (config.grid_cols, config.grid_rows) = (16, 9);
        let mut pipeline = Pipeline::new(&config).unwrap();
        for t in 0..6 {
            let data = frame(t);
            let view = FrameView::packed(PixelFormat::Nv12, W as u32, H as u32, &data).unwrap();
            pipeline.push_frame(&view, None).unwrap();
        }
        let scores = pipeline.cell_scores();
        (scores[4 * 16 + 4], scores[4 * 16 + 11])
    }

    /// Helper threads share the stages' rows and the model's layers: every map and
    /// rectangle is the same bit for bit whatever their number, for every detector,
    /// with the camera panning (the motion search) and colour (the colour contrast).
    #[test]
    fn every_thread_count_gives_the_same_maps_and_rectangles() {
        let run = |detector: DetectorKind, threads: u32| {
            let mut config = Config::new(W as u32, H as u32, PixelFormat::Nv12);
            config.detector = detector;
            config.threads = threads;
            config.color_contrast = ColorContrast::On;
            let mut pipeline = Pipeline::new(&config).unwrap();
            let mut seen = Vec::new();
            for t in 0..8u32 {
                let mut data = frame(t);
                // A pan of 3 pixels a frame, the luma's texture moving with it.
                for (i, v) in data[..W * H].iter_mut().enumerate() {
                    let (x, y) = (i % W + 3 * t as usize, i / W);
                    *v = v.wrapping_add(((x * 7 + y * 13) % 23) as u8);
                }
                let view = FrameView::packed(PixelFormat::Nv12, W as u32, H as u32, &data).unwrap();
                pipeline.push_frame(&view, None).unwrap();
                let bits = |m: &[f32]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                seen.push((
                    bits(pipeline.error_map()),
                    bits(pipeline.cell_scores()),
                    pipeline.rois().to_vec(),
                ));
            }
            seen
        };
        for detector in [
            DetectorKind::FrameDiff,
            DetectorKind::MeanFilter,
            DetectorKind::Gmm,
            DetectorKind::Autoencoder,
        ] {
            let alone = run(detector, 1);
            assert!(alone.last().is_some_and(|(_, _, rois)| !rois.is_empty()));
            for threads in [2, 3] {
                assert!(
                    alone == run(detector, threads),
                    "{detector:?}, {threads} threads"
                );
            }
        }
    }

    #[test]
    fn the_colour_contrast_ranks_an_error_of_another_hue_first_and_is_a_switch() {
        for detector in [DetectorKind::FrameDiff, DetectorKind::MeanFilter] {
            let (water_hue, red) = square_scores(detector, ColorContrast::On);
            assert!(red > water_hue, "{detector:?}: {red} against {water_hue}");
            let (water_hue, red) = square_scores(detector, ColorContrast::Off);
            assert_eq!(red, water_hue, "{detector:?} without it: the same error");
            // The classical detectors' default leaves their map as measured.
            assert_eq!(
                square_scores(detector, ColorContrast::Auto),
                (water_hue, red)
            );
        }
        assert!(ColorContrast::Auto.is_on_for(DetectorKind::Autoencoder));
    }
}
