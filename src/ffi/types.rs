//! The C types and constants of the API, the one definition of each status code, and
//! the one mapping from the core's [`crate::ErrorKind`] to them. The header's documentation is
//! the doc comments here.

use core::cell::{Cell, UnsafeCell};
use core::ffi::{c_char, c_void};

use crate::error::{ErrorKind, MessageBuf};
use crate::pipeline::Pipeline;

/// Result of a call: `MROI_OK` (0) on success, a negative `MROI_ERROR_*` code otherwise.
pub type mroi_status = i32;

/// Success.
pub const MROI_OK: mroi_status = 0;
/// A required pointer argument was NULL.
pub const MROI_ERROR_NULL_POINTER: mroi_status = -1;
/// An argument or configuration value is outside its documented range.
pub const MROI_ERROR_INVALID_ARGUMENT: mroi_status = -2;
/// `struct_size` does not describe a structure this library understands.
pub const MROI_ERROR_STRUCT_SIZE: mroi_status = -3;
/// A pixel format or detector value this library does not know or support.
pub const MROI_ERROR_UNSUPPORTED: mroi_status = -4;
/// The frame's format or size differs from the configuration.
pub const MROI_ERROR_FRAME_MISMATCH: mroi_status = -5;
/// A stride is smaller than a row of its plane, or a plane is impossibly large.
pub const MROI_ERROR_BAD_STRIDE: mroi_status = -6;
/// The output array is too small; the needed count was written to `*count`.
pub const MROI_ERROR_CAPACITY: mroi_status = -7;
/// The last frame's horizon is unknown (no attitude, NaN in it, or no focal length).
pub const MROI_ERROR_NO_HORIZON: mroi_status = -8;
/// An earlier internal failure poisoned this context: destroy it and create a new one.
pub const MROI_ERROR_POISONED: mroi_status = -9;
/// An internal failure (a caught panic); the context is poisoned.
pub const MROI_ERROR_INTERNAL: mroi_status = -10;
/// Memory for the context could not be reserved.
pub const MROI_ERROR_OUT_OF_MEMORY: mroi_status = -11;
/// The model is missing, unreadable, outside the supported family of graphs, or does not
/// match the configuration (history, channels, analysis resolution).
pub const MROI_ERROR_MODEL: mroi_status = -12;
/// The GPU backend hook failed or broke its contract.
pub const MROI_ERROR_BACKEND: mroi_status = -13;

/// Pixel format of input frames (one of the `MROI_PIXEL_*` values).
pub type mroi_pixel_format = u32;
/// One 8-bit luma plane: `planes[0]`, `strides[0] >= width`.
pub const MROI_PIXEL_GRAY8: mroi_pixel_format = 0;
/// Packed 8-bit R, G, B: `planes[0]`, `strides[0] >= 3 * width`.
pub const MROI_PIXEL_RGB24: mroi_pixel_format = 1;
/// Packed 8-bit B, G, R: `planes[0]`, `strides[0] >= 3 * width`.
pub const MROI_PIXEL_BGR24: mroi_pixel_format = 2;
/// Luma `planes[0]` and interleaved U/V `planes[1]` (half height, `strides[1] >= width`).
pub const MROI_PIXEL_NV12: mroi_pixel_format = 3;
/// Luma `planes[0]`, U `planes[1]`, V `planes[2]` (half width and height each).
pub const MROI_PIXEL_I420: mroi_pixel_format = 4;

