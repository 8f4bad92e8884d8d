//! Builds the C demo and the C++ example with -Wall -Wextra -Werror against the
//! library cargo just built, and runs them: the demo on a Y4M clip with a moving object
//! and an attitude CSV, the C++ example on its own frames. Checks what the shared
//! library exports, and installs it into a temporary prefix (`make install`) to build
//! the examples against the installed copy with pkg-config and with CMake. Builds the
//! encoder example `roi_encode` against FFmpeg's libraries and reads the QP of every
//! macroblock of its stream back (`qp_dump`).
//!
//! The C and C++ compilers are `$CC` and `$CXX` when set (a cross build runs these tests
//! under qemu with the aarch64 cross compilers), else `cc` and `c++`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The directory holding the `libmaritime_roi.so` built for this test run.
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    // target/<profile>/deps/c_examples-<hash>
    let profile = exe.parent().unwrap().parent().unwrap().to_path_buf();
    assert!(
        profile.join("libmaritime_roi.so").exists(),
        "no libmaritime_roi.so in {}",
        profile.display()
    );
    profile
}

/// The C compiler: `$CC`, else `cc`.
fn c_compiler() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".into())
}

/// A fresh, empty folder under the system's temporary folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mroi-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(command: &mut Command) -> String {
    let output = command
        .output()
        .unwrap_or_else(|e| panic!("cannot run {command:?}: {e}"));
    assert!(
        output.status.success(),
        "{command:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn build(out_dir: &Path) -> (PathBuf, PathBuf) {
    let lib = library_dir();
    let examples = root().join("c_examples");
    run(Command::new("make")
        .arg("-s")
        .arg("-B")
        .arg("-C")
        .arg(&examples)
        .arg(format!("LIBDIR={}", lib.display()))
        .arg(format!("INCLUDE={}", root().join("include").display()))
        .arg(format!("DEMO={}", out_dir.join("demo").display()))
        .arg(format!(
            "EXAMPLE_CPP={}",
            out_dir.join("example_cpp").display()
        ))
        .arg(format!(
            "ROI_ENCODE={}",
            out_dir.join("roi_encode").display()
        ))
        .arg(format!("QP_DUMP={}", out_dir.join("qp_dump").display()))
        .arg(format!(
            "JETSON_V4L2_ROI={}",
            out_dir.join("jetson_v4l2_roi").display()
        ))
        .arg(format!("KLV_ROI={}", out_dir.join("klv_roi").display())));
    (out_dir.join("demo"), out_dir.join("example_cpp"))
}

fn write_y4m(path: &Path, width: u32, height: u32, frames: u32) -> Vec<(u32, u32, u32)> {
    let mut data = format!("YUV4MPEG2 W{width} H{height} F30:1 Ip A1:1 C420jpeg\n").into_bytes();
    let mut boxes = Vec::new();
    for t in 0..frames {
        let (luma, square) = common::sea_luma(width, height, t);
        boxes.push(square);
        data.extend_from_slice(b"FRAME\n");
        data.extend_from_slice(&luma);
        data.extend(std::iter::repeat_n(128u8, (width * height / 2) as usize));
    }
    std::fs::write(path, data).unwrap();
    boxes
}

