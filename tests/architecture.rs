//! The crate's shape, checked: the C boundary is one-way (only `src/ffi/` knows C
//! types, raw C pointers and `extern "C"`), the modules of `src/` import each other
//! without a loop, the safe Rust API's pipeline can move between threads, and the
//! library firmware links depends on no inference engine.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(rust_files(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            files.push(path);
        }
    }
    files.sort();
    files
}

#[test]
fn only_the_ffi_module_names_c_types_pointers_or_extern_c() {
    let ffi = src().join("ffi");
    let mut offenders = Vec::new();
    for file in rust_files(&src()) {
        if file.starts_with(&ffi) {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        for (number, line) in text.lines().enumerate() {
            for word in ["mroi_", "c_void", "extern \"C\""] {
                if line.contains(word) {
                    offenders.push(format!("{}:{}: {line}", file.display(), number + 1));
                }
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "C names outside src/ffi/:\n{}",
        offenders.join("\n")
    );
}

/// The top-level module a file of `src/` belongs to (`model` for `src/model/network.rs`).
fn module_of(file: &Path) -> Option<String> {
    let relative = file.strip_prefix(src()).unwrap();
    let first = relative
        .components()
        .next()?
        .as_os_str()
        .to_str()?
        .to_string();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib").then_some(name)
}

/// The top-level modules that `text` names through `crate::` outside comments.
fn references(text: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap();
        let mut rest = code;
        while let Some(at) = rest.find("crate::") {
            rest = &rest[at + "crate::".len()..];
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            // `crate::{a, b}` and `crate::error!` (the macro) are handled as their names.
            if !name.is_empty() && name.chars().next().unwrap().is_ascii_lowercase() {
                names.insert(name);
            }
        }
    }
    names
}

#[test]
fn the_modules_import_each_other_without_a_loop() {
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in rust_files(&src()) {
        let Some(module) = module_of(&file) else {
            continue;
        };
        let text = std::fs::read_to_string(&file).unwrap();
        // The unit tests of a module may use anything.
        let code = text.split("#[cfg(test)]\nmod tests").next().unwrap();
        let entry = edges.entry(module.clone()).or_default();
        entry.extend(references(code).into_iter().filter(|m| *m != module));
    }
    assert!(edges.contains_key("ffi") && edges.contains_key("pipeline"));
    // Depth-first search for a back edge, reporting the loop.
    fn visit(
        node: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(start) = path.iter().position(|n| n == node) {
            let mut cycle = path[start..].to_vec();
            cycle.push(node.to_string());
            return Some(cycle);
        }
        if done.contains(node) {
            return None;
        }
        path.push(node.to_string());
        for next in edges.get(node).into_iter().flatten() {
            if let Some(cycle) = visit(next, edges, path, done) {
                return Some(cycle);
            }
        }
        path.pop();
        done.insert(node.to_string());
        None
    }
    let mut done = BTreeSet::new();
    for node in edges.keys() {
        if let Some(cycle) = visit(node, &edges, &mut Vec::new(), &mut done) {
            panic!(
                "import loop among the modules of src/: {}",
                cycle.join(" -> ")
            );
        }
    }
    // Nothing in the core imports the C API.
    for (module, imports) in &edges {
        assert!(
            module == "ffi" || !imports.contains("ffi"),
            "{module} imports ffi"
        );
    }
}

#[test]
fn a_pipeline_can_move_to_another_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<maritime_roi::Pipeline>();
    // And it does: created here, fed there.
    let config = maritime_roi::Config::new(96, 54, maritime_roi::PixelFormat::Gray8);
    let mut pipeline = maritime_roi::Pipeline::new(&config).unwrap();
    let pushed = std::thread::spawn(move || {
        let frame = vec![90u8; 96 * 54];
        let view =
            maritime_roi::FrameView::packed(maritime_roi::PixelFormat::Gray8, 96, 54, &frame)
                .unwrap();
        pipeline.push_frame(&view, None).unwrap();
        pipeline.frames_pushed()
    })
    .join()
    .unwrap();
    assert_eq!(pushed, 1);
}

#[test]
fn the_shipped_library_depends_on_no_inference_engine() {
    // What a firmware build of the library compiles and links (normal dependencies, no
    // feature): tract is the tests' and tools' reference, behind the `tract` feature.
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    let out = std::process::Command::new(env!("CARGO"))
        .args([
            "tree",
            "--locked",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .args(["-p", "maritime-roi", "--manifest-path"])
        .arg(&manifest)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tree = String::from_utf8(out.stdout).unwrap();
    let crates: BTreeSet<&str> = tree
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .collect();
    for engine in [
        "tract-onnx",
        "tract-core",
        "tract-linalg",
        "ndarray",
        "onnxruntime",
    ] {
        assert!(!crates.contains(engine), "{engine} in:\n{tree}");
    }
    for needed in ["maritime-roi", "nalgebra", "half", "prost"] {
        assert!(crates.contains(needed), "{needed} not in:\n{tree}");
    }
}
