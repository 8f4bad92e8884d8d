//! Link settings for the shared library: a soname of `libmaritime_roi.so.MAJOR` and a
//! version script that exports the `mroi_*` C symbols only. Also leaves the soname
//! link `libmaritime_roi.so.MAJOR -> libmaritime_roi.so` beside the built library, so
//! that programs linked against `target/<profile>` run with just `LD_LIBRARY_PATH`
//! or an rpath pointing there.

use std::path::Path;

fn main() {
    let manifest_dir = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    println!("cargo:rerun-if-changed=maritime_roi.map");
    println!("cargo:rerun-if-changed=build.rs");
    if target_os != "linux" && target_os != "android" {
        return;
    }
    let major = std::env::var("CARGO_PKG_VERSION_MAJOR").expect("cargo sets the version");
    println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libmaritime_roi.so.{major}");
    println!("cargo:rustc-cdylib-link-arg=-Wl,--version-script={manifest_dir}/maritime_roi.map");

    // OUT_DIR is <profile dir>/build/<package>-<hash>/out.
    let out_dir = std::env::var("OUT_DIR").expect("cargo sets OUT_DIR");
    if let Some(profile_dir) = Path::new(&out_dir).ancestors().nth(3) {
        let link = profile_dir.join(format!("libmaritime_roi.so.{major}"));
        if std::fs::symlink_metadata(&link).is_err() {
            #[cfg(unix)]
            let _ = std::os::unix::fs::symlink("libmaritime_roi.so", &link);
        }
    }
}
