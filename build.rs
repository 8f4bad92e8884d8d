//! Kernel selection and link settings. Link settings for the shared library: a soname of `libmaritime_roi.so.MAJOR`. Also
//! leaves the soname link `libmaritime_roi.so.MAJOR -> libmaritime_roi.so` beside the
//! built library, so that programs linked against `target/<profile>` run with just
//! `LD_LIBRARY_PATH` or an rpath pointing there.
//!
//! What the library exports needs no version script of ours: for a cdylib, rustc itself
//! hands the linker an (anonymous) version script that exports the crate's
//! `#[no_mangle] extern "C"` functions, the `mroi_*` C API, and makes everything else
//! local. A second script is not only redundant: GNU ld (BFD), the linker of the
//! Jetson's and most vendors' toolchains, refuses to combine it with rustc's ("anonymous
//! version tag cannot be combined with other version tags"). `tests/c_examples.rs`
//! checks the exported symbols and the soname.

use std::path::Path;

fn main() {
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    println!("cargo:rerun-if-changed=build.rs");
    // The one place that decides which kernels the build has (see src/cpu.rs): the
    // x86-64 ones (SSE2, AVX2, AVX-512) or the aarch64 ones (NEON), unless the
    // `portable` feature is on.
    println!("cargo::rustc-check-cfg=cfg(x86_kernels)");
    println!("cargo::rustc-check-cfg=cfg(neon_kernels)");
    let target_arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    if std::env::var_os("CARGO_FEATURE_PORTABLE").is_none() {
        match target_arch.as_str() {
            "x86_64" => println!("cargo:rustc-cfg=x86_kernels"),
            "aarch64" => println!("cargo:rustc-cfg=neon_kernels"),
            _ => {}
        }
    }
    if target_os != "linux" && target_os != "android" {
        return;
    }
    let major = std::env::var("CARGO_PKG_VERSION_MAJOR").expect("cargo sets the version");
    println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libmaritime_roi.so.{major}");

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
