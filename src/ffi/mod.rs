//! The C API: the only part of the crate that knows C types, raw pointers or
//! `extern "C"`. Every entry point checks its pointers, sizes and enum values, catches
//! panics (a panic poisons the context; the firmware never aborts), and writes its
//! outputs only on success. `include/maritime_roi.h` is generated from this module by
//! cbindgen: the doc comments here and in `types.rs` are the header's documentation.
//!
//! - `types`: the C types and constants, and the one mapping from the core's
//!   [`crate::ErrorKind`] to the `MROI_ERROR_*` statuses;
//! - `convert`: the configuration, the frame's planes, the attitude and the rectangles
//!   between their C and Rust forms;
//! - `attitude`: the attitude stream's entry points and the adapters from what
//!   aircraft send (context-free);
//! - `backend`: the C backend hook as an implementation of the core's
//!   [`crate::backend::Backend`];
//! - here: the entry points, each behind one guard (`with_context` or `guarded`)
//!   for the NULL context, poisoning and panics.
//!
//! Conventions: a context is used by one thread at a time; contexts are independent;
//! nothing is allocated after `mroi_create` returns.

#![allow(non_camel_case_types)]

mod attitude;
mod backend;
mod convert;
mod types;

pub use attitude::*;
pub use backend::CBackend;
pub use types::*;

use core::cell::{Cell, UnsafeCell};
use core::ffi::c_char;
use core::panic::AssertUnwindSafe;
use std::panic::catch_unwind;

use crate::error::{Error, MessageBuf};
use crate::pipeline::Pipeline;
use crate::{error, QpMapSpec, Rect};

impl mroi_context {
    /// Keeps `err`'s message for `mroi_last_error` and returns its status.
    fn fail(&self, err: &Error) -> mroi_status {
        // SAFETY: a context is used by one thread at a time (documented contract), and
        // no reference to the buffer outlives this call.
        unsafe { *self.last_error.get() = err.message };
        status_of(err.kind)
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
    status_of(err.kind)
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
                ctx.fail(&error!(
                    Internal,
                    "internal failure (panic); the context is poisoned"
                ))
            } else {
                set_create_error(&error!(Internal, "internal failure (panic)"))
            }
        }
    }
}

/// The guard of every entry point that takes a context: `MROI_ERROR_NULL_POINTER` for
/// a NULL `ctx`, `MROI_ERROR_POISONED` for a poisoned one, then `body` on the context
/// under [`guarded`]; an error's message is kept for `mroi_last_error`.
///
/// # Safety
/// `ctx` is NULL or comes from `mroi_create` and is used by no other thread.
unsafe fn with_context(
    ctx: *mut mroi_context,
    body: impl FnOnce(&mut mroi_context) -> Result<(), Error>,
) -> mroi_status {
    // SAFETY: the caller's contract; the reference ends before `guarded` looks at `ctx`
    // again after a panic.
    let Some(context) = (unsafe { ctx.as_mut() }) else {
        return MROI_ERROR_NULL_POINTER;
    };
    guarded(ctx, || {
        if context.poisoned.get() {
            return context.fail(&error!(
                Poisoned,
                "context is poisoned by an earlier internal failure"
            ));
        }
        match body(context) {
            Ok(()) => MROI_OK,
            Err(err) => context.fail(&err),
        }
    })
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

/// Creates a context for the configuration, reserving all its memory. On success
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
                NullPointer,
                "mroi_create: {} is NULL",
                if cfg.is_null() { "cfg" } else { "out" }
            ));
        }
        let result = unsafe { convert::read_config(cfg) }
            .and_then(|raw| raw.to_config())
            .and_then(|(config, backend)| {
                let backend =
                    backend.map(|b| Box::new(b) as Box<dyn crate::backend::Backend + Send>);
                Pipeline::with_backend(&config, backend)
            });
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

/// Processes one frame with the camera's attitude (`attitude` may be NULL = unknown);
/// the frame must match the configured format and size. A rejected frame leaves the
/// context exactly as it was; nothing is allocated.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `frame` and its used planes are readable as described.
#[no_mangle]
pub unsafe extern "C" fn mroi_push_frame(
    ctx: *mut mroi_context,
    frame: *const mroi_frame,
    attitude: *const mroi_attitude,
) -> mroi_status {
    unsafe {
        with_context(ctx, |context| {
            let Some(frame) = frame.as_ref() else {
                return Err(error!(NullPointer, "mroi_push_frame: frame is NULL"));
            };
            let attitude = attitude.as_ref().map(convert::attitude);
            let view = convert::frame_view(frame, context.pipeline.config())?;
            context.pipeline.push_frame(&view, attitude.as_ref())
        })
    }
}

