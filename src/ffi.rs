//! The C API. Every entry point checks its pointers, sizes and enum values, catches
//! panics (a panic poisons the context; the firmware never aborts), and writes its
//! outputs only on success. `include/maritime_roi.h` is generated from this file by
//! cbindgen: the doc comments here are the header's documentation.
//!
//! Conventions: a context is used by one thread at a time; contexts are independent;
//! nothing is allocated after `mroi_create` returns.

#![allow(non_camel_case_types)]

use core::cell::{Cell, UnsafeCell};
use core::ffi::{c_char, c_void};
use core::panic::AssertUnwindSafe;
use std::panic::catch_unwind;

use crate::config::{Config, DetectorKind, ModelSource, PixelFormat, Simd};
use crate::horizon::Attitude;
use crate::ingest::{plane_span, FrameView};
use crate::pipeline::Pipeline;
use crate::status::{Error, MessageBuf};
use crate::{error, Rect};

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
/// (`models/default.onnx`, fitted at create to any analysis resolution; history 4). See
/// `models/README.md` for the contract and the model card.
pub const MROI_DETECTOR_AUTOENCODER: mroi_detector = 3;

/// Major version of the library (the soname is `libmaritime_roi.so.MAJOR`).
pub const MROI_VERSION_MAJOR: u32 = 0;
/// Minor version of the library.
pub const MROI_VERSION_MINOR: u32 = 1;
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

/// 32-bit words of reserved space at the end of `mroi_config`.
pub const MROI_CONFIG_RESERVED_WORDS: usize = 6;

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
    /// Threads of the autoencoder's CPU executor, 0..8: 0 or 1 = only the thread that
    /// calls `mroi_push_frame`; N >= 2 = that thread and N - 1 helper threads started by
    /// `mroi_create`, which compute a share of every layer and sleep on a condition
    /// variable in between (nothing is allocated per frame; the rectangles are the same
    /// for every N). Default: 1.
    pub threads: u32,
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
    /// Capture time in microseconds (informational).
    pub timestamp_us: i64,
}

/// Camera attitude, SI units; NaN = unknown (the horizon cutter is then off for the
/// frame). From MAVLink: `ATTITUDE.pitch` plus the gimbal's pitch gives `pitch_rad`,
/// `ATTITUDE.roll` (plus gimbal roll) gives `roll_rad`, `GLOBAL_POSITION_INT.relative_alt
/// / 1000.0` gives `altitude_m` over water at take-off level. From SeaDronesSee:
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
    /// sorted by it. A typical error level of its cells in the detector's units (for
    /// frame differencing and the mean filter a share of full scale, 0..1; for the
    /// mixture, standard deviations): the `5^noise_passes`-th root of the cells' mean
    /// noise-removed error. Merged rectangles get the mean of their cells.
    pub score: f32,
}

/// A region-of-interest proposer (opaque). Create with `mroi_create`, free with
/// `mroi_destroy`.
pub struct mroi_context {
    pipeline: Pipeline,
    last_error: UnsafeCell<MessageBuf>,
    poisoned: Cell<bool>,
}

impl mroi_context {
    fn fail(&self, err: &Error) -> mroi_status {
        // SAFETY: a context is used by one thread at a time (documented contract), and
        // no reference to the buffer outlives this call.
        unsafe { *self.last_error.get() = err.message };
        err.status
    }

    fn fail_msg(&self, status: mroi_status, args: core::fmt::Arguments<'_>) -> mroi_status {
        self.fail(&Error::new(status, args))
    }
}

thread_local! {
    /// Message of the last failed `mroi_create` on this thread.
    static CREATE_ERROR: UnsafeCell<MessageBuf> = const { UnsafeCell::new(MessageBuf::new()) };
}

fn set_create_error(err: &Error) -> mroi_status {
    CREATE_ERROR.with(|cell| {
        // SAFETY: thread-local, and no reference to it is held across this write.
        unsafe { *cell.get() = err.message }
    });
    err.status
}