/// Detector that produces the error map (one of the `MROI_DETECTOR_*` values).
pub type mroi_detector = u32;
/// Frame differencing, `|F_t - F_{t-1}|`.
pub const MROI_DETECTOR_FRAME_DIFF: mroi_detector = 0;
/// Mean filter, `|F_t - mean of the previous history frames|`.
pub const MROI_DETECTOR_MEAN_FILTER: mroi_detector = 1;
/// Zivkovic's adaptive Gaussian mixture (MOG2, 3 Gaussians): distance to the background.
pub const MROI_DETECTOR_GMM: mroi_detector = 2;
/// Future-frame-prediction autoencoder, `|F_t - model(F_t-n .. F_t-1)|`, with the ONNX
/// model of `model_path` or `model_data`, or with neither the built-in default model
/// (`models/default-int8.onnx`, int8, run in integers; history 4; the f32 model it was
/// quantized from, `models/default.onnx`, through `model_path` or `model_data`). A model
/// of the executor's family is fitted at create to any analysis resolution (its weights
/// do not depend on the size); see `models/README.md` for the contract and the model
/// card.
pub const MROI_DETECTOR_AUTOENCODER: mroi_detector = 3;

/// Major version of the library (the soname is `libmaritime_roi.so.MAJOR`).
pub const MROI_VERSION_MAJOR: u32 = 0;
/// Minor version of the library.
pub const MROI_VERSION_MINOR: u32 = 2;
/// Patch version of the library.
pub const MROI_VERSION_PATCH: u32 = 0;
/// The version of the header as `0x00MMmmpp`; compare with `mroi_version()`.
pub const MROI_VERSION: u32 =
    (MROI_VERSION_MAJOR << 16) | (MROI_VERSION_MINOR << 8) | MROI_VERSION_PATCH;

/// Which vector instructions the kernels use (one of the `MROI_SIMD_*` values).
pub type mroi_simd = u32;
/// The widest the CPU has (detected at run time on x86-64).
pub const MROI_SIMD_AUTO: mroi_simd = 0;
/// None: every kernel runs its portable code (as on a CPU without the vector
/// instructions); the rectangles are identical to `MROI_SIMD_AUTO`'s, only slower. For
/// checking a port or ruling out a vector-unit fault.
pub const MROI_SIMD_OFF: mroi_simd = 1;

/// Camera-motion compensation (`mroi_config.motion`).
pub type mroi_motion = u32;
/// The library's default for the detector: on for the autoencoder, off for the
/// classical detectors (`docs/decisions.md`, "Camera motion").
pub const MROI_MOTION_AUTO: mroi_motion = 0;
/// Off: the history as captured (the paper).
pub const MROI_MOTION_OFF: mroi_motion = 1;
/// On: estimate each analysis frame's global translation against the one before and
/// move the detector's history and the momentum's maps with it, so that a panning
/// camera does not make the whole frame look changed. Costs about 2 ms per 960x540
/// analysis frame on one core (`BENCHMARKS.md`, "Per-stage times").
pub const MROI_MOTION_ON: mroi_motion = 2;

/// Colour contrast (`mroi_config.color_contrast`).
pub type mroi_color_contrast = u32;
/// The library's default for the detector: on for the autoencoder, off for the
/// classical detectors, whose pipeline it would slow by more than 10%
/// (`docs/decisions.md`, "The colour stage").
pub const MROI_COLOR_CONTRAST_AUTO: mroi_color_contrast = 0;
/// Off: the error map as the detector measures it (the paper).
pub const MROI_COLOR_CONTRAST_OFF: mroi_color_contrast = 1;
/// On: multiply the error map by 5 + how far each place's chroma stands out from its
/// neighbourhood's (water keeps one hue while waves and glint change its brightness).
/// Off for GRAY8 frames, which have no colour; costs about 0.4-1 ms per 1080p or 4K
/// frame on one core.
pub const MROI_COLOR_CONTRAST_ON: mroi_color_contrast = 2;

/// The grid's local contrast (`mroi_config.local_contrast`).
pub type mroi_local_contrast = u32;
/// The library's default: on, for every detector (`docs/decisions.md`, "Sun glitter").
pub const MROI_LOCAL_CONTRAST_AUTO: mroi_local_contrast = 0;
/// Off: every cell ranked by its own error (the paper).
pub const MROI_LOCAL_CONTRAST_OFF: mroi_local_contrast = 1;
/// On: in a frame whose water is unevenly lit (its brightest tenth of cells at least 3
/// times as bright as its darkest, as where the sun glitters; from then on, until it is
/// less than 1.4 times, as glitter spreading over the view evens the light out), rank
/// every cell by how far its error stands out from the 11 x 11 cells around it: the
/// distance from their median in units of their median absolute deviation. Evenly lit
/// frames are ranked as with `OFF`; about 0.1 ms per frame for the light, 0.1 ms more
/// in an uneven one.
pub const MROI_LOCAL_CONTRAST_ON: mroi_local_contrast = 2;