/// Copies the last frame's rectangles, best first, into `out[0..*count]` (0 while the
/// detector fills its history); never allocates. With `capacity` too small it returns
/// `MROI_ERROR_CAPACITY`, writes nothing to `out` and sets `*count` to the number needed
/// (`out` may be NULL when `capacity` is 0).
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
    // Only read through: the context's message buffer is an UnsafeCell.
    unsafe {
        with_context(ctx.cast_mut(), |context| {
            if count.is_null() {
                return Err(error!(NullPointer, "mroi_get_rois: count is NULL"));
            }
            let rois: &[Rect] = context.pipeline.rois();
            let needed = rois.len() as u32;
            if capacity < needed {
                count.write(needed);
                return Err(error!(
                    Capacity,
                    "mroi_get_rois: capacity {capacity} is smaller than the {needed} rectangles"
                ));
            }
            if out.is_null() && needed > 0 {
                return Err(error!(NullPointer, "mroi_get_rois: out is NULL"));
            }
            for (index, rect) in rois.iter().enumerate() {
                out.add(index).write_unaligned(convert::c_rect(rect));
            }
            count.write(needed);
            Ok(())
        })
    }
}

/// Writes the last frame's rectangles as QP offsets (-51..=51, negative = better), one
/// `int8_t` per `block_px` square block (1..=512), row-major, `cols = ceil(width /
/// block_px)` by `rows = ceil(height / block_px)`: for encoders that take a block map.
/// Each block a rectangle overlaps gets its offset, from `best_offset` for the best to
/// `weakest_offset` for the weakest, linear in score (the best wins overlaps); other
/// blocks, and every block while the history fills, get 0. Never allocates; on an
/// error nothing is written (README.md, "Feeding an encoder"). Block sizes by encoder:
/// 16 for H.264 macroblocks (NVENC's H.264 QP-delta map; x264's `quant_offsets` and
/// x265's `quantOffsets`, floats per 16x16 block, take the offset as it is); 32 for
/// HEVC CTBs on NVENC; 64 for AV1 superblocks. For a segment map with at most 8 QP
/// offsets (SVT-AV1, libvpx/VP9 segmentation) use `mroi_get_segment_map`.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `map` has room for `cols * rows` bytes.
#[no_mangle]
pub unsafe extern "C" fn mroi_get_qp_map(
    ctx: *const mroi_context,
    block_px: u32,
    map: *mut i8,
    cols: u32,
    rows: u32,
    best_offset: i8,
    weakest_offset: i8,
) -> mroi_status {
    // Only read through: the context's message buffer is an UnsafeCell.
    unsafe {
        with_context(ctx.cast_mut(), |context| {
            if map.is_null() {
                return Err(error!(NullPointer, "mroi_get_qp_map: map is NULL"));
            }
            let spec = QpMapSpec {
                block_px,
                cols,
                rows,
                best_offset,
                weakest_offset,
            };
            let config = context.pipeline.config();
            spec.check((config.width, config.height), usize::MAX)?;
            // The check bounds cols * rows by the frame's pixels.
            let map = core::slice::from_raw_parts_mut(map, cols as usize * rows as usize);
            context.pipeline.qp_map(&spec, map)
        })
    }
}

