//! `mroi figures`: the documents' tables of measured figures, generated from the result
//! files under `results/` that the measuring commands write (`mroi eval --json`,
//! `mroi bench --json`, `mroi encode-bench --json`). A document marks each table with
//! `<!-- figures NAME -->` and `<!-- /figures -->`; everything between is rewritten, so
//! that a figure cannot differ between two documents or from its result file. `--check`
//! fails where a document differs from what the result files give.

use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The documents that hold generated tables, relative to the repository root.
pub const DOCUMENTS: [&str; 3] = ["README.md", "BENCHMARKS.md", "models/README.md"];

/// The scenes of the recall tables: the result file's stem under `results/recall/` and
/// what the row says. `STEM.json` holds every detector at the library's defaults (the
/// autoencoder with its built-in int8 model) and `STEM-f32.json` the autoencoder with
/// the f32 model it was quantized from, `models/default.onnx`.
pub const SCENES: [(&str, &str); 3] = [
    (
        "north-sea-holdout",
        "North Sea video, last 19 frames, held out from training",
    ),
    (
        "lake-constance-real",
        "Lake Constance, 3 stills with their own objects, synthetic motion",
    ),
    (
        "seagull-jaieo1",
        "Seagull jaieo1, Atlantic, sun glitter from frame ~380",
    ),
];

/// The detectors' columns, in order: the key in the result file and the column's title.
const DETECTORS: [(&str, &str); 4] = [
    ("frame_diff", "frame_diff"),
    ("mean_filter", "mean_filter"),
    ("gmm", "gmm"),
    ("autoencoder", "autoencoder"),
];

/// A result file's parsed JSON.
fn load(root: &Path, relative: &str) -> Result<Value, String> {
    let path = root.join(relative);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// A number of a result file, or an error naming where it was missing.
fn number(value: &Value, key: &str, file: &str) -> Result<f64, String> {
    value[key]
        .as_f64()
        .ok_or_else(|| format!("{file}: no number {key:?}"))
}

/// An array of a result file, or an error naming where it was missing.
fn array<'a>(value: &'a Value, key: &str, file: &str) -> Result<&'a Vec<Value>, String> {
    value[key]
        .as_array()
        .ok_or_else(|| format!("{file}: no {key}"))
}

/// The head of a table: `first`, one column per detector, then `extra` columns.
fn detector_head(first: &str, extra: &[&str]) -> String {
    let titles: Vec<&str> = DETECTORS.iter().map(|(_, title)| *title).collect();
    let columns = [&[first], &titles[..], extra].concat();
    format!(
        "| {} |\n|{}\n",
        columns.join(" | "),
        "---|".repeat(columns.len())
    )
}

/// The encoder benchmark's result file, which the encoder tables are made from.
const ENCODE_FILE: &str = "results/encode-north-sea.json";

/// "R@1 / R@2 / R@5" of one detector's entry, in percent with one decimal.
fn recall_cell(entry: &Value, file: &str) -> Result<String, String> {
    let mut parts = Vec::new();
    for key in ["R@1", "R@2", "R@5"] {
        parts.push(format!("{:.1}", 100.0 * number(entry, key, file)?));
    }
    Ok(parts.join(" / "))
}

/// The provenance lines of the files a table was made from: each command once, then
/// the commits, machines and dates.
fn provenance(files: &[(String, &Value)]) -> Result<String, String> {
    let mut commands = Vec::new();
    let mut measured = Vec::new();
    for (name, value) in files {
        let record = &value["provenance"];
        let command = record["command"]
            .as_str()
            .ok_or_else(|| format!("{name}: no provenance.command"))?;
        commands.push(format!("`{command}`"));
        let line = format!(
            "commit {}, {} ({} CPUs), {}",
            record["commit"].as_str().unwrap_or("unknown"),
            record["cpu"].as_str().unwrap_or("unknown CPU"),
            record["threads"].as_u64().unwrap_or(0),
            record["date"].as_str().unwrap_or("unknown date")
        );
        if !measured.contains(&line) {
            measured.push(line);
        }
    }
    let mut text = String::from(
        "Reproduce (`cargo build --release --workspace`, then, with `mroi` = \
         `target/release/mroi`):\n\n",
    );
    for command in commands {
        let _ = writeln!(text, "- {command}");
    }
    let _ = write!(text, "\nMeasured on {}.", measured.join("; "));
    Ok(text)
}

