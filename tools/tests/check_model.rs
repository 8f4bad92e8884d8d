//! `mroi check-model`'s check: the shipped models pass it, within its tolerances, on
//! both of the executor's paths for the int8 file; a file that is not ONNX, and one that
//! breaks the model contract, are refused with the reason.

use maritime_roi::model::export::{onnx_bytes, Architecture};
use mroi_tools::model_bench::{check_file, FLOAT_TOLERANCE, INT8_TOLERANCE};
use std::path::{Path, PathBuf};

fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name)
}

/// `bytes` written to a file of this test's own.
fn file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = std::env::temp_dir().join(format!("mroi-check-model-{}-{name}", std::process::id()));
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn the_shipped_models_pass_on_every_path() {
    let f32 = check_file(&model("default.onnx")).unwrap();
    assert!(!f32.quantized && f32.int8_distance.is_none());
    assert!(
        f32.float_distance <= FLOAT_TOLERANCE,
        "{}",
        f32.float_distance
    );
    let int8 = check_file(&model("default-int8.onnx")).unwrap();
    assert!(int8.quantized);
    assert!(
        int8.float_distance <= FLOAT_TOLERANCE,
        "{}",
        int8.float_distance
    );
    let integer = int8
        .int8_distance
        .expect("the int8 file runs on the integer path");
    assert!(integer <= INT8_TOLERANCE, "{integer}");
}

#[test]
fn a_file_that_is_not_a_model_of_the_contract_is_refused() {
    let garbage = file("garbage.onnx", b"\xff\xff\xff\xff not protobuf");
    let error = check_file(&garbage).err().expect("refused");
    assert!(error.contains("not a valid ONNX model"), "{error}");
    // A model of the family whose metadata declares no history.
    let bytes = onnx_bytes(&Architecture::base(96, 54));
    let mut proto = maritime_roi::model::network::decode(&bytes).unwrap();
    for prop in &mut proto.metadata_props {
        if prop.key == "mroi.history" {
            prop.value = "0".into();
        }
    }
    let wrong = file("no-history.onnx", &prost::Message::encode_to_vec(&proto));
    let error = check_file(&wrong).err().expect("refused");
    assert!(error.contains("history 0"), "{error}");
    std::fs::remove_file(garbage).ok();
    std::fs::remove_file(wrong).ok();
}
