//! Helpers shared by the integration tests: synthetic frames in every pixel format with
//! padded strides, and thin wrappers over the C API.
#![allow(dead_code)]

use maritime_roi::ffi::*;

/// Every pixel format of the C API.
pub const FORMATS: [mroi_pixel_format; 5] = [
    MROI_PIXEL_GRAY8,
    MROI_PIXEL_RGB24,
    MROI_PIXEL_BGR24,
    MROI_PIXEL_NV12,
    MROI_PIXEL_I420,
];
/// Every classical detector.
pub const DETECTORS: [mroi_detector; 3] = [
    MROI_DETECTOR_FRAME_DIFF,
    MROI_DETECTOR_MEAN_FILTER,
    MROI_DETECTOR_GMM,
];

/// Padding bytes after every row, so strides differ from the row size.
pub const PAD: usize = 13;

/// A frame in one buffer with its planes' offsets and strides.
pub struct TestFrame {
    pub data: Vec<u8>,
    pub offsets: [usize; 3],
    pub strides: [u32; 3],
    pub format: mroi_pixel_format,
    pub width: u32,
    pub height: u32,
}

impl TestFrame {
    /// The C descriptor pointing into `data`.
    pub fn descriptor(&self) -> mroi_frame {
        let planes = core::array::from_fn(|i| {
            if self.strides[i] == 0 {
                core::ptr::null()
            } else {
                unsafe { self.data.as_ptr().add(self.offsets[i]) }
            }
        });
        mroi_frame {
            format: self.format,
            width: self.width,
            height: self.height,
            planes,
            strides: self.strides,
            timestamp_us: 0,
        }
    }
}

/// Deterministic value noise in [0, 1).
pub fn hash(x: u32, y: u32, seed: u32) -> f32 {
    let mut h = x.wrapping_mul(374_761_393)
        ^ y.wrapping_mul(668_265_263)
        ^ seed.wrapping_mul(2_246_822_519);
    h = (h ^ (h >> 13)).wrapping_mul(1_274_126_177);
    ((h ^ (h >> 16)) & 0xffff) as f32 / 65536.0
}

/// Luma of a synthetic sea frame `t`: a dark noisy sea and a bright square moving right
/// by 3 pixels per frame, whose box (x, y, size) is returned too.
pub fn sea_luma(width: u32, height: u32, t: u32) -> (Vec<u8>, (u32, u32, u32)) {
    let size = (width / 24).max(4);
    let bx = width / 4 + 3 * t;
    let by = height / 2;
    let mut luma = vec![0u8; (width * height) as usize];
    for y in 0..height {
        for x in 0..width {
            let sea = 60.0 + 20.0 * hash(x / 3, y / 3, t % 4);
            let inside = x >= bx && x < bx + size && y >= by && y < by + size;
            luma[(y * width + x) as usize] = if inside { 230 } else { sea as u8 };
        }
    }
    (luma, (bx, by, size))
}

/// Packs a luma image into `format` (gray chroma), with `PAD` bytes after every row.
pub fn pack(format: mroi_pixel_format, width: u32, height: u32, luma: &[u8]) -> TestFrame {
    let (w, h) = (width as usize, height as usize);
    let mut data = Vec::new();
    let mut offsets = [0usize; 3];
    let mut strides = [0u32; 3];
    let mut plane = |index: usize,
                     row_bytes: usize,
                     rows: usize,
                     fill: &dyn Fn(usize, usize) -> u8,
                     data: &mut Vec<u8>| {
        offsets[index] = data.len();
        strides[index] = (row_bytes + PAD) as u32;
        for y in 0..rows {
            for x in 0..row_bytes {
                data.push(fill(x, y));
            }
            data.extend(std::iter::repeat_n(0xEE, PAD));
        }
    };
    match format {
        MROI_PIXEL_GRAY8 => plane(0, w, h, &|x, y| luma[y * w + x], &mut data),
        MROI_PIXEL_RGB24 | MROI_PIXEL_BGR24 => {
            plane(0, 3 * w, h, &|x, y| luma[y * w + x / 3], &mut data)
        }
        MROI_PIXEL_NV12 => {
            plane(0, w, h, &|x, y| luma[y * w + x], &mut data);
            plane(1, w, h / 2, &|_, _| 128, &mut data);
        }
        MROI_PIXEL_I420 => {
            plane(0, w, h, &|x, y| luma[y * w + x], &mut data);
            plane(1, w / 2, h / 2, &|_, _| 128, &mut data);
            plane(2, w / 2, h / 2, &|_, _| 128, &mut data);
        }
        _ => panic!("unknown format"),
    }
    TestFrame {
        data,
        offsets,
        strides,
        format,
        width,
        height,
    }
}

/// Default configuration for a frame size, format and detector.
pub fn config(
    width: u32,
    height: u32,
    format: mroi_pixel_format,
    detector: mroi_detector,
) -> mroi_config {
    let mut cfg = unsafe { core::mem::zeroed::<mroi_config>() };
    unsafe { mroi_config_default(&mut cfg) };
    cfg.width = width;
    cfg.height = height;
    cfg.format = format;
    cfg.detector = detector;
    cfg
}

/// Creates a context or panics with the library's message.
pub fn create(cfg: &mroi_config) -> *mut mroi_context {
    let mut ctx = core::ptr::null_mut();
    let status = unsafe { mroi_create(cfg, &mut ctx) };
    assert_eq!(
        status,
        MROI_OK,
        "mroi_create: {}",
        last_error(core::ptr::null())
    );
    ctx
}

/// The last error message of `ctx` (NULL: of the last failed create on this thread).
pub fn last_error(ctx: *const mroi_context) -> String {
    unsafe { std::ffi::CStr::from_ptr(mroi_last_error(ctx)) }
        .to_string_lossy()
        .into_owned()
}

/// The rectangles of the last frame.
pub fn rois(ctx: *const mroi_context) -> Vec<mroi_rect> {
    let mut out = vec![mroi_rect::default(); 4096];
    let mut count = 0;
    let status = unsafe { mroi_get_rois(ctx, out.as_mut_ptr(), out.len() as u32, &mut count) };
    assert_eq!(status, MROI_OK, "mroi_get_rois: {}", last_error(ctx));
    out.truncate(count as usize);
    out
}

/// Pushes a frame and panics on failure.
pub fn push(ctx: *mut mroi_context, frame: &TestFrame, attitude: Option<&mroi_attitude>) {
    let descriptor = frame.descriptor();
    let attitude = attitude.map_or(core::ptr::null(), |a| a as *const _);
    let status = unsafe { mroi_push_frame(ctx, &descriptor, attitude) };
    assert_eq!(status, MROI_OK, "mroi_push_frame: {}", last_error(ctx));
}