/// The scenes' result files: (scene label, defaults file, f32 file), each with its
/// relative path.
type SceneFiles = Vec<(&'static str, (String, Value), (String, Value))>;

fn scene_files(root: &Path) -> Result<SceneFiles, String> {
    SCENES
        .iter()
        .map(|&(stem, label)| {
            let defaults = format!("results/recall/{stem}.json");
            let float = format!("results/recall/{stem}-f32.json");
            Ok((
                label,
                (defaults.clone(), load(root, &defaults)?),
                (float.clone(), load(root, &float)?),
            ))
        })
        .collect()
}

/// The objects a scene's files count: the same for every detector, or an error.
fn objects(defaults: &(String, Value), float: &(String, Value)) -> Result<u64, String> {
    let mut counts = DETECTORS
        .iter()
        .map(|(key, _)| (&defaults.0, &defaults.1["detectors"][key]))
        .chain(std::iter::once((
            &float.0,
            &float.1["detectors"]["autoencoder"],
        )))
        .map(|(file, entry)| {
            entry["objects"]
                .as_u64()
                .ok_or_else(|| format!("{file}: no object count"))
        });
    let first = counts.next().expect("a detector")?;
    for count in counts {
        if count? != first {
            return Err(format!(
                "{} and {} count different objects",
                defaults.0, float.0
            ));
        }
    }
    Ok(first)
}

/// `recall`: R@1 / R@2 / R@5 per scene and detector, pooled over each scene's sequences.
fn recall(root: &Path) -> Result<String, String> {
    let scenes = scene_files(root)?;
    let mut text = detector_head("scene (objects)", &["autoencoder f32"]);
    let mut files = Vec::new();
    for (label, defaults, float) in &scenes {
        let _ = write!(text, "| {label} ({}) |", objects(defaults, float)?);
        for (key, _) in DETECTORS {
            let entry = &defaults.1["detectors"][key];
            let _ = write!(text, " {} |", recall_cell(entry, &defaults.0)?);
        }
        let entry = &float.1["detectors"]["autoencoder"];
        let _ = writeln!(text, " {} |", recall_cell(entry, &float.0)?);
        files.push((defaults.0.clone(), &defaults.1));
        files.push((float.0.clone(), &float.1));
    }
    text += "\nR@1 / R@2 / R@5: percent of the objects found (at least half of the box \
             covered, the paper's rule) when the rectangles cover 1%, 2% and 5% of the \
             frame; each detector at the library's defaults. The Lake Constance sequences \
             are made first, from `../shared/data`, by `scripts/composite-sequences.sh \
             out/sequences target/release/mroi 'real-[0-9]*'`.\n\n";
    text += &provenance(&files)?;
    Ok(text)
}

/// The parts of the Seagull sequence by its light: result file stem under
/// `results/recall/` and what the row says.
pub const SEAGULL_PARTS: [(&str, &str); 3] = [
    ("seagull-jaieo1-dark", "dark water, video frames 1-379"),
    (
        "seagull-jaieo1-glitter-spreading",
        "glitter spreading, 380-459",
    ),
    (
        "seagull-jaieo1-glitter-half",
        "glitter over half the frame, 460-520",
    ),
];

/// `recall-seagull-parts`: R@1 / R@2 / R@5 per detector on each part of the Seagull
/// sequence, each part scored as a video of its own (its first frames fill the history).
fn recall_seagull_parts(root: &Path) -> Result<String, String> {
    let mut text = detector_head("part (objects)", &[]);
    let mut files = Vec::new();
    for (stem, label) in SEAGULL_PARTS {
        let name = format!("results/recall/{stem}.json");
        let file = load(root, &name)?;
        let objects = file["detectors"]["autoencoder"]["objects"]
            .as_u64()
            .ok_or_else(|| format!("{name}: no object count"))?;
        let _ = write!(text, "| {label} ({objects}) |");
        for (key, _) in DETECTORS {
            let _ = write!(text, " {} |", recall_cell(&file["detectors"][key], &name)?);
        }
        text += "\n";
        files.push((name, file));
    }
    text += "\n";
    let refs: Vec<(String, &Value)> = files.iter().map(|(n, v)| (n.clone(), v)).collect();
    text += &provenance(&refs)?;
    Ok(text)
}

/// `recall-sequences`: the same per sequence, with R@15 and the average recall
/// (AR, 5..95%) of each.
fn recall_sequences(root: &Path) -> Result<String, String> {
    let scenes = scene_files(root)?;
    let mut text =
        String::from("| sequence (objects, frames scored) | detector | R@1 | R@2 | R@5 | R@15 | AR |\n|---|---|---:|---:|---:|---:|---:|\n");
    for (_, defaults, float) in &scenes {
        let columns: Vec<(&str, &Value, &str)> = DETECTORS
            .iter()
            .map(|&(key, title)| (title, &defaults.1["detectors"][key], defaults.0.as_str()))
            .chain(std::iter::once((
                "autoencoder f32",
                &float.1["detectors"]["autoencoder"],
                float.0.as_str(),
            )))
            .collect();
        let names: Vec<String> = columns[0]
            .1
            .get("sequences")
            .and_then(Value::as_object)
            .ok_or_else(|| format!("{}: no sequences", defaults.0))?
            .keys()
            .cloned()
            .collect();
        for name in names {
            for (title, entry, file) in &columns {
                let sequence = &entry["sequences"][&name];
                let _ = write!(
                    text,
                    "| {name} ({}, {}) | {title} |",
                    sequence["objects"].as_u64().unwrap_or(0),
                    sequence["frames_evaluated"].as_u64().unwrap_or(0)
                );
                for key in ["R@1", "R@2", "R@5", "R@15", "AR"] {
                    let _ = write!(text, " {:.1} |", 100.0 * number(sequence, key, file)?);
                }
                text += "\n";
            }
        }
    }
    text += "\nSame result files as the table of recall per scene.";
    Ok(text)
}

/// `threads`: the whole pipeline through the C API at 1 and 2 threads beside
/// onnxruntime's f32 model alone (`bench/pipeline.py`), with the ratios.
fn threads(root: &Path) -> Result<String, String> {
    let name = "results/pipeline-speed.json".to_string();
    let file = load(root, &name)?;
    let best = &file["minimum_ms"];
    let ms = |key: &str| number(best, key, &name);
    let (one, two) = (ms("pipeline, 1 thread")?, ms("pipeline, 2 threads")?);
    let peer = ms("onnxruntime f32 model alone, 2 threads")?;
    let mut text =
        String::from("| | 1 thread | 2 threads | 1 thread / 2 threads |\n|---|---:|---:|---:|\n");
    let _ = writeln!(
        text,
        "| whole pipeline, built-in int8 model, {} (ms) | {one:.2} | {two:.2} | {:.2}x |",
        file["size"].as_str().unwrap_or("1920x1080 NV12"),
        one / two
    );
    let _ = writeln!(
        text,
        "| onnxruntime, the f32 model alone (ms) | | {peer:.2} | |"
    );
    let _ = writeln!(
        text,
        "| pipeline / onnxruntime | {:.2}x | {:.2}x | |",
        one / peer,
        two / peer
    );
    let _ = write!(
        text,
        "\nEach figure the minimum over {} alternating rounds of the median of {} calls \
         ({}).\n\n",
        array(&file, "rounds", &name)?.len(),
        file["runs"].as_u64().unwrap_or(0),
        file["machine"].as_str().unwrap_or("unknown machine")
    );
    text += &provenance(&[(name.clone(), &file)])?;
    Ok(text)
}

/// The speed file's rows for the detectors at the library's defaults (colour contrast
/// `auto`, downscale 0), by detector and frame height.
fn speed_rows(file: &Value) -> Vec<&Value> {
    file["rows"]
        .as_array()
        .map(|rows| {
            rows.iter()
                .filter(|row| row["color_contrast"] == "auto" && row["downscale"] == 0)
                .filter(|row| row["threads"].as_u64().unwrap_or(1) == 1)
                .collect()
        })
        .unwrap_or_default()
}

/// `speed`: milliseconds per frame of each detector's whole pipeline, one thread, at
/// each measured size, and the ratio to one memcpy of the frame.
fn speed(root: &Path) -> Result<String, String> {
    let name = "results/speed.json".to_string();
    let file = load(root, &name)?;
    let rows = speed_rows(&file);
    let mut sizes: Vec<(u64, u64)> = Vec::new();
    for row in &rows {
        let size = (
            row["width"].as_u64().unwrap_or(0),
            row["height"].as_u64().unwrap_or(0),
        );
        if !sizes.contains(&size) {
            sizes.push(size);
        }
    }
    if sizes.is_empty() {
        return Err(format!("{name}: no rows at the defaults"));
    }
    let mut text = String::from("| detector |");
    for (w, h) in &sizes {
        let _ = write!(text, " {w}x{h} ms (x memcpy) |");
    }
    text += "\n|---|";
    text += &"---:|".repeat(sizes.len());
    text += "\n";
    for (key, title) in DETECTORS {
        let _ = write!(text, "| {title} |");
        for &(w, h) in &sizes {
            let row = rows
                .iter()
                .find(|r| r["detector"] == key && r["width"] == w && r["height"] == h)
                .ok_or_else(|| format!("{name}: no {key} row at {w}x{h}"))?;
            let total = number(row, "total_ms", &name)?;
            let copy = number(row, "memcpy_ms", &name)?;
            let _ = write!(text, " {total:.2} ({:.0}x) |", total / copy);
        }
        text += "\n";
    }
    let _ = write!(
        text,
        "\nMedian of {} pushes of synthetic I420 frames through the whole pipeline (analysis \
         at the library's choice of scale), one thread, after 10 of warm-up; timings on a \
         shared machine vary by up to 1.7x between runs.\n\n",
        file["runs"].as_u64().unwrap_or(0)
    );
    text += &provenance(&[(name, &file)])?;
    Ok(text)
}

/// `speed-stages`: every measured configuration with its time per stage.
fn speed_stages(root: &Path) -> Result<String, String> {
    let name = "results/speed.json";
    let file = load(root, name)?;
    let rows = array(&file, "rows", name)?;
    let stages: Vec<String> = rows
        .first()
        .and_then(|row| row["stage_ms"].as_object())
        .map(|stages| stages.keys().cloned().collect())
        .unwrap_or_default();
    let mut text = String::from("| configuration | total ms |");
    for stage in &stages {
        let _ = write!(text, " {stage} |");
    }
    text += "\n|---|---:|";
    text += &"---:|".repeat(stages.len());
    text += "\n";
    for row in rows {
        let contrast = match row["color_contrast"].as_str() {
            Some("on") => ", colour contrast on",
            Some("off") => ", colour contrast off",
            _ => "",
        };
        let _ = write!(
            text,
            "| {}{contrast} | {:.2} |",
            row["label"].as_str().unwrap_or("?"),
            number(row, "total_ms", name)?
        );
        for stage in &stages {
            let _ = write!(text, " {:.2} |", number(&row["stage_ms"], stage, name)?);
        }
        text += "\n";
    }
    text += "\nSame result file as the table of time per frame.";
    Ok(text)
}

/// The encoder benchmark's runs at one target rate: the ROI runs with their equivalent
/// bitrate.
fn encode(root: &Path) -> Result<String, String> {
    let name = ENCODE_FILE.to_string();
    let file = load(root, &name)?;
    let runs = array(&file, "runs", &name)?;
    let mut text = String::from(
        "| run | target kbit/s | kbit/s | frame dB | box dB | box SSIM | macroblocks offset | library ms | encoder ms | equivalent kbit/s without regions | gain |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for run in runs {
        let label = run["label"].as_str().unwrap_or("?");
        let kbps = number(run, "kbps", &name)?;
        let (equivalent, gain) = match run["equivalent_kbps"].as_f64() {
            Some(e) => (format!("{e:.0}"), format!("{:.2}x", e / kbps)),
            None => ("–".into(), "–".into()),
        };
        let _ = writeln!(
            text,
            "| {label} | {:.0} | {kbps:.0} | {:.2} | {:.2} | {:.3} | {:.1}% | {:.1} | {:.1} | {equivalent} | {gain} |",
            number(run, "target_kbps", &name)?,
            number(run, "frame_db", &name)?,
            number(run, "box_db", &name)?,
            number(run, "box_ssim", &name)?,
            number(run, "offset_mb_percent", &name)?,
            number(run, "library_ms", &name)?,
            number(run, "encoder_ms", &name)?,
        );
    }
    let _ = write!(
        text,
        "\nFrames {} of `{}` at {} fps, QP offset {}. Box dB: luma PSNR inside the truth \
         boxes; equivalent: the bitrate at which x264 without regions (its default AQ) \
         reaches the same box dB, on the ladder of no-ROI runs; gain: that over the run's \
         own bitrate. `scripts/encode-bench.sh` builds `c_examples/roi_encode` (FFmpeg's \
         development files) and runs the command below.\n\n",
        file["frames"].as_str().unwrap_or("?"),
        file["dataset"].as_str().unwrap_or("?"),
        file["fps"].as_u64().unwrap_or(0),
        file["qp_offset"].as_i64().unwrap_or(0)
    );
    text += &provenance(&[(name, &file)])?;
    Ok(text)
}

/// `encode-gain`: one line per ROI run at 400 kbit/s (the README's summary).
fn encode_gain(root: &Path) -> Result<String, String> {
    let name = ENCODE_FILE.to_string();
    let file = load(root, &name)?;
    let runs = array(&file, "runs", &name)?;
    let mut text = String::from("| rectangles | box dB at 400 kbit/s | x264 without regions needs | gain |\n|---|---:|---:|---:|\n");
    let mut found = false;
    for run in runs {
        if run["target_kbps"].as_f64() != Some(400.0) {
            continue;
        }
        let label = run["label"].as_str().unwrap_or("?");
        let box_db = number(run, "box_db", &name)?;
        let kbps = number(run, "kbps", &name)?;
        match run["equivalent_kbps"].as_f64() {
            Some(e) => {
                let _ = writeln!(
                    text,
                    "| {label} | {box_db:.2} | {e:.0} kbit/s | {:.2}x |",
                    e / kbps
                );
            }
            None => {
                let _ = writeln!(text, "| {label} | {box_db:.2} | – | – |");
            }
        }
        found = true;
    }
    if !found {
        return Err(format!("{name}: no run at 400 kbit/s"));
    }
    let _ = write!(
        text,
        "\nlibx264 CBR on the North Sea video's labelled frames; BENCHMARKS.md, \"The \
         encoder\", has every run. Reproduce: `{}` (commit {}).",
        file["provenance"]["command"].as_str().unwrap_or("?"),
        file["provenance"]["commit"].as_str().unwrap_or("unknown")
    );
    Ok(text)
}

/// The rectangle limits of the `regions` table: the result file's suffix under
/// `results/regions/STEM-` and the column's title.
pub const REGION_LIMITS: [(&str, &str); 4] = [
    ("max-rois-8", "merge + max_rois 8"),
    ("max-regions-4", "max_regions 4"),
    ("max-regions-8", "max_regions 8"),
    ("max-regions-16", "max_regions 16"),
];

/// `regions`: the built-in autoencoder's R@1 / R@2 / R@5 per scene with no limit on the
/// rectangles (the recall table's files), with today's way to get few rectangles
/// (merging, the best 8 kept) and with the region limit at 4, 8 and 16.
fn regions(root: &Path) -> Result<String, String> {
    let mut text = String::from("| scene | no limit |");
    for (_, title) in REGION_LIMITS {
        let _ = write!(text, " {title} |");
    }
    let _ = writeln!(text, "\n|{}", "---|".repeat(REGION_LIMITS.len() + 2));
    let mut files = Vec::new();
    for &(stem, label) in SCENES.iter() {
        let unlimited = format!("results/recall/{stem}.json");
        let value = load(root, &unlimited)?;
        let _ = write!(
            text,
            "| {label} | {} |",
            regions_cell(&value["detectors"]["autoencoder"], &unlimited)?
        );
        files.push((unlimited, value));
        for (suffix, _) in REGION_LIMITS {
            let name = format!("results/regions/{stem}-{suffix}.json");
            let value = load(root, &name)?;
            let _ = write!(
                text,
                " {} |",
                regions_cell(&value["detectors"]["autoencoder"], &name)?
            );
            files.push((name, value));
        }
        text += "\n";
    }
    text += "\nThe built-in autoencoder at its defaults: R@1 / R@2 / R@5, and in brackets the \
             share of the frame the rectangles of the 5% budget cover (their union, mean \
             over frames). No limit: one rectangle per selected cell. merge + max_rois 8: \
             touching cells merged and the best 8 kept (their boxes may cover more than the \
             cells). max_regions N: at most N rectangles whose union holds no more cells than \
             the selection.\n\n";
    let refs: Vec<(String, &Value)> = files.iter().map(|(n, v)| (n.clone(), v)).collect();
    text += &provenance(&refs)?;
    Ok(text)
}

/// "R@1 / R@2 / R@5 (area)" of an entry, with the 5% budget's covered share.
fn regions_cell(entry: &Value, file: &str) -> Result<String, String> {
    let area = number(entry, "area_share", file)?;
    Ok(format!(
        "{} ({:.1}%)",
        recall_cell(entry, file)?,
        100.0 * area
    ))
}

/// `server-load`: the benchmark server's load test, every run of every round
/// (`scripts/server-load.sh`), and each build's median page p99 with their ratio.
fn server_load(root: &Path) -> Result<String, String> {
    let name = "results/server-load.json".to_string();
    let file = load(root, &name)?;
    let runs = array(&file, "runs", &name)?;
    let mut text = String::from(
        "| build | page requests | errors | p50 | p99 | max | uploads accepted | \
         upload answer p50 / max | all scored after |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let mut p99: Vec<(String, Vec<f64>)> = Vec::new();
    for run in runs {
        let label = run["label"].as_str().unwrap_or("?").to_string();
        let n = |key: &str| number(run, key, &name);
        let _ = writeln!(
            text,
            "| {label} | {:.0} | {:.0} | {:.1} ms | {:.1} ms | {:.1} ms | {:.0} of {:.0} | {:.0} / {:.0} ms | {:.1} s |",
            n("page_requests")?,
            n("page_errors")?,
            n("p50_ms")?,
            n("p99_ms")?,
            n("max_ms")?,
            n("uploads_accepted")?,
            n("uploads")?,
            n("upload_p50_ms")?,
            n("upload_max_ms")?,
            n("scored_after_s")?
        );
        match p99.iter_mut().find(|(l, _)| *l == label) {
            Some((_, values)) => values.push(n("p99_ms")?),
            None => p99.push((label, vec![n("p99_ms")?])),
        }
    }
    let median = |values: &[f64]| {
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let half = sorted.len() / 2;
        if sorted.len().is_multiple_of(2) {
            (sorted[half - 1] + sorted[half]) / 2.0
        } else {
            sorted[half]
        }
    };
    let medians: Vec<String> = p99
        .iter()
        .map(|(label, values)| format!("{label} {:.1} ms", median(values)))
        .collect();
    let _ = write!(
        text,
        "\nRuns in the order they ran (each round runs every build once). Page p99, the \
         median of each build's runs: {}",
        medians.join(", ")
    );
    if let [(_, before), (_, after)] = &p99[..] {
        let _ = write!(text, " ({:.2}x)", median(after) / median(before));
    }
    text += ".\n\n";
    text += &provenance(&[(name.clone(), &file)])?;
    Ok(text)
}

/// The table of one block name.
pub fn render(root: &Path, name: &str) -> Result<String, String> {
    match name {
        "recall" => recall(root),
        "recall-sequences" => recall_sequences(root),
        "recall-seagull-parts" => recall_seagull_parts(root),
        "regions" => regions(root),
        "speed" => speed(root),
        "speed-stages" => speed_stages(root),
        "threads" => threads(root),
        "encode" => encode(root),
        "encode-gain" => encode_gain(root),
        "server-load" => server_load(root),
        _ => Err(format!("unknown table {name:?}")),
    }
}

const START: &str = "<!-- figures ";
const END: &str = "<!-- /figures -->";

/// A document's text with every marked table made anew from the result files.
pub fn regenerate(root: &Path, text: &str, document: &str) -> Result<String, String> {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find(START) {
        let header_end = rest[start..]
            .find("-->")
            .map(|i| start + i + 3)
            .ok_or_else(|| format!("{document}: an unclosed figures marker"))?;
        let name = rest[start + START.len()..header_end - 3].trim();
        let end = rest[header_end..]
            .find(END)
            .map(|i| header_end + i)
            .ok_or_else(|| format!("{document}: figures {name} has no {END}"))?;
        out += &rest[..header_end];
        out += "\n";
        out += &render(root, name).map_err(|e| format!("{document}, figures {name}: {e}"))?;
        out += "\n";
        out += END;
        rest = &rest[end + END.len()..];
    }
    out += rest;
    Ok(out)
}

/// Regenerates every document's tables; with `check`, writes nothing and returns an
/// error naming the documents that differ. Returns the documents it changed.
pub fn update(root: &Path, check: bool) -> Result<Vec<PathBuf>, String> {
    let mut changed = Vec::new();
    for document in DOCUMENTS {
        let path = root.join(document);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let new = regenerate(root, &text, document)?;
        if new != text {
            if !check {
                std::fs::write(&path, &new)
                    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            }
            changed.push(path);
        }
    }
    if check && !changed.is_empty() {
        return Err(format!(
            "these documents' tables differ from the result files under results/ \
             (run `mroi figures` and commit both): {}",
            changed
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok(changed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A repository of one document and one speed file, in a folder of its own.
    fn tree(total_ms: f64) -> PathBuf {
        let root =
            std::env::temp_dir().join(format!("mroi-figures-{}-{}", std::process::id(), total_ms));
        std::fs::create_dir_all(root.join("results")).unwrap();
        let rows: Vec<Value> = DETECTORS
            .iter()
            .map(|(key, _)| {
                serde_json::json!({"width": 1920, "height": 1080, "detector": key,
                    "color_contrast": "auto", "downscale": 0, "label": key,
                    "total_ms": total_ms, "memcpy_ms": 0.5, "stage_ms": {"motion": 0.1}})
            })
            .collect();
        let file = serde_json::json!({"provenance": {"command": "mroi bench --json x",
            "commit": "abc", "cpu": "a CPU", "threads": 2, "date": "2026-12-24"},
            "runs": 5, "rows": rows});
        std::fs::write(root.join("results/speed.json"), file.to_string()).unwrap();
        root
    }

    #[test]
    fn a_marked_table_follows_its_result_file_and_the_check_sees_a_stale_one() {
        let root = tree(2.25);
        let text = "intro\n<!-- figures speed -->\nold table\n<!-- /figures -->\nafter\n";
        let new = regenerate(&root, text, "doc").unwrap();
        assert!(new.starts_with("intro\n<!-- figures speed -->\n| detector |"));
        assert!(new.contains("| gmm | 2.25 (4x) |"), "{new}");
        assert!(new.contains("`mroi bench --json x`"));
        assert!(new.ends_with("<!-- /figures -->\nafter\n"));
        // Regenerating what was generated changes nothing.
        assert_eq!(regenerate(&root, &new, "doc").unwrap(), new);
        // A changed result file changes the table.
        let other = tree(3.0);
        assert_ne!(regenerate(&other, &new, "doc").unwrap(), new);
        for root in [root, other] {
            std::fs::remove_dir_all(root).ok();
        }
    }

    #[test]
    fn a_broken_marker_or_a_missing_file_is_an_error_not_an_empty_table() {
        let root = tree(1.0);
        assert!(regenerate(&root, "<!-- figures speed -->\nno end", "doc").is_err());
        assert!(regenerate(&root, "<!-- figures nonsense -->\n<!-- /figures -->", "doc").is_err());
        assert!(regenerate(&root, "<!-- figures recall -->\n<!-- /figures -->", "doc").is_err());
        std::fs::remove_dir_all(root).ok();
    }
}
