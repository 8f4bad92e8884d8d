//! `mroi model-bench`: the autoencoder's run time at given sizes for the library's
//! executor (frames in, error map out) and for tract's own plan (`run` on a float
//! tensor) on the same ONNX file, medians after warm-up; and `mroi export-model`, which
//! writes the base architecture with random weights for other runtimes to time.

use maritime_roi::model::network::decode;
#[cfg(feature = "tract")]
use maritime_roi::model::{
    export::{onnx_bytes, Architecture},
    network::{tract_plan, tract_run},
};
use maritime_roi::model::{Executor, Input, Network, Output};
use std::time::Instant;

fn median(mut samples: Vec<f64>) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

/// What [`time`] measures.
#[cfg(feature = "tract")]
pub struct Timing {
    /// Ours on the caller's thread, ms.
    pub ours: f64,
    /// Ours on 2 threads, ms.
    pub ours_2: f64,
    /// tract's plan, ms.
    pub tract: f64,
    /// Multiply-adds per run.
    pub macs: usize,
    /// Whether ours ran the integer path (a QDQ int8 model).
    pub int8: bool,
}

/// Milliseconds per run of ours (1 and 2 threads) and of tract's plan, for `model`
/// (ONNX bytes of the executor's family, re-targeted to `width x height` as the
/// built-in model is) or, with `None`, the base architecture with random weights.
#[cfg(feature = "tract")]
pub fn time(
    width: usize,
    height: usize,
    decoder_kernel: usize,
    runs: usize,
    model: Option<&[u8]>,
) -> Result<Timing, String> {
    let proto = match model {
        Some(bytes) => {
            let mut proto = decode(bytes).map_err(|e| e.to_string())?;
            maritime_roi::model::network::retarget(&mut proto, width, height)
                .map_err(|e| e.to_string())?;
            proto
        }
        None => {
            let mut arch = Architecture::base(width, height);
            arch.decoder_kernel = decoder_kernel;
            decode(&onnx_bytes(&arch)).map_err(|e| e.to_string())?
        }
    };
    let network = Network::parse(&proto).map_err(|e| e.to_string())?;
    let history = network.info.history * network.info.channels;
    let macs = network.macs();
    let (plan, _) = tract_plan(&proto, &network.info).map_err(|e| e.to_string())?;
    let network_info = network.info.clone();
    let pixels = width * height;
    let frames: Vec<Vec<u8>> = (0..=history)
        .map(|f| {
            (0..pixels)
                .map(|i| ((i * 13 + f * 7) % 256) as u8)
                .collect()
        })
        .collect();
    let refs: Vec<&[u8]> = frames[..history].iter().map(|f| f.as_slice()).collect();
    let mut error = vec![0.0f32; pixels];
    let mut ours = [0.0f64; 2];
    let mut int8 = false;
    for (slot, threads) in ours.iter_mut().zip([1, 2]) {
        let network = Network::parse(&proto).map_err(|e| e.to_string())?;
        let mut executor = Executor::with_threads(network, threads).map_err(|e| e.to_string())?;
        int8 = executor.runs_int8();
        let mut samples = Vec::new();
        for i in 0..runs + 2 {
            let start = Instant::now();
            executor.run(
                Input::Frames(&refs),
                Output::Error {
                    target: &frames[history],
                    error: &mut error,
                    log_scale: None,
                },
            );
            if i >= 2 {
                samples.push(start.elapsed().as_secs_f64() * 1e3);
            }
        }
        *slot = median(samples);
    }
    let input: Vec<f32> = frames[..history]
        .iter()
        .flatten()
        .map(|&v| v as f32 / 255.0)
        .collect();
    let mut theirs = Vec::new();
    for i in 0..runs + 2 {
        let start = Instant::now();
        let out = tract_run(&plan, &network_info, &input).map_err(|e| e.to_string())?;
        std::hint::black_box(out);
        if i >= 2 {
            theirs.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(Timing {
        ours: ours[0],
        ours_2: ours[1],
        tract: median(theirs),
        macs,
        int8,
    })
}

unsafe extern "C" fn noop_init(
    _: *mut core::ffi::c_void,
    _: *const maritime_roi::ffi::mroi_tensor_desc,
    _: *const maritime_roi::ffi::mroi_tensor_desc,
    _: *const u8,
    _: usize,
) -> i32 {
    0
}

unsafe extern "C" fn noop_infer(
    _: *mut core::ffi::c_void,
    _: *const core::ffi::c_void,
    _: *mut core::ffi::c_void,
) -> i32 {
    0
}

/// Milliseconds per frame of the backend path's own work (ingest, packing the input
/// tensor, the error map from the output tensor, and the post-processing) with a hook
/// whose `infer` does nothing, for `width x height` 4:2:0 input frames and `model`'s
/// tensors (`None`: the built-in model's).
pub fn hook_overhead(
    width: u32,
    height: u32,
    element_type: maritime_roi::ElementType,
    simd: maritime_roi::Simd,
    model: Option<Vec<u8>>,
    runs: usize,
) -> Result<f64, String> {
    use maritime_roi::{Config, DetectorKind, FrameView, Pipeline, PixelFormat};
    let mut config = Config::new(width, height, PixelFormat::I420);
    config.simd = simd;
    // The built-in model's tensors (its output has the scale plane too), or `model`'s.
    config.detector = DetectorKind::Autoencoder;
    config.model = model.map(maritime_roi::ModelSource::Bytes);
    // The C API's own wrapper of a vendor's hook, with functions that do nothing.
    let hook = maritime_roi::ffi::mroi_backend {
        struct_size: core::mem::size_of::<maritime_roi::ffi::mroi_backend>() as u32,
        element_type: match element_type {
            maritime_roi::ElementType::F32 => maritime_roi::ffi::MROI_TENSOR_F32,
            maritime_roi::ElementType::F16 => maritime_roi::ffi::MROI_TENSOR_F16,
        },
        user_data: core::ptr::null_mut(),
        init: Some(noop_init),
        infer: Some(noop_infer),
        destroy: None,
    };
    // SAFETY: the hook's functions ignore their arguments.
    let backend = unsafe { maritime_roi::ffi::CBackend::new(&hook) }.map_err(|e| e.to_string())?;
    let mut pipeline =
        Pipeline::with_backend(&config, Some(Box::new(backend))).map_err(|e| e.to_string())?;
    let frames = crate::bench::frames(width, height, 6, false);
    let mut samples = Vec::new();
    for i in 0..runs + 6 {
        let view = FrameView::packed(PixelFormat::I420, width, height, &frames[i % frames.len()])
            .ok_or("frame size")?;
        let start = Instant::now();
        pipeline
            .push_frame(&view, None)
            .map_err(|e| e.to_string())?;
        if i >= 6 {
            samples.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(median(samples))
}

/// `mroi model-run`: runs an ONNX model file in the library's executor on a raw
/// little-endian f32 `[n*C, H, W]` input file and writes the `[C, H, W]` prediction the
/// same way, after the checks `mroi_create` makes (contract metadata, the executor's
/// family, the output shape). Returns the model's (history, channels, width, height).
pub fn run_file(
    model: &std::path::Path,
    input: &std::path::Path,
    output: &std::path::Path,
) -> Result<(usize, usize, usize, usize), String> {
    let bytes =
        std::fs::read(model).map_err(|e| format!("cannot read {}: {e}", model.display()))?;
    let proto = decode(&bytes).map_err(|e| e.to_string())?;
    let network = Network::parse(&proto).map_err(|e| e.to_string())?;
    let info = network.info.clone();
    let (n, c, w, h) = (info.history, info.channels, info.width, info.height);
    let raw = std::fs::read(input).map_err(|e| format!("cannot read {}: {e}", input.display()))?;
    if raw.len() != n * c * h * w * 4 {
        return Err(format!(
            "{}: {} bytes, expected {} (f32 [{}, {h}, {w}])",
            input.display(),
            raw.len(),
            n * c * h * w * 4,
            n * c
        ));
    }
    let values: Vec<f32> = raw
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let mut executor = Executor::new(network).map_err(|e| e.to_string())?;
    let mut prediction = vec![0.0f32; info.output_channels() * h * w];
    executor.run(Input::Tensor(&values), Output::Tensor(&mut prediction));
    let out: Vec<u8> = prediction.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(output, out).map_err(|e| format!("cannot write {}: {e}", output.display()))?;
    Ok((n, c, w, h))
}

#[cfg(feature = "tract")]
/// What [`check_file`] found: the model's contract and how far the executor is from
/// tract's plan on the same input.
pub struct Check {
    /// What the model declares.
    pub info: maritime_roi::model::ModelInfo,
    /// The executor's layers.
    pub layers: usize,
    /// Whether the file is an int8 QDQ graph (its activations rounded to int8 grids).
    pub quantized: bool,
    /// Relative L2 distance of the executor's float path from tract's output.
    pub float_distance: f64,
    /// The same for the integer path, where the executor runs the model on it.
    pub int8_distance: Option<f64>,
}

/// Largest relative L2 distance from tract that [`check_file`] accepts for the float
/// path (the executor sums in another order; measured below 1e-6 across the family,
/// QDQ graphs included, in `tests/autoencoder.rs`).
#[cfg(feature = "tract")]
pub const FLOAT_TOLERANCE: f64 = 1e-5;

/// The same for the integer path, whose sums may land one int8 step from the float
/// graph's (measured below 1e-2 in `tests/autoencoder.rs`).
#[cfg(feature = "tract")]
pub const INT8_TOLERANCE: f64 = 1e-2;

/// `mroi check-model`: what `mroi_create` checks (the contract's metadata, the
/// executor's family, the output shape), then tract's load, type-check and optimisation
/// of the same file for the contract's input shape, and both run on one deterministic
/// input in [0, 1): the executor's float path (and its integer path, for an int8 model
/// that runs on it) must agree with tract to [`FLOAT_TOLERANCE`] ([`INT8_TOLERANCE`]).
#[cfg(feature = "tract")]
pub fn check_file(model: &std::path::Path) -> Result<Check, String> {
    use maritime_roi::model::Arithmetic;
    let bytes =
        std::fs::read(model).map_err(|e| format!("cannot read {}: {e}", model.display()))?;
    let proto = decode(&bytes).map_err(|e| e.to_string())?;
    let network = Network::parse(&proto).map_err(|e| e.to_string())?;
    let info = network.info.clone();
    let (plan, shape) = tract_plan(&proto, &info).map_err(|e| e.to_string())?;
    let expected = [1, info.output_channels(), info.height, info.width];
    if shape != expected {
        return Err(format!(
            "tract infers an output of {shape:?}, the contract needs {expected:?}"
        ));
    }
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let input: Vec<f32> = (0..info.history * info.channels * info.height * info.width)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect();
    let reference = tract_run(&plan, &info, &input).map_err(|e| e.to_string())?;
    let quantized = network.quantize_input.is_some();
    let layers = network.layers.len();
    let distance = |arithmetic: Arithmetic| -> Result<(bool, f64), String> {
        let network = Network::parse(&proto).map_err(|e| e.to_string())?;
        let mut executor = Executor::build(network, 1, arithmetic).map_err(|e| e.to_string())?;
        let mut ours = vec![f32::NAN; reference.len()];
        executor.run(Input::Tensor(&input), Output::Tensor(&mut ours));
        let diff: f64 = ours
            .iter()
            .zip(&reference)
            .map(|(a, b)| (f64::from(*a) - f64::from(*b)).powi(2))
            .sum();
        let norm: f64 = reference.iter().map(|b| f64::from(*b).powi(2)).sum();
        Ok((executor.runs_int8(), (diff / norm.max(1e-30)).sqrt()))
    };
    let (_, float_distance) = distance(Arithmetic::Float)?;
    let (runs_int8, auto_distance) = distance(Arithmetic::Auto)?;
    let int8_distance = runs_int8.then_some(auto_distance);
    // NaN (a non-finite output) fails too.
    let within = |distance: f64, tolerance: f64| distance.is_finite() && distance <= tolerance;
    if !within(float_distance, FLOAT_TOLERANCE) {
        return Err(format!(
            "the executor's float path is {float_distance:e} (relative L2) from tract's output, \
             more than {FLOAT_TOLERANCE:e}"
        ));
    }
    if let Some(d) = int8_distance.filter(|d| !within(*d, INT8_TOLERANCE)) {
        return Err(format!(
            "the executor's integer path is {d:e} (relative L2) from tract's output, \
             more than {INT8_TOLERANCE:e}"
        ));
    }
    Ok(Check {
        info,
        layers,
        quantized,
        float_distance,
        int8_distance,
    })
}