/// Runs `body`, turning a panic into `MROI_ERROR_INTERNAL` and poisoning `ctx` (NULL for
/// calls without a context). `ctx` is only dereferenced after `body` has unwound.
fn guarded(ctx: *const mroi_context, body: impl FnOnce() -> mroi_status) -> mroi_status {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(status) => status,
        Err(_) => {
            // SAFETY: the caller's context pointer is valid, and body's borrows are gone.
            if let Some(ctx) = unsafe { ctx.as_ref() } {
                ctx.poisoned.set(true);
                ctx.fail_msg(
                    MROI_ERROR_INTERNAL,
                    format_args!("internal failure (panic); the context is poisoned"),
                )
            } else {
                set_create_error(&error!(MROI_ERROR_INTERNAL, "internal failure (panic)"))
            }
        }
    }
}

impl mroi_config {
    /// The documented defaults.
    fn defaults() -> Self {
        let rust = Config::new(1920, 1080, PixelFormat::Nv12);
        mroi_config {
            struct_size: core::mem::size_of::<mroi_config>() as u32,
            width: rust.width,
            height: rust.height,
            format: MROI_PIXEL_NV12,
            detector: MROI_DETECTOR_FRAME_DIFF,
            downscale: rust.downscale,
            grid_cols: rust.grid_cols,
            grid_rows: rust.grid_rows,
            bandwidth: rust.bandwidth,
            max_rois: rust.max_rois,
            merge: rust.merge as u32,
            momentum: rust.momentum,
            noise_passes: rust.noise_passes,
            history: rust.history,
            focal_length_px: rust.focal_length_px,
            horizon_margin_px: rust.horizon_margin_px,
            align_px: rust.align_px,
            gmm_history: rust.gmm_history,
            model_path: core::ptr::null(),
            model_data: core::ptr::null(),
            model_size: 0,
            backend: core::ptr::null(),
            simd: MROI_SIMD_AUTO,
            threads: rust.threads,
            reserved: [0; MROI_CONFIG_RESERVED_WORDS],
        }
    }

    /// The Rust configuration, with the C-level checks (enums, flags, reserved words).
    fn to_config(self) -> Result<Config, Error> {
        let format = pixel_format(self.format)?;
        let detector = match self.detector {
            MROI_DETECTOR_FRAME_DIFF => DetectorKind::FrameDiff,
            MROI_DETECTOR_MEAN_FILTER => DetectorKind::MeanFilter,
            MROI_DETECTOR_GMM => DetectorKind::Gmm,
            MROI_DETECTOR_AUTOENCODER => DetectorKind::Autoencoder,
            other => return Err(error!(MROI_ERROR_UNSUPPORTED, "unknown detector {other}")),
        };
        if self.merge > 1 {
            return Err(error!(
                MROI_ERROR_INVALID_ARGUMENT,
                "merge = {} must be 0 or 1", self.merge
            ));
        }
        let simd = match self.simd {
            MROI_SIMD_AUTO => Simd::Auto,
            MROI_SIMD_OFF => Simd::Off,
            other => {
                return Err(error!(
                    MROI_ERROR_INVALID_ARGUMENT,
                    "simd = {other} must be MROI_SIMD_AUTO (0) or MROI_SIMD_OFF (1)"
                ))
            }
        };
        if self.reserved.iter().any(|&word| word != 0) {
            return Err(error!(
                MROI_ERROR_INVALID_ARGUMENT,
                "reserved fields of mroi_config must be zero"
            ));
        }
        let mut config = Config::new(self.width, self.height, format);
        config.detector = detector;
        config.downscale = self.downscale;
        config.grid_cols = self.grid_cols;
        config.grid_rows = self.grid_rows;
        config.bandwidth = self.bandwidth;
        config.max_rois = self.max_rois;
        config.merge = self.merge == 1;
        config.momentum = self.momentum;
        config.noise_passes = self.noise_passes;
        config.history = self.history;
        config.focal_length_px = self.focal_length_px;
        config.horizon_margin_px = self.horizon_margin_px;
        config.align_px = self.align_px;
        config.gmm_history = self.gmm_history;
        config.simd = simd;
        config.threads = self.threads.max(1);
        if detector == DetectorKind::Autoencoder {
            config.model = unsafe { self.model_source() }?;
            config.backend = unsafe { self.backend_hook() }?;
        }
        config.layout()?;
        Ok(config)
    }
}

