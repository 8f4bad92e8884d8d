//! The autoencoder: the model contract, its parsing and checks ([`network`]), the
//! allocation-free executor ([`executor`]), the error map's arithmetic shared with the
//! backend path ([`error_map`]), and, with the `model-export` feature (tests, tools), an
//! ONNX writer for the paper's architecture with random weights (`export`).

pub mod error_map;
pub mod executor;
#[cfg(feature = "model-export")]
pub mod export;
mod int8;
pub mod network;
pub mod onnx;
mod parse;

pub use executor::{Arithmetic, Executor, Input, Output};
pub use network::{ModelInfo, Network};

use crate::config::{Config, Layout, ModelSource};
use crate::error;
use crate::error::Result;

/// The built-in default model (`models/default-int8.onnx`, the int8 quantization of
/// `models/default.onnx`; see their card in `models/README.md`), used when the
/// configuration names none; re-targeted at create to the analysis resolution in force.
pub const BUILT_IN_MODEL: &[u8] = include_bytes!("../../models/default-int8.onnx");

/// A model read and checked at create.
pub struct LoadedModel {
    /// What its metadata declares.
    pub info: ModelInfo,
    /// The layers for the CPU executor (`None` with a backend hook, which may run graphs
    /// outside the executor's family).
    pub network: Option<Network>,
    /// The file's bytes (for the backend's `init`).
    pub bytes: Vec<u8>,
}

/// Multiple that the built-in model's input size is rounded up to: the stride of its
/// encoder (six stride-2 convolutions), so that every layer's size is even and the
/// decoder restores it without the `output_padding` that no training crop had.
pub const SIZE_MULTIPLE: usize = 64;

/// The analysis size rounded up to [`SIZE_MULTIPLE`]: the size the built-in model is
/// re-targeted to; the autoencoder pads its frames to it (the edge pixels repeated) and
/// crops the error map back.
pub fn padded_size(width: usize, height: usize) -> (usize, usize) {
    let round_up = |n: usize| n.div_ceil(SIZE_MULTIPLE) * SIZE_MULTIPLE;
    (round_up(width), round_up(height))
}

/// Reads, parses and checks the configured model: its metadata must match the
/// configuration (history, analysis resolution) and itself (1 channel is `luma`, 3 are
/// `rgb`, which the ingest then feeds from any pixel format); for the CPU executor, the
/// graph must be one the executor runs, with the contract's output shape.
pub fn load(config: &Config, layout: &Layout, for_backend: bool) -> Result<LoadedModel> {
    let mut bytes: std::borrow::Cow<'_, [u8]> = match &config.model {
        Some(ModelSource::Bytes(bytes)) => bytes.as_slice().into(),
        Some(ModelSource::Path(path)) => std::fs::read(path)
            .map_err(|e| error!(Model, "cannot read model {}: {e}", path.display()))?
            .into(),
        None => BUILT_IN_MODEL.into(),
    };
    let padded = padded_size(layout.analysis_width, layout.analysis_height);
    let analysis = (layout.analysis_width, layout.analysis_height);
    let declared = network::metadata(&network::decode(&bytes)?)?;
    let declared_size = (declared.width, declared.height);
    // The executor's family does not depend on the size, so every model (the built-in
    // one, a file) runs on the CPU re-targeted to the padded size: one file serves every
    // analysis resolution, and the same file gives the same rectangles however it is
    // passed. A backend takes a model declared for the analysis size itself as it is
    // (it may run graphs outside that family, its engine built for those shapes).
    let as_declared = declared_size == padded || (for_backend && declared_size == analysis);
    if !as_declared {
        match network::retargeted_bytes(&bytes, padded.0, padded.1) {
            Ok(Some(resized)) => bytes = resized.into(),
            Ok(None) => {}
            Err(e) => {
                return Err(error!(
                    Model,
                    "the model takes {}x{} frames, the analysis resolution is {}x{} ({}x{} / \
                     downscale {}; a model of {}x{} takes it padded), and the model cannot \
                     be re-targeted to it: {}",
                    declared.width,
                    declared.height,
                    layout.analysis_width,
                    layout.analysis_height,
                    config.width,
                    config.height,
                    layout.downscale,
                    padded.0,
                    padded.1,
                    e
                ))
            }
        }
    }
    let proto = network::decode(&bytes)?;
    let info = &network::metadata(&proto)?;
    let color = if info.channels == 3 { "rgb" } else { "luma" };
    if info.color != color {
        return Err(error!(
            Model,
            "the model declares {} channels and colour {:?}; {} channels are {color:?}",
            info.channels,
            info.color,
            info.channels
        ));
    }
    if info.history != config.history as usize {
        return Err(error!(
            Model,
            "the model was trained on {} frames of history, the config's history is {}",
            info.history,
            config.history
        ));
    }
    if for_backend {
        return Ok(LoadedModel {
            info: info.clone(),
            network: None,
            bytes: bytes.into_owned(),
        });
    }
    let network = Network::parse(&proto)?;
    Ok(LoadedModel {
        info: info.clone(),
        network: Some(network),
        bytes: bytes.into_owned(),
    })
}
