//! Tools around maritime-roi: a synthetic clip generator, labelled sequences composited
//! from real pixels, Y4M and attitude-CSV I/O, and the paper's metric. The `mroi` binary puts them on the command line.

pub mod attitude_csv;
pub mod bench;
pub mod clip;
pub mod composite;
pub mod dataset;
pub mod encode_bench;
pub mod eval;
pub mod figures;
pub mod metric;
pub mod model_bench;
pub mod plot;
pub mod predictions;
pub mod results;
pub mod synth;
pub mod y4m;