impl mroi_config {
    /// The backend hook, checked.
    ///
    /// # Safety
    /// `backend` is NULL or points to a readable `mroi_backend`.
    unsafe fn backend_hook(&self) -> Result<Option<crate::backend::Hook>, Error> {
        let Some(backend) = (unsafe { self.backend.as_ref() }) else {
            return Ok(None);
        };
        if (backend.struct_size as usize) < core::mem::size_of::<mroi_backend>() {
            return Err(error!(
                MROI_ERROR_STRUCT_SIZE,
                "mroi_backend.struct_size = {} is smaller than {}",
                backend.struct_size,
                core::mem::size_of::<mroi_backend>()
            ));
        }
        let element_type = match backend.element_type {
            MROI_TENSOR_F32 => crate::backend::ElementType::F32,
            MROI_TENSOR_F16 => crate::backend::ElementType::F16,
            other => {
                return Err(error!(
                    MROI_ERROR_UNSUPPORTED,
                    "unknown backend element type {other}"
                ))
            }
        };
        let (Some(init), Some(infer)) = (backend.init, backend.infer) else {
            return Err(error!(
                MROI_ERROR_NULL_POINTER,
                "mroi_backend.init and .infer must be set"
            ));
        };
        Ok(Some(crate::backend::Hook {
            element_type,
            user_data: backend.user_data,
            init,
            infer,
            destroy: backend.destroy,
        }))
    }

    /// The model named by `model_path` or `model_data` (`None`: the built-in default).
    ///
    /// # Safety
    /// `model_path` is NULL or NUL-terminated; `model_data` is NULL or `model_size` bytes.
    unsafe fn model_source(&self) -> Result<Option<ModelSource>, Error> {
        if !self.model_path.is_null() {
            let path = unsafe { core::ffi::CStr::from_ptr(self.model_path) };
            #[cfg(unix)]
            let path = std::path::PathBuf::from(
                <std::ffi::OsStr as std::os::unix::ffi::OsStrExt>::from_bytes(path.to_bytes()),
            );
            #[cfg(not(unix))]
            let path = std::path::PathBuf::from(path.to_string_lossy().into_owned());
            return Ok(Some(ModelSource::Path(path)));
        }
        if !self.model_data.is_null() {
            if self.model_size == 0 || self.model_size > 1 << 30 {
                return Err(error!(
                    MROI_ERROR_INVALID_ARGUMENT,
                    "model_size = {} must be in 1..2^30", self.model_size
                ));
            }
            let bytes = unsafe { core::slice::from_raw_parts(self.model_data, self.model_size) };
            return Ok(Some(ModelSource::Bytes(bytes.to_vec())));
        }
        if self.model_size != 0 {
            return Err(error!(
                MROI_ERROR_NULL_POINTER,
                "model_size is {} but model_data is NULL", self.model_size
            ));
        }
        Ok(None)
    }
}

fn pixel_format(value: mroi_pixel_format) -> Result<PixelFormat, Error> {
    Ok(match value {
        MROI_PIXEL_GRAY8 => PixelFormat::Gray8,
        MROI_PIXEL_RGB24 => PixelFormat::Rgb24,
        MROI_PIXEL_BGR24 => PixelFormat::Bgr24,
        MROI_PIXEL_NV12 => PixelFormat::Nv12,
        MROI_PIXEL_I420 => PixelFormat::I420,
        other => {
            return Err(error!(
                MROI_ERROR_UNSUPPORTED,
                "unknown pixel format {other}"
            ))
        }
    })
}

/// Largest `struct_size` accepted from a newer header (its extra bytes must be zero).
const MAX_STRUCT_SIZE: u32 = 4096;

