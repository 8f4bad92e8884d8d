//! # maritime-roi
//!
//! Region-of-interest proposals for maritime drone video, after Kiefer & Zell, "Fast
//! Region of Interest Proposals on Maritime UAVs": for every frame, the few rectangles
//! that most probably hold something other than water, so that a region-of-interest
//! encoder can spend a thin radio link on them.
//!
//! The crate is a C library first (`libmaritime_roi.so`, see [`ffi`] and
//! `include/maritime_roi.h`) over a safe Rust core ([`Pipeline`], [`Config`],
//! [`Error`], [`Backend`]). The boundary is one-way: only [`ffi`] knows C types, raw C
//! pointers and the C calling convention, and no other module imports it. One module per stage of
//! the data flow:
//!
//! | stage | module |
//! |---|---|
//! | C API: checks, status codes, panics | [`ffi`] |
//! | errors that never allocate | [`error`] |
//! | configuration | [`config`] |
//! | the attitude stream and what aircraft send | [`attitude`] |
//! | the CPU's vector level | [`cpu`] |
//! | frame ingest and downscale | [`ingest`] |
//! | camera-motion compensation | [`motion`] |
//! | detectors (error maps) | [`detector`] |
//! | frame momentum | [`momentum`] |
//! | horizon cutter | [`horizon`] |
//! | local noise remover | [`denoise`] |
//! | grid and select | [`grid`] |
//! | merge and align | [`merge`] |
//! | QP-offset map for encoders | [`qp_map`] |
//! | the autoencoder's model and executor | [`model`] |
//! | the GPU backend | [`backend`] |
//! | four-lane SIMD (SSE2, NEON) with a portable fallback | [`simd`] |
//! | fast log2 and exp2 | [`fastmath`] |
//! | the helper threads that share a frame's work | `threads` |
//! | the whole frame | [`pipeline`] |
//!
//! Everything a frame needs is reserved when the pipeline is created; pushing frames and
//! reading rectangles never allocates (see `tests/no_alloc.rs`).

// Errors carry their message in a fixed buffer so that failing never allocates; the
// large `Err` variant is the price, paid only on the error path.
#![allow(clippy::result_large_err)]

/// cbindgen:ignore
pub mod attitude;
/// cbindgen:ignore
mod backend;
/// cbindgen:ignore
mod color;
/// cbindgen:ignore
mod config;
/// cbindgen:ignore
mod cpu;
/// cbindgen:ignore
mod denoise;
/// cbindgen:ignore
mod detector;
/// cbindgen:ignore
mod error;
/// cbindgen:ignore
mod fastmath;
pub mod ffi;
/// cbindgen:ignore
mod grid;
/// cbindgen:ignore
mod horizon;
/// cbindgen:ignore
mod ingest;
/// cbindgen:ignore
mod merge;
/// cbindgen:ignore
pub mod model;
/// cbindgen:ignore
mod momentum;
/// cbindgen:ignore
mod motion;
/// cbindgen:ignore
mod pipeline;
/// cbindgen:ignore
mod qp_map;
/// cbindgen:ignore
mod simd;
/// cbindgen:ignore
mod threads;

pub use backend::{Backend, ElementType, Tensor, TensorDesc, TensorMut};
pub use config::{ColorContrast, LocalContrast, Motion, Simd};
pub use config::{Config, DetectorKind, Layout, ModelSource, PixelFormat};
pub use cpu::CpuLevel;
pub use error::{Error, ErrorKind, Result};
pub use horizon::{Attitude, Horizon};
pub use ingest::FrameView;
pub use merge::Rect;
pub use motion::MotionEstimator;
pub use pipeline::{Pipeline, Stage, StageTimes};
pub use qp_map::{QpMapSpec, MAX_BLOCK_PX, MAX_QP_OFFSET};