/// 32-bit words of reserved space at the end of `mroi_config`.
pub const MROI_CONFIG_RESERVED_WORDS: usize = 5;

/// Element type of a backend tensor (one of the `MROI_TENSOR_*` values).
pub type mroi_element_type = u32;
/// 32-bit IEEE floats.
pub const MROI_TENSOR_F32: mroi_element_type = 0;
/// 16-bit IEEE floats (binary16).
pub const MROI_TENSOR_F16: mroi_element_type = 1;

/// Shape and element type of a backend tensor: dense, NCHW, row-major.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct mroi_tensor_desc {
    /// `MROI_TENSOR_F32` or `MROI_TENSOR_F16`.
    pub element_type: mroi_element_type,
    /// Number of dimensions: 4.
    pub rank: u32,
    /// N, C, H, W. Input: `[1, n*C, H, W]` (oldest frame first); output: `[1, C, H, W]`,
    /// or `[1, 2C, H, W]` (the prediction, then its expected error) for a model with
    /// `mroi.output = prediction_scale`.
    pub shape: [u32; 4],
}

/// A GPU backend for the autoencoder (TensorRT on the Xavier): function pointers plus
/// `user_data`, all called on the thread that calls the library. The library owns both
/// tensors (reserved at `mroi_create`, values in [0, 1]) and never frees user memory.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct mroi_backend {
    /// `sizeof(mroi_backend)`.
    pub struct_size: u32,
    /// Element type of both tensors, `MROI_TENSOR_F32` or `MROI_TENSOR_F16`.
    pub element_type: mroi_element_type,
    /// Passed back to every call.
    pub user_data: *mut c_void,
    /// Called once in `mroi_create` with both tensor descriptions and the ONNX model's
    /// bytes (valid during the call); may allocate; returns `MROI_OK` or a negative
    /// status, which fails `mroi_create` with `MROI_ERROR_BACKEND`.
    pub init: Option<
        unsafe extern "C" fn(
            user_data: *mut c_void,
            input: *const mroi_tensor_desc,
            output: *const mroi_tensor_desc,
            model_data: *const u8,
            model_size: usize,
        ) -> mroi_status,
    >,
    /// Called per frame: read `input`, write the prediction to `output`; returns
    /// `MROI_OK` or a negative status, which `mroi_push_frame` returns as
    /// `MROI_ERROR_BACKEND` with the frame not taken (the context stays usable).
    pub infer: Option<
        unsafe extern "C" fn(
            user_data: *mut c_void,
            input: *const c_void,
            output: *mut c_void,
        ) -> mroi_status,
    >,
    /// Called once by `mroi_destroy` after a successful `init` (may be NULL).
    pub destroy: Option<unsafe extern "C" fn(user_data: *mut c_void)>,
}