/// Reads a caller's `mroi_config`, accepting a larger one from a newer header when the
/// fields this version does not know are zero.
///
/// # Safety
/// `cfg` must point to at least `struct_size` readable bytes.
unsafe fn read_config(cfg: *const mroi_config) -> Result<mroi_config, Error> {
    let ours = core::mem::size_of::<mroi_config>() as u32;
    // The first field is read alone: the struct may be shorter than ours.
    let size = unsafe { core::ptr::read_unaligned(cfg.cast::<u32>()) };
    if size < ours {
        return Err(error!(
            MROI_ERROR_STRUCT_SIZE,
            "mroi_config.struct_size = {size} is smaller than this library's {ours}; \
             fill the struct with mroi_config_default"
        ));
    }
    if size > MAX_STRUCT_SIZE {
        return Err(error!(
            MROI_ERROR_STRUCT_SIZE,
            "mroi_config.struct_size = {size} is implausibly large"
        ));
    }
    if size > ours {
        let tail = unsafe {
            core::slice::from_raw_parts(cfg.cast::<u8>().add(ours as usize), (size - ours) as usize)
        };
        if tail.iter().any(|&b| b != 0) {
            return Err(error!(
                MROI_ERROR_STRUCT_SIZE,
                "mroi_config is {size} bytes with non-zero fields this library ({ours} bytes) does not know"
            ));
        }
    }
    Ok(unsafe { core::ptr::read_unaligned(cfg) })
}

/// Builds a checked frame view over the caller's planes.
///
/// # Safety
/// Each used plane pointer must point to `strides[i] * (rows - 1) + row_bytes` readable bytes.
unsafe fn frame_view<'a>(frame: &mroi_frame, config: &Config) -> Result<FrameView<'a>, Error> {
    let format = pixel_format(frame.format)?;
    if format != config.format || frame.width != config.width || frame.height != config.height {
        return Err(error!(
            MROI_ERROR_FRAME_MISMATCH,
            "frame is {}x{} format {}, the context was created for {}x{} format {:?}",
            frame.width,
            frame.height,
            frame.format,
            config.width,
            config.height,
            config.format
        ));
    }
    let mut view = FrameView {
        format,
        width: frame.width,
        height: frame.height,
        planes: [&[]; 3],
        strides: [0; 3],
        timestamp_us: frame.timestamp_us,
    };
    for plane in 0..format.plane_count() {
        let pointer = frame.planes[plane];
        if pointer.is_null() {
            return Err(error!(
                MROI_ERROR_NULL_POINTER,
                "frame.planes[{plane}] is NULL"
            ));
        }
        let stride = frame.strides[plane] as usize;
        let row_bytes = format.row_bytes(plane, frame.width as usize);
        if stride < row_bytes {
            return Err(error!(
                MROI_ERROR_BAD_STRIDE,
                "frame.strides[{plane}] = {stride} is smaller than its row of {row_bytes} bytes"
            ));
        }
        let rows = format.plane_rows(plane, frame.height as usize);
        let span = plane_span(stride, rows, row_bytes)
            .filter(|&span| span <= isize::MAX as usize)
            .ok_or_else(|| {
                error!(
                    MROI_ERROR_BAD_STRIDE,
                    "plane {plane} spans more than the address space"
                )
            })?;
        view.planes[plane] = unsafe { core::slice::from_raw_parts(pointer, span) };
        view.strides[plane] = stride;
    }
    Ok(view)
}

/// Fills `*cfg` with the defaults documented on each field. NULL is ignored.
///
/// # Safety
/// `cfg` is NULL or points to a writable `mroi_config`.
#[no_mangle]
pub unsafe extern "C" fn mroi_config_default(cfg: *mut mroi_config) {
    if cfg.is_null() {
        return;
    }
    unsafe { cfg.write_unaligned(mroi_config::defaults()) };
}

/// Creates a context for the configuration; all memory is reserved here. On success
/// `*out` receives the context; on failure `*out` is untouched and
/// `mroi_last_error(NULL)` tells why (per thread).
///
/// # Safety
/// `cfg` points to an `mroi_config` of `cfg->struct_size` bytes; `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_create(
    cfg: *const mroi_config,
    out: *mut *mut mroi_context,
) -> mroi_status {
    guarded(core::ptr::null(), || {
        if cfg.is_null() || out.is_null() {
            return set_create_error(&error!(
                MROI_ERROR_NULL_POINTER,
                "mroi_create: {} is NULL",
                if cfg.is_null() { "cfg" } else { "out" }
            ));
        }
        let result = unsafe { read_config(cfg) }
            .and_then(|raw| raw.to_config())
            .and_then(|config| Pipeline::new(&config));
        match result {
            Ok(pipeline) => {
                let context = Box::new(mroi_context {
                    pipeline,
                    last_error: UnsafeCell::new(MessageBuf::new()),
                    poisoned: Cell::new(false),
                });
                unsafe { out.write(Box::into_raw(context)) };
                MROI_OK
            }
            Err(err) => set_create_error(&err),
        }
    })
}