#[test]
fn c_demo_and_cpp_example_build_and_run() {
    let dir = scratch("c-examples");
    let (demo, example) = build(&dir);

    let out = run(&mut Command::new(&example));
    assert!(out.contains("frame 4: "), "{out}");

    let (w, h, frames) = (384u32, 216u32, 8u32);
    let clip = dir.join("clip.y4m");
    let boxes = write_y4m(&clip, w, h, frames);
    let csv = dir.join("attitude.csv");
    let mut lines = String::from("altitude_m,pitch_rad,roll_rad,yaw_rad\n");
    for t in 0..frames {
        // Every other frame has an unknown attitude (empty fields).
        lines += if t % 2 == 0 {
            "20,-0.8,0.0,nan\n"
        } else {
            ",,,\n"
        };
    }
    std::fs::write(&csv, lines).unwrap();
    let rois = dir.join("rois.jsonl");
    let overlay = dir.join("overlay.y4m");
    run(Command::new(&demo)
        .arg(&clip)
        .args([
            "--attitude",
            csv.to_str().unwrap(),
            "--focal",
            "300",
            "--detector",
            "frame_diff",
        ])
        .args([
            "--out",
            rois.to_str().unwrap(),
            "--overlay",
            overlay.to_str().unwrap(),
        ]));
    let text = std::fs::read_to_string(&rois).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), frames as usize);
    assert!(
        lines[0].contains("\"rois\":[]"),
        "first frame only fills the history: {}",
        lines[0]
    );
    // Frames with an attitude report the horizon, the others do not.
    assert!(lines[2].contains("\"horizon\""), "{}", lines[2]);
    assert!(!lines[3].contains("\"horizon\""), "{}", lines[3]);
    // The last frame's best rectangle is on the moving square.
    let last = lines[frames as usize - 1];
    let first_rect: Vec<i64> = last
        .split("[[")
        .nth(1)
        .unwrap()
        .split(']')
        .next()
        .unwrap()
        .split(',')
        .take(4)
        .map(|v| v.parse().unwrap())
        .collect();
    let (bx, by, size) = boxes[frames as usize - 1];
    let (bx, by, size) = (bx as i64, by as i64, size as i64);
    let [x, y, rw, rh] = [first_rect[0], first_rect[1], first_rect[2], first_rect[3]];
    assert!(
        x < bx + 2 * size && bx < x + rw + size && y < by + 2 * size && by < y + rh + size,
        "{last}"
    );
    let overlay_len = std::fs::metadata(&overlay).unwrap().len();
    assert_eq!(overlay_len, std::fs::metadata(&clip).unwrap().len());

    // A file that is not Y4M is refused with a message, not a crash.
    let bogus = dir.join("bogus.y4m");
    std::fs::write(&bogus, b"not a video").unwrap();
    let output = Command::new(&demo).arg(&bogus).output().unwrap();
    assert_eq!(output.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&output.stderr).contains("not a valid Y4M"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_jetson_example_fills_at_most_eight_regions_inside_the_frame() {
    let dir = scratch("jetson-v4l2");
    build(&dir);
    let example = dir.join("jetson_v4l2_roi");
    let out = run(Command::new(&example).arg("--self-test"));
    assert!(out.contains("self-test: ok"), "{out}");
    let (w, h, frames) = (384u32, 216u32, 8u32);
    let clip = dir.join("clip.y4m");
    let boxes = write_y4m(&clip, w, h, frames);
    let out = run(Command::new(&example).arg(&clip).args([
        "--bandwidth",
        "0.2",
        "--best-qp",
        "-12",
        "--weakest-qp",
        "-4",
        "--detector",
        "frame_diff",
    ]));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), frames as usize, "{out}");
    let mut found = 0;
    for (t, line) in lines.iter().enumerate() {
        let regions: Vec<Vec<i64>> = line
            .split("[[")
            .nth(1)
            .map(|rest| {
                rest.trim_end_matches("]]}")
                    .split("],[")
                    .map(|r| r.split(',').map(|v| v.parse().unwrap()).collect())
                    .collect()
            })
            .unwrap_or_default();
        assert!(regions.len() <= 8, "{line}");
        let (bx, by, size) = boxes[t];
        let (bx, by, size) = (bx as i64, by as i64, size as i64);
        for r in &regions {
            let [x, y, rw, rh, qp] = [r[0], r[1], r[2], r[3], r[4]];
            assert!(
                x >= 0 && y >= 0 && x + rw <= w as i64 && y + rh <= h as i64,
                "{line}"
            );
            // Aligned to 16-pixel macroblocks (or to the frame's edge).
            assert!(x % 16 == 0 && y % 16 == 0, "{line}");
            assert!((-12..=-4).contains(&qp), "{line}");
            if x <= bx && bx + size <= x + rw && y <= by && by + size <= y + rh {
                found += 1;
            }
        }
    }
    // Once the history is full, the moving square is inside a region on most frames.
    assert!(found >= 4, "square covered on {found} frames:\n{out}");
}