/// Settings of a context. Fill it with `mroi_config_default`, then change fields.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct mroi_config {
    /// `sizeof(mroi_config)` as the caller compiled it. Default: `sizeof(mroi_config)`.
    pub struct_size: u32,
    /// Input frame width in pixels, 1..16384 (even for NV12/I420). Default: 1920.
    pub width: u32,
    /// Input frame height in pixels, 1..16384 (even for NV12/I420). Default: 1080.
    pub height: u32,
    /// Pixel format of every pushed frame, `MROI_PIXEL_*`. Default: `MROI_PIXEL_NV12`.
    pub format: mroi_pixel_format,
    /// Detector, `MROI_DETECTOR_*`. Default: `MROI_DETECTOR_FRAME_DIFF`.
    pub detector: mroi_detector,
    /// Integer factor from input to analysis resolution, 1..16; 0 = automatic: the largest
    /// factor that keeps the analysis width at least 960 (3840 -> 4, 1920 -> 2). Default: 0.
    pub downscale: u32,
    /// Grid columns m1, 1..1024, at most the analysis width. Default: 48.
    pub grid_cols: u32,
    /// Grid rows m2, 1..1024, at most the analysis height. Default: 27.
    pub grid_rows: u32,
    /// Share p of the frame's area to propose, in (0, 1]: round(p * m1 * m2) cells
    /// (at least 1) are selected. Default: 0.05 (65 cells of 48 x 27).
    pub bandwidth: f32,
    /// At most this many rectangles, best first; 0 = no limit. Default: 0.
    pub max_rois: u32,
    /// 1 = merge selected cells that touch (also at corners) into one rectangle, ranked by
    /// the mean score of its cells; 0 = one rectangle per cell. Default: 0.
    pub merge: u32,
    /// Frame momentum: error maps averaged, 1..16 (1 = off). Default: 2.
    pub momentum: u32,
    /// Passes of the local noise remover, 0..8 (0 = off). Default: 3.
    pub noise_passes: u32,
    /// Frames of history: the mean filter's k, 1..64. Default: 4.
    pub history: u32,
    /// Camera focal length in input pixels (principal point at the centre); 0 = unknown,
    /// which turns the horizon cutter off. Default: 0.
    pub focal_length_px: f32,
    /// Input rows cut below the computed horizon as a safety margin for attitude error
    /// (negative keeps rows above it). Default: 0.
    pub horizon_margin_px: f32,
    /// Grow rectangles outward to multiples of this block size (16, 32, 64 for
    /// H.264/HEVC/AV1), clamped to the frame; 0 or 1 = off, at most 512. Default: 0.
    pub align_px: u32,
    /// Gaussian mixture: frames of history (learning rate 1/history). Default: 500.
    pub gmm_history: u32,
    /// Autoencoder: path of the ONNX model (NUL-terminated); NULL = use `model_data`, or
    /// with both NULL the built-in default model. Read during `mroi_create`. Default: NULL.
    pub model_path: *const c_char,
    /// Autoencoder: the ONNX model's bytes, for firmware without a file system (copied
    /// during `mroi_create`; used when `model_path` is NULL). Default: NULL.
    pub model_data: *const u8,
    /// Size of `model_data` in bytes. Default: 0.
    pub model_size: usize,
    /// Autoencoder: a GPU backend that runs the model instead of the built-in CPU
    /// executor (copied during `mroi_create`); NULL = CPU. Default: NULL.
    pub backend: *const mroi_backend,
    /// Vector instructions, `MROI_SIMD_*`. Default: `MROI_SIMD_AUTO`.
    pub simd: mroi_simd,
    /// Threads of the pipeline, 0..8: 0 or 1 = only the caller's thread; N >= 2 = that
    /// thread and N - 1 helpers started by `mroi_create`, which share each frame's work
    /// (the ingest, the autoencoder's layers on the CPU, the motion search, the colour
    /// contrast, the momentum, the noise remover). The rectangles are the same for every
    /// N, and nothing is allocated per frame. Default: 1.
    pub threads: u32,
    /// 1 = scale each row of grid cells rougher than the frame's median row down to
    /// that median (waves near the camera are larger in pixels), so that a score means
    /// the same near and far; 0 = the cells' error as measured. Default: 0.
    pub calibrate: u32,
    /// Camera-motion compensation, `MROI_MOTION_*`. Default: `MROI_MOTION_AUTO`.
    pub motion: mroi_motion,
    /// Autoencoder with a predicted scale (the built-in model): 1 = fit per frame how
    /// steeply the error grows with the scale (slope of log error on log scale, clamped
    /// to 0.5..2) and divide by the scale to that power; 0 = divide by the scale.
    /// Ignored by the other detectors; `docs/decisions.md`, "The predicted scale". Default: 1.
    pub scale_fit: u32,
    /// Colour contrast, `MROI_COLOR_CONTRAST_*`. Default: `MROI_COLOR_CONTRAST_AUTO`.
    pub color_contrast: mroi_color_contrast,
    /// Whole objects first at budgets below P% of the cells, P = 0..100: the best P% of
    /// the cells form 8-connected blobs, and the budget takes the best half of each blob
    /// first, the rest best cell first, in that order. 0 = the best cells
    /// (`docs/decisions.md`, "Selecting cells"). Default: 0.
    pub whole_objects: u32,
    /// Local contrast of the grid's cells where the water is unevenly lit (sun
    /// glitter), `MROI_LOCAL_CONTRAST_*`. Default: `MROI_LOCAL_CONTRAST_AUTO`.
    pub local_contrast: mroi_local_contrast,
    /// For encoders that take only a few regions per frame (the Jetson's V4L2 encoder
    /// takes 8): cover the best cells with at most this many rectangles, their union
    /// holding no more grid cells than the bandwidth share selects (the budget stays an
    /// area, not a count of rectangles), each with the mean score of the best cells in
    /// it; `max_rois` and `align_px` apply after. 0 = off (`merge` and `max_rois` as
    /// documented). Default: 0.
    pub max_regions: u32,
    /// Attitude stream (`mroi_push_attitude`): how far past its first or last sample, in
    /// microseconds, a frame's attitude is extrapolated (from the rate of the two
    /// nearest samples, at most one sample interval ahead); a frame further away has no
    /// attitude (`MROI_ATTITUDE_STALE`). 0 = interpolate only; at most 10000000.
    /// Default: 100000.
    pub attitude_extrapolation_us: u32,
    /// Reserved for later versions; must be zero. Default: zeros.
    pub reserved: [u32; MROI_CONFIG_RESERVED_WORDS],
}