/// Writes the last frame's rectangles as a segment map, for encoders that take a
/// segment per block and a QP offset per segment (SVT-AV1's ROI map: `block_px` 64,
/// at most 8 segments; libvpx/VP9 segmentation: 8 segments): `segments[cols * rows]`,
/// one segment index per block (row-major, `cols = ceil(width / block_px)`, `rows =
/// ceil(height / block_px)`), and `seg_qp[0..*count]`, each segment's QP offset
/// (-51..=51, negative = better). Segment 0 is offset 0, every block outside the
/// rectangles; the blocks of a rectangle take the other segment whose offset is nearest
/// to theirs in `mroi_get_qp_map`, with `max_segments - 1` (1..=7) levels spread evenly
/// from `weakest_offset` to `best_offset` (equal levels merged, so `*count` may be
/// less). `seg_qp` must hold `max_segments` (1..=8) entries. Never allocates; on an
/// error nothing is written.
///
/// # Safety
/// `ctx` comes from `mroi_create`; `segments` has room for `cols * rows` bytes,
/// `seg_qp` for `max_segments`; `count` is writable.
#[no_mangle]
pub unsafe extern "C" fn mroi_get_segment_map(
    ctx: *const mroi_context,
    block_px: u32,
    segments: *mut u8,
    cols: u32,
    rows: u32,
    best_offset: i8,
    weakest_offset: i8,
    max_segments: u32,
    seg_qp: *mut i8,
    count: *mut u32,
) -> mroi_status {
    unsafe {
        with_context(ctx.cast_mut(), |context| {
            if segments.is_null() || seg_qp.is_null() || count.is_null() {
                return Err(error!(
                    NullPointer,
                    "mroi_get_segment_map: segments, seg_qp or count is NULL"
                ));
            }
            let spec = QpMapSpec {
                block_px,
                cols,
                rows,
                best_offset,
                weakest_offset,
            };
            let config = context.pipeline.config();
            spec.check((config.width, config.height), usize::MAX)?;
            // The check bounds cols * rows by the frame's pixels; the pipeline refuses a
            // max_segments outside 1..=8, so at most 8 offsets are ever in view.
            let map = core::slice::from_raw_parts_mut(segments, cols as usize * rows as usize);
            let held = max_segments.min(crate::qp_map::MAX_SEGMENTS) as usize;
            let seg_qp = core::slice::from_raw_parts_mut(seg_qp, held);
            let used = context
                .pipeline
                .segment_map(&spec, max_segments, map, seg_qp)?;
            count.write(used as u32);
            Ok(())
        })
    }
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
    unsafe {
        with_context(ctx.cast_mut(), |context| {
            if y_left.is_null() || y_right.is_null() {
                return Err(error!(
                    NullPointer,
                    "mroi_get_horizon: output pointer is NULL"
                ));
            }
            let Some((left, right)) = context.pipeline.horizon_line() else {
                return Err(error!(
                    NoHorizon,
                    "the last frame's horizon is unknown (no attitude, NaN in it, or focal_length_px = 0)"
                ));
            };
            y_left.write(left);
            y_right.write(right);
            Ok(())
        })
    }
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
/// the context, valid until the next call on it. With NULL: the last failed call
/// without a context on this thread (`mroi_create`, the `mroi_attitude_from_*`
/// adapters). Never NULL.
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
    use crate::error::ErrorKind;

    #[test]
    fn every_error_kind_has_its_own_status_and_description() {
        let pairs = [
            (MROI_ERROR_NULL_POINTER, ErrorKind::NullPointer),
            (MROI_ERROR_INVALID_ARGUMENT, ErrorKind::InvalidArgument),
            (MROI_ERROR_STRUCT_SIZE, ErrorKind::StructSize),
            (MROI_ERROR_UNSUPPORTED, ErrorKind::Unsupported),
            (MROI_ERROR_FRAME_MISMATCH, ErrorKind::FrameMismatch),
            (MROI_ERROR_BAD_STRIDE, ErrorKind::BadStride),
            (MROI_ERROR_CAPACITY, ErrorKind::Capacity),
            (MROI_ERROR_NO_HORIZON, ErrorKind::NoHorizon),
            (MROI_ERROR_POISONED, ErrorKind::Poisoned),
            (MROI_ERROR_INTERNAL, ErrorKind::Internal),
            (MROI_ERROR_OUT_OF_MEMORY, ErrorKind::OutOfMemory),
            (MROI_ERROR_MODEL, ErrorKind::Model),
            (MROI_ERROR_BACKEND, ErrorKind::Backend),
        ];
        let mut seen = vec![MROI_OK];
        for (c, kind) in pairs {
            assert_eq!(status_of(kind), c);
            assert!(c < 0 && !seen.contains(&c), "{kind:?}");
            seen.push(c);
            // Every code has its own description.
            let text = unsafe { core::ffi::CStr::from_ptr(mroi_status_str(c)) };
            assert_ne!(text.to_str().unwrap(), "unknown status");
        }
        let text = unsafe { core::ffi::CStr::from_ptr(mroi_status_str(MROI_OK)) };
        assert_eq!(text.to_str().unwrap(), "success");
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
