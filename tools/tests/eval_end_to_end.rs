//! `mroi eval` end to end on a synthetic clip from `mroi synth`: the binary writes the
//! table, the JSON, the plot and the dumped rectangles, and an independent
//! re-computation of R@5 from the dumped rectangles (pixel rasterisation, not the tool's
//! coordinate compression) gives the same number as the JSON.

use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

fn mroi() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_mroi"))
}

fn run(args: &[&str]) -> String {
    let output = Command::new(mroi()).args(args).output().unwrap();
    assert!(
        output.status.success(),
        "mroi {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Share of the box covered by the rectangles, by counting covered pixels.
fn raster_coverage(b: (f64, f64, f64, f64), rects: &[(i64, i64, i64, i64)]) -> f64 {
    let (x0, y0, x1, y1) = (
        b.0.floor() as i64,
        b.1.floor() as i64,
        (b.0 + b.2).ceil() as i64,
        (b.1 + b.3).ceil() as i64,
    );
    let mut covered = 0;
    for y in y0..y1 {
        for x in x0..x1 {
            if rects
                .iter()
                .any(|&(rx, ry, rw, rh)| x >= rx && x < rx + rw && y >= ry && y < ry + rh)
            {
                covered += 1;
            }
        }
    }
    covered as f64 / ((x1 - x0) * (y1 - y0)) as f64
}

#[test]
fn eval_on_a_synthetic_clip_writes_results_that_an_independent_metric_confirms() {
    let dir = std::env::temp_dir().join(format!("mroi-eval-e2e-{}", std::process::id()));
    let clip = dir.join("clip");
    let clip_s = clip.to_str().unwrap();
    run(&[
        "synth", "--out", clip_s, "--width", "480", "--height", "270", "--frames", "16", "--seed",
        "3",
    ]);
    // An ignored area (category 0) in every frame must not count as an object.
    let truth_path = clip.join("truth.jsonl");
    let with_ignored: String = std::fs::read_to_string(&truth_path)
        .unwrap()
        .lines()
        .map(|line| {
            line.replace(
                "\"boxes\":[",
                "\"boxes\":[{\"x\":0,\"y\":200,\"w\":60,\"h\":60,\"category\":0},",
            ) + "\n"
        })
        .collect();
    std::fs::write(&truth_path, with_ignored.replace("},]", "}]")).unwrap();
    let json = dir.join("out.json");
    let dump = dir.join("rois.jsonl");
    let pictures = dir.join("pictures");
    let table = run(&[
        "eval",
        "--dataset",
        clip_s,
        "--detectors",
        "frame_diff,gmm",
        "--json",
        json.to_str().unwrap(),
        "--dump-rois",
        dump.to_str().unwrap(),
        "--pictures",
        pictures.to_str().unwrap(),
    ]);
    assert!(
        table.contains("| frame_diff |") && table.contains("| gmm |"),
        "{table}"
    );
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let fd = &result["detectors"]["frame_diff"];
    let r5 = fd["R@5"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&r5));
    assert!(
        r5 > 0.5,
        "frame differencing finds the synthetic objects: R@5 = {r5}"
    );
    assert!(fd["AR"].as_f64().unwrap() >= r5);
    assert_eq!(fd["boxes_per_frame"].as_f64().unwrap(), 65.0);
    assert!(fd["boxes_per_frame_merged"].as_f64().unwrap() < 65.0);
    assert_eq!(
        fd["frames_skipped"].as_u64().unwrap(),
        1,
        "frame differencing skips one frame"
    );
    assert!(json.with_extension("svg").exists());
    assert!(std::fs::read_dir(&pictures).unwrap().count() > 0);

    // Independent R@5 from the dump and the ground truth.
    let truth: Vec<Value> = std::fs::read_to_string(clip.join("truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let (mut found, mut objects) = (0, 0);
    for line in std::fs::read_to_string(&dump).unwrap().lines() {
        let entry: Value = serde_json::from_str(line).unwrap();
        if entry["detector"] != "frame_diff" {
            continue;
        }
        let frame = entry["image_id"].as_u64().unwrap() as usize;
        let rects: Vec<(i64, i64, i64, i64)> = entry["rois"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    r[0].as_i64().unwrap(),
                    r[1].as_i64().unwrap(),
                    r[2].as_i64().unwrap(),
                    r[3].as_i64().unwrap(),
                )
            })
            .collect();
        for b in truth[frame]["boxes"].as_array().unwrap() {
            if b["category"] == 0 {
                continue;
            }
            let b = (
                b["x"].as_f64().unwrap(),
                b["y"].as_f64().unwrap(),
                b["w"].as_f64().unwrap(),
                b["h"].as_f64().unwrap(),
            );
            objects += 1;
            found += (raster_coverage(b, &rects) >= 0.5) as usize;
        }
    }
    assert_eq!(objects as u64, fd["objects"].as_u64().unwrap());
    assert!(
        (found as f64 / objects as f64 - r5).abs() < 1e-12,
        "independent {found}/{objects} vs {r5}"
    );

    // The same rectangles scored as a predictions file (what the benchmark server
    // does). Its 5% budget is 65 cells of the 48 x 27 grid, as the library counts them,
    // so at 5% every one of the 65 cells counts and R@5 is eval's exactly (so is R@15,
    // which has room for more); R@1 and R@2 come from the best-scored part.
    let frame_diff_lines: String = std::fs::read_to_string(&dump)
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"detector\":\"frame_diff\""))
        .map(|l| l.to_string() + "\n")
        .collect();
    let predictions = dir.join("frame_diff.jsonl");
    std::fs::write(&predictions, frame_diff_lines).unwrap();
    let scored = dir.join("scored.json");
    let table = run(&[
        "eval",
        "--dataset",
        clip_s,
        "--predictions",
        predictions.to_str().unwrap(),
        "--warmup",
        "1",
        "--json",
        scored.to_str().unwrap(),
    ]);
    assert!(table.contains("| frame_diff |"), "{table}");
    let scored: Value = serde_json::from_str(&std::fs::read_to_string(&scored).unwrap()).unwrap();
    assert_eq!(scored["R@5"].as_f64().unwrap(), r5);
    assert_eq!(scored["R@15"].as_f64().unwrap(), r5);
    assert_eq!(scored["objects"], fd["objects"]);
    assert!(scored["R@1"].as_f64().unwrap() <= scored["R@2"].as_f64().unwrap());
    assert!(scored["R@2"].as_f64().unwrap() <= scored["R@5"].as_f64().unwrap());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn eval_reports_clear_errors() {
    let output = Command::new(mroi())
        .args(["eval", "--dataset", "/nonexistent/folder"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("neither annotations.json"));
    let output = Command::new(mroi())
        .args(["eval", "--dataset", "/tmp", "--detectors", "magic"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&output.stderr).contains("unknown detector"));
}