/// One input frame. The planes must stay valid for the duration of `mroi_push_frame`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct mroi_frame {
    /// Pixel format, `MROI_PIXEL_*`; must equal the configured format.
    pub format: mroi_pixel_format,
    /// Width in pixels; must equal the configured width.
    pub width: u32,
    /// Height in pixels; must equal the configured height.
    pub height: u32,
    /// Plane pointers; the planes a format does not use are ignored (may be NULL).
    pub planes: [*const u8; 3],
    /// Bytes from one row of each plane to the next; at least the row's bytes.
    pub strides: [u32; 3],
    /// Capture time in microseconds, in the clock of the attitude samples
    /// (`mroi_attitude_sample.pts_us`): a frame pushed without an attitude takes the
    /// stream's at this time.
    pub timestamp_us: i64,
}

/// Camera attitude passed with a frame, SI units; NaN = unknown (the frame then takes
/// the attitude stream's, if any). Pitch and roll are the camera's own Z-Y-X angles
/// against the horizon; a vehicle's and a gimbal's angles cannot simply be added (only
/// with roll near zero), and a camera looking straight down has no unique roll: for
/// telemetry from an aircraft push samples with `mroi_push_attitude` and the
/// `mroi_attitude_from_*` adapters instead. From SeaDronesSee metadata:
/// `pitch_rad = -gimbal_pitch(degrees) * pi / 180`, `altitude_m = height_above_takeoff(meter)`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct mroi_attitude {
    /// Height of the camera above the water in metres (negative is taken as 0).
    pub altitude_m: f32,
    /// Elevation of the optical axis in radians: 0 = level, negative = below the
    /// horizon, -pi/2 = straight down.
    pub pitch_rad: f32,
    /// Rotation about the optical axis in radians, positive = image right side down.
    pub roll_rad: f32,
    /// Heading in radians (not used by the horizon cutter; may be NaN).
    pub yaw_rad: f32,
}