#[test]
fn klv_in_a_transport_stream_drives_the_attitude_like_the_attitude_passed_per_frame() {
    if cfg!(not(target_arch = "x86_64")) {
        eprintln!("klv_roi: skipped on this target (no FFmpeg libraries for it)");
        return;
    }
    let dir = scratch("klv-roi");
    let example = dir.join("klv_roi");
    run(Command::new("make")
        .args(["-s", "-B", "-C"])
        .arg(root().join("c_examples"))
        .arg(format!("LIBDIR={}", library_dir().display()))
        .arg(format!("INCLUDE={}", root().join("include").display()))
        .arg("WITH_LIBAV=1")
        .arg(format!("KLV_ROI={}", example.display()))
        .arg(&example));
    // The synthetic clip, its camera pitching down and rolling a little.
    let (w, h, frames) = (384u32, 216u32, 12u32);
    let clip = dir.join("clip.y4m");
    write_y4m(&clip, w, h, frames);
    let mut lines = String::from("altitude_m,pitch_rad,roll_rad,yaw_rad\n");
    for t in 0..frames {
        let (height, pitch, roll) = (
            20.0 + 0.5 * t as f32,
            -0.3 - 0.01 * t as f32,
            0.05 * (t as f32).sin(),
        );
        lines += &format!("{height},{pitch},{roll},nan\n");
    }
    let csv = dir.join("attitude.csv");
    std::fs::write(&csv, lines).unwrap();
    // A transport stream with its KLV data stream, and the attitude its packets carry.
    let (ts, decoded) = (dir.join("clip.ts"), dir.join("decoded.csv"));
    run(Command::new(&example)
        .arg("--make-clip")
        .args([&clip, &csv, &ts, &decoded]));
    let args = ["--focal", "300", "--detector", "frame_diff"];
    let streamed = run(Command::new(&example).arg(&ts).args(args));
    let per_frame = run(Command::new(&example)
        .arg(&ts)
        .args(args)
        .arg("--attitude")
        .arg(&decoded));
    let (a, b): (Vec<&str>, Vec<&str>) = (streamed.lines().collect(), per_frame.lines().collect());
    assert_eq!(a.len(), frames as usize, "{streamed}");
    assert_eq!(b.len(), frames as usize, "{per_frame}");
    let rois = |line: &str| line.split("\"rois\":").nth(1).unwrap().to_string();
    for (x, y) in a.iter().zip(&b) {
        // Every frame's attitude comes from the KLV stream, and gives the rectangles
        // the same attitude passed with the frame gives.
        assert!(x.contains("\"attitude\":\"interpolated\""), "{x}");
        assert!(y.contains("\"attitude\":\"frame\""), "{y}");
        assert_eq!(rois(x), rois(y));
    }
    // The horizon was used: in frames 1 and 2 it crosses the image at rows 12 and 9
    // (f tan(pitch) above the centre), and no rectangle reaches above it.
    assert!(a.iter().skip(1).any(|l| l.contains("[[")), "{streamed}");
    for line in a.iter().skip(1).take(2) {
        for rect in rois(line)
            .trim_matches(['[', ']'])
            .split("],[")
            .filter(|r| r.contains(','))
        {
            let y: i64 = rect.split(',').nth(1).unwrap().parse().unwrap();
            assert!(y >= 8, "{line}");
        }
    }
}

#[test]
fn an_interposed_malloc_sees_no_call_between_the_first_and_the_last_push() {
    let dir = scratch("no-malloc");
    let lib = library_dir();
    let exe = dir.join("no_malloc");
    run(Command::new(c_compiler())
        .args(["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"])
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("tests/c/no_malloc.c"))
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lmaritime_roi")
        .arg(format!("-Wl,-rpath,{}", lib.display())));
    // The autoencoder with the f32 model (the built-in one is int8), from its file.
    let model = root().join("models/default.onnx");
    let out = run(Command::new(&exe).arg(&model));
    assert_eq!(out.lines().count(), 11, "{out}");
    assert!(
        out.contains("(autoencoder, 3 threads): 0 allocator calls"),
        "{out}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The names of the functions that `include/maritime_roi.h` declares.
fn header_functions() -> Vec<String> {
    let header = std::fs::read_to_string(root().join("include/maritime_roi.h")).unwrap();
    let mut names: Vec<String> = header
        .lines()
        .filter(|line| !line.starts_with([' ', '*', '#', '/', '}']) && !line.starts_with("typedef"))
        .filter_map(|line| {
            let before = line.split_once('(')?.0;
            let name = before.rsplit([' ', '*']).next()?;
            name.starts_with("mroi_").then(|| name.to_string())
        })
        .collect();
    names.sort();
    names
}

#[test]
fn the_shared_library_exports_only_the_c_api_under_its_soname() {
    let library = library_dir().join("libmaritime_roi.so");
    let dynamic = run(Command::new("readelf").args(["-d", "-W"]).arg(&library));
    let soname = format!(
        "Library soname: [libmaritime_roi.so.{}]",
        env!("CARGO_PKG_VERSION_MAJOR")
    );
    assert!(dynamic.contains(&soname), "no `{soname}` in:\n{dynamic}");

    // readelf --dyn-syms: Num: Value Size Type Bind Vis Ndx Name
    let table = run(Command::new("readelf")
        .args(["--dyn-syms", "-W"])
        .arg(&library));
    let mut exported: Vec<String> = table
        .lines()
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let defined = fields.len() >= 8 && fields[6] != "UND" && fields[6] != "Ndx";
            let global = fields
                .get(4)
                .is_some_and(|bind| *bind == "GLOBAL" || *bind == "WEAK");
            (defined && global).then(|| fields[7].split('@').next().unwrap().to_string())
        })
        .collect();
    exported.sort();
    let declared = header_functions();
    assert_eq!(declared.len(), 17, "{declared:?}");
    assert_eq!(
        exported, declared,
        "the .so must export exactly the header's functions:\n{table}"
    );
}

