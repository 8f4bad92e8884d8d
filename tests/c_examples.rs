//! Builds the C demo and the C++ example with -Wall -Wextra -Werror against the
//! library cargo just built, and runs them: the demo on a Y4M clip with a moving object
//! and an attitude CSV, the C++ example on its own frames.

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
        )));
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
    let dir = std::env::temp_dir().join(format!("mroi-c-examples-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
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
fn an_interposed_malloc_sees_no_call_between_the_first_and_the_last_push() {
    let dir = std::env::temp_dir().join(format!("mroi-no-malloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let lib = library_dir();
    let exe = dir.join("no_malloc");
    run(Command::new("cc")
        .args(["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"])
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("tests/c/no_malloc.c"))
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-lmaritime_roi")
        .arg(format!("-Wl,-rpath,{}", lib.display())));
    // The autoencoder with the trainer's shipped model (issue C), from its file.
    let model = root().join("models/default.onnx");
    let out = run(Command::new(&exe).arg(&model));
    assert_eq!(out.lines().count(), 11, "{out}");
    assert!(
        out.contains("(autoencoder, 3 threads): 0 allocator calls"),
        "{out}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