/// One sample of the attitude stream (`mroi_push_attitude`): when, which way the
/// camera looks, how high it is. Fill it from what the aircraft sends with the
/// `mroi_attitude_from_*` adapters, or directly.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct mroi_attitude_sample {
    /// Time in the frames' clock (the clock of `mroi_frame.timestamp_us`), microseconds.
    pub pts_us: i64,
    /// The camera's orientation as a unit quaternion `{w, x, y, z}` (norm within 0.001
    /// of 1) that rotates the camera's axes into the local level frame. Camera axes: x
    /// along the optical axis, y to the image's right, z to its bottom (forward-right-
    /// down, as an aircraft's body); local level frame: north, east, down (NED). `{1, 0,
    /// 0, 0}` is a level camera looking north; pitch -90 degrees looks straight down.
    pub orientation: [f32; 4],
    /// Height of the camera above the water in metres (negative is taken as 0). Over
    /// the sea take a height above the water (a barometric or GNSS height above mean
    /// sea level, MISB tag 15), not MAVLink's `GLOBAL_POSITION_INT.relative_alt`, which
    /// is above the home point (a ship's deck).
    pub height_m: f32,
}

/// Where a frame's attitude came from (`mroi_frame_info.attitude_source`).
pub type mroi_attitude_source = u32;
/// No attitude: none passed with the frame and no samples in the stream (the horizon
/// cutter was off).
pub const MROI_ATTITUDE_NONE: mroi_attitude_source = 0;
/// The attitude passed with the frame to `mroi_push_frame`.
pub const MROI_ATTITUDE_FRAME: mroi_attitude_source = 1;
/// Interpolated from the stream's samples around the frame's time.
pub const MROI_ATTITUDE_INTERPOLATED: mroi_attitude_source = 2;
/// Extrapolated past the stream's first or last sample, within
/// `mroi_config.attitude_extrapolation_us`.
pub const MROI_ATTITUDE_EXTRAPOLATED: mroi_attitude_source = 3;
/// The stream has samples but none near enough to the frame's time (past the
/// extrapolation limit, or in a gap wider than `MROI_ATTITUDE_MAX_GAP_US`): no attitude,
/// the horizon cutter was off.
pub const MROI_ATTITUDE_STALE: mroi_attitude_source = 4;

/// Samples the attitude stream keeps: the newest 64; a frame older than all of them is
/// extrapolated from the oldest (or stale).
pub const MROI_ATTITUDE_STREAM_CAPACITY: u32 = 64;
/// Widest gap between two samples, microseconds, that a frame between them is
/// interpolated across (1 s).
pub const MROI_ATTITUDE_MAX_GAP_US: i64 = 1_000_000;
/// How far ahead of the newest sample or frame a sample may lie, microseconds (10 s):
/// later ones are refused as a clock error.
pub const MROI_ATTITUDE_MAX_LEAD_US: i64 = 10_000_000;

/// MAVLink `GIMBAL_DEVICE_FLAGS_YAW_LOCK` (16): yaw held against north; without
/// `MROI_GIMBAL_YAW_IN_VEHICLE_FRAME` it means the quaternion's yaw is in the earth frame.
pub const MROI_GIMBAL_YAW_LOCK: u32 = 16;
/// MAVLink `GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME` (32): the quaternion's yaw is
/// against the vehicle's heading.
pub const MROI_GIMBAL_YAW_IN_VEHICLE_FRAME: u32 = 32;
/// MAVLink `GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME` (64): the quaternion's yaw is against
/// north.
pub const MROI_GIMBAL_YAW_IN_EARTH_FRAME: u32 = 64;

/// What the last pushed frame was given (`mroi_get_frame_info`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct mroi_frame_info {
    /// `sizeof(mroi_frame_info)`, set by the caller.
    pub struct_size: u32,
    /// Where its attitude came from, `MROI_ATTITUDE_*`.
    pub attitude_source: mroi_attitude_source,
    /// The frame's `timestamp_us`.
    pub pts_us: i64,
    /// Microseconds from the frame to the nearest sample its attitude used (0 for
    /// `MROI_ATTITUDE_FRAME`; for `MROI_ATTITUDE_STALE` the nearest sample's distance;
    /// -1 for `MROI_ATTITUDE_NONE`).
    pub attitude_age_us: i64,
    /// 1 when the horizon cutter ran on the frame (an attitude and a focal length).
    pub horizon_known: u32,
    /// Rectangles the frame gave (what `mroi_get_rois` copies).
    pub roi_count: u32,
}

