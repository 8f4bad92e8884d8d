//! Link settings for the shared library: a soname of `libmaritime_roi.so.0` and a
//! version script that exports the `mroi_*` C symbols only.

fn main() {
    let manifest_dir = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    println!("cargo:rerun-if-changed=maritime_roi.map");
    if target_os == "linux" || target_os == "android" {
        let major = std::env::var("CARGO_PKG_VERSION_MAJOR").expect("cargo sets the version");
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libmaritime_roi.so.{major}");
        println!(
            "cargo:rustc-cdylib-link-arg=-Wl,--version-script={manifest_dir}/maritime_roi.map"
        );
    }
}