/// Processes one frame with the camera's attitude (`attitude` may be NULL = unknown).
/// The frame must match the configured format and size. A rejected frame leaves the
/// context exactly as it was. Never allocates.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `frame` and its used planes are readable as described.
#[no_mangle]
pub unsafe extern "C" fn mroi_push_frame(
    ctx: *mut mroi_context,
    frame: *const mroi_frame,
    attitude: *const mroi_attitude,
) -> mroi_status {
    let Some(context) = (unsafe { ctx.as_mut() }) else {
        return MROI_ERROR_NULL_POINTER;
    };
    guarded(ctx, || {
        if context.poisoned.get() {
            return context.fail_msg(
                MROI_ERROR_POISONED,
                format_args!("context is poisoned by an earlier internal failure"),
            );
        }
        let Some(frame) = (unsafe { frame.as_ref() }) else {
            return context.fail_msg(
                MROI_ERROR_NULL_POINTER,
                format_args!("mroi_push_frame: frame is NULL"),
            );
        };
        let attitude = unsafe { attitude.as_ref() }.map(|a| Attitude {
            altitude_m: a.altitude_m,
            pitch_rad: a.pitch_rad,
            roll_rad: a.roll_rad,
            yaw_rad: a.yaw_rad,
        });
        let result = unsafe { frame_view(frame, context.pipeline.config()) }
            .and_then(|view| context.pipeline.push_frame(&view, attitude.as_ref()));
        match result {
            Ok(()) => MROI_OK,
            Err(err) => context.fail(&err),
        }
    })
}

/// Copies the last frame's rectangles, best first, into `out[0..*count]`. With
/// `capacity` smaller than needed it returns `MROI_ERROR_CAPACITY`, writes nothing to
/// `out` and sets `*count` to the number needed (`out` may be NULL when `capacity` is 0).
/// While the detector fills its history (the first frames) the count is 0. Never allocates.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `out` has room for `capacity` rectangles; `count` is writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_get_rois(
    ctx: *const mroi_context,
    out: *mut mroi_rect,
    capacity: u32,
    count: *mut u32,
) -> mroi_status {
    let Some(context) = (unsafe { ctx.as_ref() }) else {
        return MROI_ERROR_NULL_POINTER;
    };
    guarded(ctx, || {
        if context.poisoned.get() {
            return context.fail_msg(
                MROI_ERROR_POISONED,
                format_args!("context is poisoned by an earlier internal failure"),
            );
        }
        if count.is_null() {
            return context.fail_msg(
                MROI_ERROR_NULL_POINTER,
                format_args!("mroi_get_rois: count is NULL"),
            );
        }
        let rois: &[Rect] = context.pipeline.rois();
        let needed = rois.len() as u32;
        if capacity < needed {
            unsafe { count.write(needed) };
            return context.fail_msg(
                MROI_ERROR_CAPACITY,
                format_args!(
                    "mroi_get_rois: capacity {capacity} is smaller than the {needed} rectangles"
                ),
            );
        }
        if out.is_null() && needed > 0 {
            return context.fail_msg(
                MROI_ERROR_NULL_POINTER,
                format_args!("mroi_get_rois: out is NULL"),
            );
        }
        for (index, rect) in rois.iter().enumerate() {
            let c_rect = mroi_rect {
                x: rect.x,
                y: rect.y,
                width: rect.width,
                height: rect.height,
                score: rect.score,
            };
            unsafe { out.add(index).write_unaligned(c_rect) };
        }
        unsafe { count.write(needed) };
        MROI_OK
    })
}

