//! The autoencoder: the model contract, its parsing and checks ([`network`]), the
//! allocation-free executor ([`executor`]), and an ONNX writer for the paper's
//! architecture with random weights ([`export`]).

pub mod executor;
pub mod export;
pub mod network;

pub use executor::{Executor, Input, Output};
pub use network::{ModelInfo, Network};
