//! The committed C header equals a fresh cbindgen run, exports only `mroi_`/`MROI_`
//! names, and compiles as strict C99 and as C++.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn generate() -> String {
    let config =
        cbindgen::Config::from_file(root().join("cbindgen.toml")).expect("cbindgen.toml parses");
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_crate(root())
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header")
        .write(&mut out);
    String::from_utf8(out).expect("header is UTF-8")
}

#[test]
fn committed_header_is_fresh() {
    let path = root().join("include/maritime_roi.h");
    let fresh = generate();
    if std::env::var_os("MROI_BLESS").is_some() {
        std::fs::write(&path, &fresh).unwrap();
    }
    let committed = std::fs::read_to_string(&path).expect("include/maritime_roi.h exists");
    assert!(
        committed == fresh,
        "include/maritime_roi.h is stale: run `MROI_BLESS=1 cargo test --test header` \
         or `cbindgen --config cbindgen.toml --crate maritime-roi --output include/maritime_roi.h`"
    );
}

#[test]
fn header_exports_only_prefixed_names() {
    let header = std::fs::read_to_string(root().join("include/maritime_roi.h")).unwrap();
    for line in header.lines() {
        let names: Vec<&str> = if let Some(rest) = line.strip_prefix("#define ") {
            vec![rest.split_whitespace().next().unwrap()]
        } else if let Some(rest) = line.strip_prefix("typedef ") {
            vec![rest.trim_end_matches(';').rsplit(' ').next().unwrap()]
        } else if line.contains('(')
            && !line.starts_with(' ')
            && !line.starts_with('#')
            && !line.starts_with(" *")
            && !line.starts_with("/*")
        {
            let before = line.split('(').next().unwrap();
            vec![before.rsplit([' ', '*']).next().unwrap()]
        } else {
            continue;
        };
        for name in names {
            if name.is_empty() || name == "{" || name == "MARITIME_ROI_H" {
                continue;
            }
            let lower = name.to_ascii_lowercase();
            assert!(
                lower.starts_with("mroi_"),
                "header exports `{name}` without the mroi_ prefix: {line}"
            );
        }
    }
}

fn compile(compiler: &str, args: &[&str], source: &Path) {
    let include = root().join("include");
    let output = Command::new(compiler)
        .args(args)
        .arg("-I")
        .arg(&include)
        .arg("-fsyntax-only")
        .arg(source)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {compiler}: {e}"));
    assert!(
        output.status.success(),
        "{compiler} rejected the header:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn header_compiles_as_strict_c99_and_cpp() {
    let dir = std::env::temp_dir().join(format!("mroi-header-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let c = dir.join("use.c");
    std::fs::write(
        &c,
        "#include <maritime_roi.h>\nint main(void) { mroi_config cfg; mroi_config_default(&cfg); return (int)cfg.width == 0; }\n",
    )
    .unwrap();
    compile(
        "gcc",
        &["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"],
        &c,
    );
    let cpp = dir.join("use.cpp");
    std::fs::copy(&c, &cpp).unwrap();
    compile("g++", &["-Wall", "-Wextra", "-Werror"], &cpp);
    std::fs::remove_dir_all(&dir).ok();
}