/// The binutils `objcopy` for the library's target: `$OBJCOPY`, else that of the cross
/// compiler `$CC` names (`aarch64-linux-gnu-gcc` -> `aarch64-linux-gnu-objcopy`), else
/// `objcopy`.
fn objcopy() -> String {
    if let Ok(objcopy) = std::env::var("OBJCOPY") {
        return objcopy;
    }
    match c_compiler().strip_suffix("-gcc") {
        Some(prefix) => format!("{prefix}-objcopy"),
        None => "objcopy".into(),
    }
}

/// `make install` of the library this test run built into `prefix`.
fn install(prefix: &Path) {
    let lib = library_dir();
    run(Command::new("make")
        .arg("-s")
        .arg("-C")
        .arg(root())
        .arg("install")
        .arg(format!("PREFIX={}", prefix.display()))
        .arg(format!("BUILD_DIR={}", lib.display()))
        .arg(format!("OBJCOPY={}", objcopy())));
}

#[test]
fn an_installed_copy_builds_with_pkg_config_and_with_cmake() {
    let dir = scratch("install");
    let prefix = dir.join("prefix");
    install(&prefix);
    let libdir = prefix.join("lib");
    let version = env!("CARGO_PKG_VERSION");
    let major = env!("CARGO_PKG_VERSION_MAJOR");
    let real = format!("libmaritime_roi.so.{version}");
    assert!(libdir.join(&real).is_file());
    assert_eq!(
        std::fs::read_link(libdir.join(format!("libmaritime_roi.so.{major}"))).unwrap(),
        PathBuf::from(&real)
    );
    assert_eq!(
        std::fs::read_link(libdir.join("libmaritime_roi.so")).unwrap(),
        PathBuf::from(format!("libmaritime_roi.so.{major}"))
    );
    assert!(libdir.join("libmaritime_roi.a").is_file());
    // Stripped, with the debug info in lib/debug/ and named by a .gnu_debuglink; the
    // archive stripped too, its unstripped copy beside the shared library's debug file.
    let sections = |path: &Path| run(Command::new("readelf").args(["-S", "-W"]).arg(path));
    let installed = sections(&libdir.join(&real));
    assert!(!installed.contains(".debug_info"), "{installed}");
    assert!(installed.contains(".gnu_debuglink"), "{installed}");
    let debuglink = run(Command::new("readelf")
        .args(["-p", ".gnu_debuglink"])
        .arg(libdir.join(&real)));
    let debug_file = format!("{real}.debug");
    assert!(debuglink.contains(&debug_file), "{debuglink}");
    // (A profile without debug info, as the aarch64 test run's, has none to split off.)
    let built_with_debug =
        sections(&library_dir().join("libmaritime_roi.so")).contains(".debug_info");
    assert!(libdir.join("debug").join(&debug_file).is_file());
    assert_eq!(
        sections(&libdir.join("debug").join(&debug_file)).contains(".debug_info"),
        built_with_debug
    );
    let archive_sections = |path: &Path| {
        sections(path)
            .lines()
            .filter(|line| line.contains(".debug_info"))
            .count()
    };
    assert_eq!(archive_sections(&libdir.join("libmaritime_roi.a")), 0);
    if built_with_debug {
        assert!(archive_sections(&libdir.join("debug/libmaritime_roi.a")) > 0);
    }
    assert_eq!(
        std::fs::read(prefix.join("include/maritime_roi.h")).unwrap(),
        std::fs::read(root().join("include/maritime_roi.h")).unwrap()
    );

    // pkg-config finds it, and the examples' Makefile builds against it.
    let pkg_config_path = libdir.join("pkgconfig");
    let flags = run(Command::new("pkg-config")
        .env("PKG_CONFIG_PATH", &pkg_config_path)
        .args(["--cflags", "--libs", "maritime_roi"]));
    assert!(
        flags.contains(&format!("-I{}", prefix.join("include").display()))
            && flags.contains(&format!("-L{}", libdir.display()))
            && flags.contains("-lmaritime_roi"),
        "{flags}"
    );
    let reported = run(Command::new("pkg-config")
        .env("PKG_CONFIG_PATH", &pkg_config_path)
        .args(["--modversion", "maritime_roi"]));
    assert_eq!(reported.trim(), version);
    let built = dir.join("make");
    std::fs::create_dir_all(&built).unwrap();
    run(Command::new("make")
        .arg("-s")
        .arg("-B")
        .arg("-C")
        .arg(root().join("c_examples"))
        .arg("USE_PKG_CONFIG=1")
        .arg("WITH_LIBAV=0")
        .env("PKG_CONFIG_PATH", &pkg_config_path)
        .arg(format!("DEMO={}", built.join("demo").display()))
        .arg(format!(
            "EXAMPLE_CPP={}",
            built.join("example_cpp").display()
        )));
    let out = run(Command::new(built.join("example_cpp")).env("LD_LIBRARY_PATH", &libdir));
    assert!(out.contains("frame 4: "), "{out}");
    let usage = Command::new(built.join("demo"))
        .env("LD_LIBRARY_PATH", &libdir)
        .output()
        .unwrap();
    assert_eq!(
        usage.status.code(),
        Some(2),
        "the demo without arguments prints its usage"
    );

    // CMake: find_package(maritime_roi) with the shared and the static imported target.
    let cmake_build = dir.join("cmake");
    run(Command::new("cmake")
        .arg("-S")
        .arg(root().join("tests/cmake_consumer"))
        .arg("-B")
        .arg(&cmake_build)
        .arg(format!("-DCMAKE_PREFIX_PATH={}", prefix.display())));
    run(Command::new("cmake").arg("--build").arg(&cmake_build));
    let shared =
        run(Command::new(cmake_build.join("example_shared")).env("LD_LIBRARY_PATH", &libdir));
    assert!(shared.contains("frame 4: "), "{shared}");
    let needed = run(Command::new("readelf")
        .arg("-d")
        .arg(cmake_build.join("example_shared")));
    assert!(
        needed.contains(&format!("[libmaritime_roi.so.{major}]")),
        "{needed}"
    );
    // The static one runs without the shared library anywhere on its path.
    let static_out = run(&mut Command::new(cmake_build.join("example_static")));
    assert_eq!(static_out, shared);
    let needed = run(Command::new("readelf")
        .arg("-d")
        .arg(cmake_build.join("example_static")));
    assert!(!needed.contains("libmaritime_roi"), "{needed}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Every field of `mroi_config` in the header with the value its comment documents
/// after "Default:", as a C expression that is true when the field holds it.
fn documented_defaults() -> Vec<(String, String)> {
    let header = std::fs::read_to_string(root().join("include/maritime_roi.h")).unwrap();
    let body = header
        .split("typedef struct mroi_config {")
        .nth(1)
        .and_then(|rest| rest.split("} mroi_config;").next())
        .expect("mroi_config in the header");
    let mut checks = Vec::new();
    for field in body.split("/**").skip(1) {
        let (comment, rest) = field.split_once("*/").expect("a closed comment");
        let declaration = rest.split(';').next().unwrap().trim();
        let comment = comment.replace(['*', '\n'], " ");
        let name = declaration
            .rsplit(' ')
            .next()
            .unwrap()
            .trim_start_matches('*')
            .split('[')
            .next()
            .unwrap()
            .to_string();
        let default = comment
            .split("Default:")
            .nth(1)
            .unwrap_or_else(|| panic!("mroi_config.{name} documents no default"))
            .split_whitespace()
            .next()
            .unwrap()
            .trim_end_matches('.')
            .replace('`', "");
        let field = format!("cfg.{name}");
        let check = match default.as_str() {
            "zeros" => format!("all_zero({field}, sizeof {field} / sizeof {field}[0])"),
            "NULL" => format!("{field} == NULL"),
            value if declaration.starts_with("float ") => format!("{field} == (float){value}"),
            value => format!("{field} == {value}"),
        };
        checks.push((name, check));
    }
    checks
}

#[test]
fn every_default_the_header_documents_is_what_mroi_config_default_gives() {
    let checks = documented_defaults();
    assert!(checks.len() >= 25, "{checks:?}");
    let mut source = String::from(
        "#include <maritime_roi.h>\n#include <stdio.h>\n#include <string.h>\n\
         static int all_zero(const uint32_t *words, size_t count) {\n\
           size_t i;\n  for (i = 0; i < count; i++) if (words[i] != 0) return 0;\n  return 1;\n}\n\
         int main(void) {\n  mroi_config cfg;\n  int wrong = 0;\n\
           memset(&cfg, 0xA5, sizeof cfg);\n  mroi_config_default(&cfg);\n",
    );
    for (name, check) in &checks {
        source.push_str(&format!(
            "  if (!({check})) {{ printf(\"{name}: not as documented ({check})\\n\"); wrong = 1; }}\n"
        ));
    }
    source.push_str("  printf(\"%d fields checked\\n\", (int)");
    source.push_str(&format!("{});\n  return wrong;\n}}\n", checks.len()));
    let dir = scratch("defaults");
    let (c_file, exe) = (dir.join("defaults.c"), dir.join("defaults"));
    std::fs::write(&c_file, &source).unwrap();
    let lib = library_dir();
    run(Command::new(c_compiler())
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror"])
        .arg("-I")
        .arg(root().join("include"))
        .arg(&c_file)
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lmaritime_roi")
        .arg(format!("-Wl,-rpath,{}", lib.display())));
    let out = run(&mut Command::new(&exe));
    assert_eq!(
        out.trim(),
        format!("{} fields checked", checks.len()),
        "{source}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The numbers of a JSON array that follows `key` in `line` (flat, or nested one level:
/// every number in order).
fn numbers_after(line: &str, key: &str) -> Vec<i64> {
    let start = line
        .find(key)
        .unwrap_or_else(|| panic!("no {key} in {line}"))
        + key.len();
    let mut depth = 0;
    let mut end = start;
    for (offset, c) in line[start..].char_indices() {
        match c {
            '[' => depth += 1,
            ']' => depth -= 1,
            _ => {}
        }
        if depth == 0 {
            end = start + offset;
            break;
        }
    }
    line[start..end]
        .split([',', '[', ']'])
        .filter(|v| !v.is_empty())
        .map(|v| v.parse().unwrap())
        .collect()
}

/// One number after `key` (`"cols":40` -> 40).
fn number_after(line: &str, key: &str) -> i64 {
    let start = line.find(key).unwrap() + key.len();
    let digits: String = line[start..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().unwrap()
}

#[test]
fn roi_encode_lowers_the_qp_inside_the_rectangles_and_refuses_settings_that_drop_them() {
    if cfg!(not(target_arch = "x86_64")) {
        // The cross run has no FFmpeg development files for its target; x86-64 runs it.
        eprintln!("roi_encode: skipped on this target (no FFmpeg libraries for it)");
        return;
    }
    let dir = scratch("roi-encode");
    let examples = root().join("c_examples");
    let (encoder, dump) = (dir.join("roi_encode"), dir.join("qp_dump"));
    run(Command::new("make")
        .args(["-s", "-B", "-C"])
        .arg(&examples)
        .arg(format!("LIBDIR={}", library_dir().display()))
        .arg(format!("INCLUDE={}", root().join("include").display()))
        .arg("WITH_LIBAV=1")
        .arg(format!("ROI_ENCODE={}", encoder.display()))
        .arg(format!("QP_DUMP={}", dump.display()))
        .arg(&encoder)
        .arg(&dump));
    let (w, h, frames) = (320u32, 192u32, 16u32);
    let clip = dir.join("clip.y4m");
    write_y4m(&clip, w, h, frames);
    let (stream, rois) = (dir.join("out.h264"), dir.join("rois.jsonl"));
    let output = Command::new(&encoder)
        .arg(&clip)
        .arg(&stream)
        .args([
            "--detector",
            "frame_diff",
            "--kbps",
            "150",
            "--qp-offset",
            "-10",
            "--bandwidth",
            "0.01",
        ])
        .arg("--rois-out")
        .arg(&rois)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("16 frames"), "{stderr}");
    assert!(stderr.contains("% of macroblocks offset"), "{stderr}");

    let qps = run(Command::new(&dump).arg(&stream));
    let qp_lines: Vec<&str> = qps.lines().collect();
    let roi_text = std::fs::read_to_string(&rois).unwrap();
    let roi_lines: Vec<&str> = roi_text.lines().collect();
    assert_eq!((qp_lines.len(), roi_lines.len()), (16, 16));
    let (mut inside_sum, mut inside_n, mut outside_sum, mut outside_n) = (0i64, 0i64, 0i64, 0i64);
    let mut frames_with_rois = 0;
    for (qp_line, roi_line) in qp_lines.iter().zip(&roi_lines) {
        let (cols, rows) = (
            number_after(qp_line, "\"cols\":"),
            number_after(qp_line, "\"rows\":"),
        );
        assert_eq!(
            (cols, rows, number_after(qp_line, "\"block\":")),
            (20, 12, 16)
        );
        let qp = numbers_after(qp_line, "\"qp\":");
        assert_eq!(qp.len() as i64, cols * rows);
        let rects = numbers_after(roi_line, "\"rois\":");
        if rects.is_empty() {
            continue;
        }
        frames_with_rois += 1;
        let mut offset_blocks = vec![false; qp.len()];
        for r in rects.chunks_exact(5) {
            let (x, y, rw, rh, offset) = (r[0], r[1], r[2], r[3], r[4]);
            assert_eq!((x % 16, y % 16, offset), (0, 0, -10), "{roi_line}");
            for row in y / 16..((y + rh + 15) / 16).min(rows) {
                for col in x / 16..((x + rw + 15) / 16).min(cols) {
                    offset_blocks[(row * cols + col) as usize] = true;
                }
            }
        }
        for (&q, &inside) in qp.iter().zip(&offset_blocks) {
            if inside {
                (inside_sum, inside_n) = (inside_sum + q, inside_n + 1);
            } else {
                (outside_sum, outside_n) = (outside_sum + q, outside_n + 1);
            }
        }
    }
    assert!(
        frames_with_rois >= 12,
        "{frames_with_rois} frames had rectangles"
    );
    let (inside, outside) = (
        inside_sum as f64 / inside_n as f64,
        outside_sum as f64 / outside_n as f64,
    );
    assert!(
        inside + 4.0 < outside,
        "mean QP {inside:.2} inside the rectangles, {outside:.2} elsewhere"
    );

    // The same regions replayed from the file (the benchmark's oracle path): the same
    // stream, byte for byte; without regions: another one.
    let replayed = dir.join("replayed.h264");
    run(Command::new(&encoder)
        .arg(&clip)
        .arg(&replayed)
        .args(["--kbps", "150", "--rois-from"])
        .arg(&rois));
    assert!(std::fs::read(&replayed).unwrap() == std::fs::read(&stream).unwrap());
    let plain = dir.join("plain.h264");
    run(Command::new(&encoder)
        .arg(&clip)
        .arg(&plain)
        .args(["--kbps", "150", "--no-roi"]));
    assert!(std::fs::read(&plain).unwrap() != std::fs::read(&stream).unwrap());

    // Settings under which x264 drops the regions of interest silently are refused, as
    // is an unknown option value.
    for (args, reason) in [
        (&["--rc", "cqp"][..], "refused --rc cqp"),
        (&["--aq-mode", "0"][..], "refused --aq-mode 0"),
        (&["--aq-strength", "0"][..], "refused --aq-strength 0"),
        (
            &["--motion", "sideways"][..],
            "--motion takes auto, on or off",
        ),
    ] {
        let refused = dir.join("refused.h264");
        let output = Command::new(&encoder)
            .arg(&clip)
            .arg(&refused)
            .args(args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(reason), "{args:?}: {stderr}");
        assert!(!refused.exists(), "{args:?} wrote a stream");
    }
    std::fs::remove_dir_all(&dir).ok();
}
