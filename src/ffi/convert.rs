//! From the C types to the core's: the configuration (enums, flags, reserved words,
//! the model's source, a `struct_size` from a newer header), the frame's plane pointers
//! as slices, the attitude and the rectangles.

use super::backend::CBackend;
use super::types::*;
use crate::config::{
    ColorContrast, Config, DetectorKind, LocalContrast, ModelSource, Motion, PixelFormat, Simd,
};
use crate::error::Error;
use crate::horizon::Attitude;
use crate::ingest::{plane_span, FrameView};
use crate::{error, Rect};

// Each setting is declared twice, as the C struct's field (`types.rs`, which the header
// is generated from, with its C documentation) and as the core's (`Config`, with the
// defaults in `Config::new`). The two conversions below name every field of both
// structs, without `..`, so a field added to either is a compile error here until it is
// converted both ways; `mroi_config_default` takes its values from `Config::new`, and a
// test (`tests/c_examples.rs`) checks every "Default:" the header documents against it.

/// The C value of every pixel format.
const PIXEL_FORMATS: [(mroi_pixel_format, PixelFormat); 5] = [
    (MROI_PIXEL_GRAY8, PixelFormat::Gray8),
    (MROI_PIXEL_RGB24, PixelFormat::Rgb24),
    (MROI_PIXEL_BGR24, PixelFormat::Bgr24),
    (MROI_PIXEL_NV12, PixelFormat::Nv12),
    (MROI_PIXEL_I420, PixelFormat::I420),
];

/// The C value of every detector.
const DETECTORS: [(mroi_detector, DetectorKind); 4] = [
    (MROI_DETECTOR_FRAME_DIFF, DetectorKind::FrameDiff),
    (MROI_DETECTOR_MEAN_FILTER, DetectorKind::MeanFilter),
    (MROI_DETECTOR_GMM, DetectorKind::Gmm),
    (MROI_DETECTOR_AUTOENCODER, DetectorKind::Autoencoder),
];

/// The C value of every camera-motion choice.
const MOTION_CHOICES: [(mroi_motion, Motion); 3] = [
    (MROI_MOTION_AUTO, Motion::Auto),
    (MROI_MOTION_OFF, Motion::Off),
    (MROI_MOTION_ON, Motion::On),
];
/// The C value of every colour-contrast choice.
const COLOR_CONTRAST_CHOICES: [(mroi_color_contrast, ColorContrast); 3] = [
    (MROI_COLOR_CONTRAST_AUTO, ColorContrast::Auto),
    (MROI_COLOR_CONTRAST_OFF, ColorContrast::Off),
    (MROI_COLOR_CONTRAST_ON, ColorContrast::On),
];
/// The C value of every local-contrast choice.
const LOCAL_CONTRAST_CHOICES: [(mroi_local_contrast, LocalContrast); 3] = [
    (MROI_LOCAL_CONTRAST_AUTO, LocalContrast::Auto),
    (MROI_LOCAL_CONTRAST_OFF, LocalContrast::Off),
    (MROI_LOCAL_CONTRAST_ON, LocalContrast::On),
];
/// The C value of every SIMD choice.
const SIMD_CHOICES: [(mroi_simd, Simd); 2] =
    [(MROI_SIMD_AUTO, Simd::Auto), (MROI_SIMD_OFF, Simd::Off)];

/// The core's value of C value `value` in `table`.
fn from_c<R: Copy>(table: &[(u32, R)], value: u32) -> Option<R> {
    table.iter().find(|(c, _)| *c == value).map(|&(_, r)| r)
}

/// The C value of the core's `value` (every table lists every variant).
fn to_c<R: Copy + PartialEq>(table: &[(u32, R)], value: R) -> u32 {
    table
        .iter()
        .find(|(_, r)| *r == value)
        .map_or(u32::MAX, |&(c, _)| c)
}

impl mroi_config {
    /// The documented defaults: `Config::new`'s for a 1920x1080 NV12 frame.
    pub(super) fn defaults() -> Self {
        let Config {
            width,
            height,
            format,
            detector,
            downscale,
            grid_cols,
            grid_rows,
            bandwidth,
            max_rois,
            merge,
            momentum,
            noise_passes,
            history,
            focal_length_px,
            horizon_margin_px,
            align_px,
            gmm_history,
            model: _, // None: the built-in model, NULL `model_path` and `model_data`.
            simd,
            threads,
            calibrate,
            whole_objects,
            motion,
            color_contrast,
            local_contrast,
            scale_fit,
            max_regions,
            attitude_extrapolation_us,
        } = Config::new(1920, 1080, PixelFormat::Nv12);
        mroi_config {
            struct_size: core::mem::size_of::<mroi_config>() as u32,
            width,
            height,
            format: to_c(&PIXEL_FORMATS, format),
            detector: to_c(&DETECTORS, detector),
            downscale,
            grid_cols,
            grid_rows,
            bandwidth,
            max_rois,
            merge: merge as u32,
            momentum,
            noise_passes,
            history,
            focal_length_px,
            horizon_margin_px,
            align_px,
            gmm_history,
            model_path: core::ptr::null(),
            model_data: core::ptr::null(),
            model_size: 0,
            backend: core::ptr::null(),
            simd: to_c(&SIMD_CHOICES, simd),
            threads,
            calibrate: calibrate as u32,
            motion: to_c(&MOTION_CHOICES, motion),
            scale_fit: scale_fit as u32,
            color_contrast: to_c(&COLOR_CONTRAST_CHOICES, color_contrast),
            whole_objects,
            local_contrast: to_c(&LOCAL_CONTRAST_CHOICES, local_contrast),
            max_regions,
            attitude_extrapolation_us,
            reserved: [0; MROI_CONFIG_RESERVED_WORDS],
        }
    }