/// The last frame's horizon line in input pixels: the row where it crosses x = 0
/// (`*y_left`) and x = width (`*y_right`); rows may lie outside the frame.
/// `MROI_ERROR_NO_HORIZON` when the last frame had no usable attitude or the config no
/// focal length.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `y_left` and `y_right` are writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_get_horizon(
    ctx: *const mroi_context,
    y_left: *mut f32,
    y_right: *mut f32,
) -> mroi_status {
    let Some(context) = (unsafe { ctx.as_ref() }) else {
        return MROI_ERROR_NULL_POINTER;
    };
    guarded(ctx, || {
        if context.poisoned.get() {
            return context.fail_msg(
                MROI_ERROR_POISONED,
                format_args!("context is poisoned by an earlier internal failure"),
            );
        }
        if y_left.is_null() || y_right.is_null() {
            return context.fail_msg(
                MROI_ERROR_NULL_POINTER,
                format_args!("mroi_get_horizon: output pointer is NULL"),
            );
        }
        match context.pipeline.horizon_line() {
            Some((left, right)) => {
                unsafe {
                    y_left.write(left);
                    y_right.write(right);
                }
                MROI_OK
            }
            None => context.fail_msg(
                MROI_ERROR_NO_HORIZON,
                format_args!("the last frame's horizon is unknown (no attitude, NaN in it, or focal_length_px = 0)"),
            ),
        }
    })
}

/// A static, NUL-terminated description of a status code; never NULL.
#[no_mangle]
pub extern "C" fn mroi_status_str(status: mroi_status) -> *const c_char {
    let text: &'static core::ffi::CStr = match status {
        MROI_OK => c"success",
        MROI_ERROR_NULL_POINTER => c"a required pointer is NULL",
        MROI_ERROR_INVALID_ARGUMENT => c"an argument is out of range",
        MROI_ERROR_STRUCT_SIZE => c"struct_size does not match this library",
        MROI_ERROR_UNSUPPORTED => c"unknown or unsupported format or detector",
        MROI_ERROR_FRAME_MISMATCH => c"frame format or size differs from the configuration",
        MROI_ERROR_BAD_STRIDE => c"stride smaller than a row, or plane too large",
        MROI_ERROR_CAPACITY => c"output array too small; needed count written",
        MROI_ERROR_NO_HORIZON => c"horizon unknown for the last frame",
        MROI_ERROR_POISONED => c"context poisoned by an earlier internal failure",
        MROI_ERROR_INTERNAL => c"internal failure",
        MROI_ERROR_OUT_OF_MEMORY => c"out of memory",
        MROI_ERROR_MODEL => {
            c"model missing, unreadable, unsupported or not matching the configuration"
        }
        MROI_ERROR_BACKEND => c"the GPU backend hook failed",
        _ => c"unknown status",
    };
    text.as_ptr()
}

/// The message of the last failed call on `ctx` (empty if none), in a fixed buffer inside
/// the context, valid until the next call on it. With NULL: the last failed
/// `mroi_create` on this thread. Never NULL.
///
/// # Safety
/// `ctx` is NULL or comes from `mroi_create`.
#[no_mangle]
pub unsafe extern "C" fn mroi_last_error(ctx: *const mroi_context) -> *const c_char {
    match unsafe { ctx.as_ref() } {
        // SAFETY: single-threaded use of a context; the buffer lives as long as it.
        Some(context) => unsafe { (*context.last_error.get()).as_c_bytes().as_ptr().cast() },
        None => CREATE_ERROR.with(|cell| unsafe { (*cell.get()).as_c_bytes().as_ptr().cast() }),
    }
}

/// The library's version as `0x00MMmmpp` (major, minor, patch).
#[no_mangle]
pub extern "C" fn mroi_version() -> u32 {
    MROI_VERSION
}