/// The values of one MISB ST 0601 packet that make an attitude (`mroi_attitude_from_klv`);
/// NaN where the packet lacks them.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct mroi_klv_values {
    /// Tag 2, microseconds since 1970-01-01 UTC; 0 when absent.
    pub precision_time_us: u64,
    /// Tag 5: platform heading, degrees clockwise from north, 0..360.
    pub platform_heading_deg: f64,
    /// Tag 6, or 90 where 6 is absent or out of range: platform pitch, degrees,
    /// positive nose up.
    pub platform_pitch_deg: f64,
    /// Tag 7, or 91 where 7 is absent or out of range: platform roll, degrees,
    /// positive right wing down.
    pub platform_roll_deg: f64,
    /// Tag 15: sensor true altitude, metres above mean sea level.
    pub sensor_true_altitude_m: f64,
    /// Tag 18: sensor azimuth relative to the platform's nose, degrees, 0..360.
    pub sensor_relative_azimuth_deg: f64,
    /// Tag 19: sensor elevation relative to the platform, degrees, -180..180.
    pub sensor_relative_elevation_deg: f64,
    /// Tag 20: sensor roll relative to the platform, degrees, 0..360.
    pub sensor_relative_roll_deg: f64,
}

/// A proposed region in input pixels, right/bottom exclusive: columns
/// `[x, x + width)`, rows `[y, y + height)`; always inside the frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct mroi_rect {
    /// Left column.
    pub x: i32,
    /// Top row.
    pub y: i32,
    /// Width in pixels (> 0).
    pub width: u32,
    /// Height in pixels (> 0).
    pub height: u32,
    /// How anomalous the region is, higher = more likely an object; rectangles come
    /// sorted by it. A typical error level of its cells in the detector's units (a share
    /// of full scale, 0..1, for frame differencing and the mean filter; standard
    /// deviations for the mixture); in an unevenly lit frame with the local contrast on,
    /// how far its error stands out from its neighbourhood's (in their median absolute
    /// deviations, at least 0). Merged rectangles get their cells' mean.
    pub score: f32,
}

/// A region-of-interest proposer (opaque). Create with `mroi_create`, free with
/// `mroi_destroy`.
pub struct mroi_context {
    pub(super) pipeline: Pipeline,
    pub(super) last_error: UnsafeCell<MessageBuf>,
    pub(super) poisoned: Cell<bool>,
}

/// The C status of an error of this kind.
pub(crate) fn status_of(kind: ErrorKind) -> mroi_status {
    match kind {
        ErrorKind::NullPointer => MROI_ERROR_NULL_POINTER,
        ErrorKind::InvalidArgument => MROI_ERROR_INVALID_ARGUMENT,
        ErrorKind::StructSize => MROI_ERROR_STRUCT_SIZE,
        ErrorKind::Unsupported => MROI_ERROR_UNSUPPORTED,
        ErrorKind::FrameMismatch => MROI_ERROR_FRAME_MISMATCH,
        ErrorKind::BadStride => MROI_ERROR_BAD_STRIDE,
        ErrorKind::Capacity => MROI_ERROR_CAPACITY,
        ErrorKind::NoHorizon => MROI_ERROR_NO_HORIZON,
        ErrorKind::Poisoned => MROI_ERROR_POISONED,
        ErrorKind::Internal => MROI_ERROR_INTERNAL,
        ErrorKind::OutOfMemory => MROI_ERROR_OUT_OF_MEMORY,
        ErrorKind::Model => MROI_ERROR_MODEL,
        ErrorKind::Backend => MROI_ERROR_BACKEND,
    }
}