    /// The Rust configuration, with the C-level checks (enums, flags, reserved words).
    pub(super) fn to_config(self) -> Result<(Config, Option<CBackend>), Error> {
        let mroi_config {
            struct_size: _, // checked by `read_config`
            width,
            height,
            format,
            detector,
            downscale,
            grid_cols,
            grid_rows,
            bandwidth,
            max_rois,
            merge,
            momentum,
            noise_passes,
            history,
            focal_length_px,
            horizon_margin_px,
            align_px,
            gmm_history,
            model_path: _, // with `model_data` and `model_size`, read by `model_source`
            model_data: _,
            model_size: _,
            backend,
            simd,
            threads,
            calibrate,
            motion,
            scale_fit,
            color_contrast,
            whole_objects,
            local_contrast,
            max_regions,
            attitude_extrapolation_us,
            reserved,
        } = self;
        let format = pixel_format(format)?;
        let detector = from_c(&DETECTORS, detector)
            .ok_or_else(|| error!(Unsupported, "unknown detector {detector}"))?;
        if merge > 1 {
            return Err(error!(InvalidArgument, "merge = {merge} must be 0 or 1"));
        }
        if calibrate > 1 {
            return Err(error!(
                InvalidArgument,
                "calibrate = {calibrate} must be 0 or 1"
            ));
        }
        if scale_fit > 1 {
            return Err(error!(
                InvalidArgument,
                "scale_fit = {scale_fit} must be 0 or 1"
            ));
        }
        let motion = from_c(&MOTION_CHOICES, motion).ok_or_else(|| {
            error!(
                InvalidArgument,
                "motion = {motion} must be MROI_MOTION_AUTO (0), MROI_MOTION_OFF (1) or MROI_MOTION_ON (2)"
            )
        })?;
        let color_contrast = from_c(&COLOR_CONTRAST_CHOICES, color_contrast).ok_or_else(|| {
            error!(
                InvalidArgument,
                "color_contrast = {color_contrast} must be MROI_COLOR_CONTRAST_AUTO (0), MROI_COLOR_CONTRAST_OFF (1) or MROI_COLOR_CONTRAST_ON (2)"
            )
        })?;
        let local_contrast = from_c(&LOCAL_CONTRAST_CHOICES, local_contrast).ok_or_else(|| {
            error!(
                InvalidArgument,
                "local_contrast = {local_contrast} must be MROI_LOCAL_CONTRAST_AUTO (0), MROI_LOCAL_CONTRAST_OFF (1) or MROI_LOCAL_CONTRAST_ON (2)"
            )
        })?;
        let simd = from_c(&SIMD_CHOICES, simd).ok_or_else(|| {
            error!(
                InvalidArgument,
                "simd = {simd} must be MROI_SIMD_AUTO (0) or MROI_SIMD_OFF (1)"
            )
        })?;
        if reserved.iter().any(|&word| word != 0) {
            return Err(error!(
                InvalidArgument,
                "reserved fields of mroi_config must be zero"
            ));
        }
        let autoencoder = detector == DetectorKind::Autoencoder;
        let config = Config {
            width,
            height,
            format,
            detector,
            downscale,
            grid_cols,
            grid_rows,
            bandwidth,
            max_rois,
            merge: merge == 1,
            momentum,
            noise_passes,
            history,
            focal_length_px,
            horizon_margin_px,
            align_px,
            gmm_history,
            model: if autoencoder {
                unsafe { self.model_source() }?
            } else {
                None
            },
            simd,
            threads: threads.max(1),
            calibrate: calibrate == 1,
            whole_objects,
            motion,
            color_contrast,
            local_contrast,
            scale_fit: scale_fit == 1,
            max_regions,
            attitude_extrapolation_us,
        };
        let mut c_backend = None;
        if autoencoder {
            // SAFETY: the caller's contract for `mroi_create`.
            if let Some(described) = unsafe { backend.as_ref() } {
                c_backend = Some(unsafe { CBackend::new(described) }?);
            }
        }
        config.layout()?;
        Ok((config, c_backend))
    }
}