/// Frees a context and sets `*ctx` to NULL. `ctx == NULL` and `*ctx == NULL` are
/// no-ops, so destroying twice through the same pointer is safe.
///
/// # Safety
/// `ctx` is NULL or points to NULL or to a context from `mroi_create`.
#[no_mangle]
pub unsafe extern "C" fn mroi_destroy(ctx: *mut *mut mroi_context) {
    if ctx.is_null() {
        return;
    }
    let context = unsafe { ctx.read() };
    if context.is_null() {
        return;
    }
    unsafe { ctx.write(core::ptr::null_mut()) };
    let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(context) })));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::status::code;

    #[test]
    fn c_status_codes_equal_the_core_codes() {
        let pairs = [
            (MROI_OK, code::OK),
            (MROI_ERROR_NULL_POINTER, code::NULL_POINTER),
            (MROI_ERROR_INVALID_ARGUMENT, code::INVALID_ARGUMENT),
            (MROI_ERROR_STRUCT_SIZE, code::STRUCT_SIZE),
            (MROI_ERROR_UNSUPPORTED, code::UNSUPPORTED),
            (MROI_ERROR_FRAME_MISMATCH, code::FRAME_MISMATCH),
            (MROI_ERROR_BAD_STRIDE, code::BAD_STRIDE),
            (MROI_ERROR_CAPACITY, code::CAPACITY),
            (MROI_ERROR_NO_HORIZON, code::NO_HORIZON),
            (MROI_ERROR_POISONED, code::POISONED),
            (MROI_ERROR_INTERNAL, code::INTERNAL),
            (MROI_ERROR_OUT_OF_MEMORY, code::OUT_OF_MEMORY),
            (MROI_ERROR_MODEL, code::MODEL),
            (MROI_ERROR_BACKEND, code::BACKEND),
        ];
        for (c, core) in pairs {
            assert_eq!(c, core);
            // Every code has its own description.
            let text = unsafe { core::ffi::CStr::from_ptr(mroi_status_str(c)) };
            assert_ne!(text.to_str().unwrap(), "unknown status");
        }
        let version = mroi_version();
        assert_eq!(version, MROI_VERSION);
        assert_eq!(
            version >> 16,
            env!("CARGO_PKG_VERSION_MAJOR").parse::<u32>().unwrap()
        );
        assert_eq!(
            (version >> 8) & 0xff,
            env!("CARGO_PKG_VERSION_MINOR").parse::<u32>().unwrap()
        );
        assert_eq!(
            version & 0xff,
            env!("CARGO_PKG_VERSION_PATCH").parse::<u32>().unwrap()
        );
    }

    #[test]
    fn a_caught_panic_poisons_the_context_and_the_firmware_goes_on() {
        let mut cfg = mroi_config::defaults();
        cfg.width = 96;
        cfg.height = 54;
        cfg.format = MROI_PIXEL_GRAY8;
        let mut ctx = core::ptr::null_mut();
        assert_eq!(unsafe { mroi_create(&cfg, &mut ctx) }, MROI_OK);
        // What every entry point does around its body, with a body that panics.
        let hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let status = guarded(ctx, || panic!("injected"));
        std::panic::set_hook(hook);
        assert_eq!(status, MROI_ERROR_INTERNAL);
        let message = unsafe { core::ffi::CStr::from_ptr(mroi_last_error(ctx)) };
        assert!(message.to_str().unwrap().contains("poisoned"));
        let pixels = vec![0u8; 96 * 54];
        let frame = mroi_frame {
            format: MROI_PIXEL_GRAY8,
            width: 96,
            height: 54,
            planes: [pixels.as_ptr(), core::ptr::null(), core::ptr::null()],
            strides: [96, 0, 0],
            timestamp_us: 0,
        };
        let mut count = 0;
        let (mut left, mut right) = (0.0, 0.0);
        unsafe {
            assert_eq!(
                mroi_push_frame(ctx, &frame, core::ptr::null()),
                MROI_ERROR_POISONED
            );
            assert_eq!(
                mroi_get_rois(ctx, core::ptr::null_mut(), 0, &mut count),
                MROI_ERROR_POISONED
            );
            assert_eq!(
                mroi_get_horizon(ctx, &mut left, &mut right),
                MROI_ERROR_POISONED
            );
            mroi_destroy(&mut ctx);
        }
        assert!(ctx.is_null());
        // A panic without a context is reported through mroi_last_error(NULL).
        std::panic::set_hook(Box::new(|_| {}));
        let status = guarded(core::ptr::null(), || panic!("injected"));
        let _ = std::panic::take_hook();
        assert_eq!(status, MROI_ERROR_INTERNAL);
        let message = unsafe { core::ffi::CStr::from_ptr(mroi_last_error(core::ptr::null())) };
        assert!(message.to_str().unwrap().contains("internal failure"));
    }
}