impl mroi_config {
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
                    InvalidArgument,
                    "model_size = {} must be in 1..2^30", self.model_size
                ));
            }
            let bytes = unsafe { core::slice::from_raw_parts(self.model_data, self.model_size) };
            return Ok(Some(ModelSource::Bytes(bytes.to_vec())));
        }
        if self.model_size != 0 {
            return Err(error!(
                NullPointer,
                "model_size is {} but model_data is NULL", self.model_size
            ));
        }
        Ok(None)
    }
}

/// The core's pixel format of a C `MROI_PIXEL_*` value.
pub(super) fn pixel_format(value: mroi_pixel_format) -> Result<PixelFormat, Error> {
    from_c(&PIXEL_FORMATS, value).ok_or_else(|| error!(Unsupported, "unknown pixel format {value}"))
}

/// Largest `struct_size` accepted from a newer header (its extra bytes must be zero).
const MAX_STRUCT_SIZE: u32 = 4096;

/// `sizeof(mroi_config)` in version 0.2, whose last field before one reserved word was
/// `whole_objects`: that word is `local_contrast` now, and 0 there is its default.
const CONFIG_SIZE_0_2: u32 = (core::mem::offset_of!(mroi_config, local_contrast) + 4)
    .next_multiple_of(core::mem::align_of::<mroi_config>()) as u32;

/// Reads a caller's `mroi_config`, accepting a larger one from a newer header when the
/// fields this version does not know are zero, and version 0.2's smaller one (the
/// fields it lacks are reserved words, zero).
///
/// # Safety
/// `cfg` must point to at least `struct_size` readable bytes.
pub(super) unsafe fn read_config(cfg: *const mroi_config) -> Result<mroi_config, Error> {
    let ours = core::mem::size_of::<mroi_config>() as u32;
    // The first field is read alone: the struct may be shorter than ours.
    let size = unsafe { core::ptr::read_unaligned(cfg.cast::<u32>()) };
    if size == CONFIG_SIZE_0_2 && size < ours {
        // The defaults' reserved words are zero.
        let mut config = mroi_config::defaults();
        // SAFETY: `cfg` has `size` readable bytes, and `config` is larger; every byte
        // pattern of those fields is a valid value (integers, floats, raw pointers).
        unsafe {
            core::ptr::copy_nonoverlapping(
                cfg.cast::<u8>(),
                (&mut config as *mut mroi_config).cast::<u8>(),
                size as usize,
            )
        };
        config.struct_size = ours;
        return Ok(config);
    }
    if size < ours {
        return Err(error!(
            StructSize,
            "mroi_config.struct_size = {size} is smaller than this library's {ours}; \
             fill the struct with mroi_config_default"
        ));
    }
    if size > MAX_STRUCT_SIZE {
        return Err(error!(
            StructSize,
            "mroi_config.struct_size = {size} is implausibly large"
        ));
    }
    if size > ours {
        let tail = unsafe {
            core::slice::from_raw_parts(cfg.cast::<u8>().add(ours as usize), (size - ours) as usize)
        };
        if tail.iter().any(|&b| b != 0) {
            return Err(error!(
                StructSize,
                "mroi_config is {size} bytes with non-zero fields this library ({ours} bytes) does not know"
            ));
        }
    }
    Ok(unsafe { core::ptr::read_unaligned(cfg) })
}

/// The caller's frame as a view over its planes, after the checks needed to make the
/// slices (a known format of the configured size, no NULL plane, a span inside the
/// address space); the strides are checked with the rest of the frame by the pipeline
/// ([`FrameView::check`]).
///
/// # Safety
/// Each used plane pointer must point to `strides[i] * (rows - 1) + row_bytes` readable bytes.
pub(super) unsafe fn frame_view<'a>(
    frame: &mroi_frame,
    config: &Config,
) -> Result<FrameView<'a>, Error> {
    let format = pixel_format(frame.format)?;
    FrameView::check_size(format, frame.width, frame.height, config)?;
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
            return Err(error!(NullPointer, "frame.planes[{plane}] is NULL"));
        }
        let stride = frame.strides[plane] as usize;
        let row_bytes = format.row_bytes(plane, frame.width as usize);
        let rows = format.plane_rows(plane, frame.height as usize);
        let span = plane_span(stride, rows, row_bytes)
            .filter(|&span| span <= isize::MAX as usize)
            .ok_or_else(|| error!(BadStride, "plane {plane} spans more than the address space"))?;
        // SAFETY: the caller's contract.
        view.planes[plane] = unsafe { core::slice::from_raw_parts(pointer, span) };
        view.strides[plane] = stride;
    }
    Ok(view)
}

/// The caller's attitude in the core's terms.
pub(super) fn attitude(a: &mroi_attitude) -> Attitude {
    Attitude {
        altitude_m: a.altitude_m,
        pitch_rad: a.pitch_rad,
        roll_rad: a.roll_rad,
        yaw_rad: a.yaw_rad,
    }
}

/// A rectangle in the C layout.
pub(super) fn c_rect(rect: &Rect) -> mroi_rect {
    mroi_rect {
        x: rect.x,
        y: rect.y,
        width: rect.width,
        height: rect.height,
        score: rect.score,
    }
}
