//! `mroi`: command-line tools around libmaritime_roi, one subcommand each: `synth`
//! (synthetic clips), `composite` (labelled clips from real pixels), `bench` (per-stage
//! speed), `eval` (the paper's metrics on labelled folders), `recall` (the C demo's
//! rectangles against a clip's truth), `model-bench` and `hook-bench` (the autoencoder's
//! executor and backend path), `encode-bench` (the rectangles' effect on an encoded
//! stream), `export-model`, `retarget-model` and `model-run` (models per the contract). `mroi --help` prints every option.

use maritime_roi::{DetectorKind, LocalContrast, Motion};
use mroi_tools::clip::ClipWriter;
use mroi_tools::synth::{Params, Sun, Synth};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const USAGE: &str = "usage: mroi synth --out DIR [--width W] [--height H] [--frames N] [--seed S]
                  [--altitude M] [--pitch-deg D] [--roll-deg R] [--focal PX]
                  [--swimmers N] [--boats N] [--sun ELEVATION,AZIMUTH[,END_AZIMUTH]] [--wind 5]
  Writes DIR/clip.y4m (I420), DIR/attitude.csv (one line per frame, SI units),
  DIR/truth.jsonl (boxes per frame) and DIR/clip.json (size, frames, focal length).
       mroi composite --dataset DIR --background FILE.jpg[,FILE.jpg...] --window X,Y,W,H --out DIR
                  [--frames 24] [--objects 14] [--seed 1] [--scale 0.5] [--pan 3,1.5]
                  [--wave 1.5] [--saturation 1] [--holdout-last N]
                  [--boxes X,Y,W,H,CATEGORY[;...]]
  A labelled clip from real pixels: the dataset's labelled objects (without the last N
  frames of its longest video) pasted, drifting and bobbing, into an object-free window
  of a real frame (or of a real video's frames, one per output frame, cycling: several
  --background files), with camera pan and moving water. --saturation 0 pastes each object's
  brightness only, on the water's colour. --boxes labels the frame's own
  objects (boxes in the background image's pixels, each wholly inside the window: a box
  that is not is refused), which then move with its water; --objects 0 pastes none.
       mroi motion --input CLIP.y4m
  The camera-motion estimate of every frame's luma against the one before, as the
  library makes it on analysis frames (dx and dy per line; the trainer's port is checked
  against it).
       mroi recall --truth TRUTH.jsonl --rois ROIS.jsonl
  How many of a clip's objects the C demo's rectangles found (the paper's rule).
       mroi bench [--sizes 1920x1080,3840x2160] [--detectors frame_diff,mean_filter,gmm]
                  [--downscales 0] [--color-contrast auto[,on,off]] [--threads 1[,2]] [--runs 100] [--glitter 0|1] [--json OUT.json]
  Median per-frame and per-stage milliseconds on synthetic frames, next to one memcpy.
       mroi eval --dataset DIR [--detectors frame_diff,mean_filter,gmm] [--json OUT.json]
                 [--plot OUT.svg] [--dump-rois ROIS.jsonl] [--pictures DIR] [--picture-frame 1|0] [--picture-frames N,N,...]
                 [--focal-length-px F] [--progress true|false]
                 [--holdout-last N (only the last N frames of the longest sequence)]
                 [--video-frames START..END (only frames numbered START to END-1 in their video)]
                 [--model FILE.onnx (re-targeted to each sequence)] [--momentum 2] [--noise-passes 3] [--calibrate 0|1] [--whole-objects 0|P (percent of the cells)] [--motion auto|on|off] [--color-contrast auto|on|off] [--local-contrast auto|on|off] [--scale-fit 0|1] [--merge 0|1] [--max-rois 0|N] [--max-regions 0|N] [--warmup 0]
       mroi eval --dataset DIR[,DIR...] --predictions ROIS.jsonl [--warmup 0] [--json OUT.json] [--plot OUT.svg]
                 scores a predictions file (--dump-rois format) as the benchmark server does
  The paper's metrics (R@5%..R@95%, AR, boxes with and without merging, err_b/err_r)
  through the library on a SeaDronesSee/COCO folder (annotations.json + images/) or a
  folder from mroi synth. The plot defaults to the JSON path with .svg.
       mroi figures [--check]
  Rewrites the tables of measured figures in README.md, BENCHMARKS.md and
  models/README.md from the result files under results/ (run in the repository root);
  --check writes nothing and fails where a document differs.
       mroi model-bench [--sizes 960x544,1920x1088] [--runs 10] [--decoder-kernel 3] [--model FILE]
  The autoencoder's time in the library's executor and in tract's plan.
       mroi hook-bench [--runs 50] [--size 3840x2160]
  The GPU backend path's own work per frame (4K by default), with a hook whose infer does nothing
  (and the same with the portable code paths, cfg.simd = off), for the built-in luma
  model and an RGB model.
       mroi encode-bench --dataset DIR [--roi-encode c_examples/roi_encode] [--out out/encode-bench]
                  [--kbps 200,400,800] [--ladder 100,...,6400] [--detectors frame_diff,mean_filter,gmm,autoencoder]
                  [--frames 0..] [--fps 2] [--focal-length-px F] [--qp-offset -8] [--roi-args \"--bandwidth 0.05\"] [--json OUT.json]
  The rectangles' effect on an encoded stream (c_examples/roi_encode, libx264 CBR) on the
  longest sequence (its frames START..END): bitrate,
  whole-frame PSNR, PSNR and SSIM inside the truth boxes, macroblocks offset and time per
  frame, for no ROI (a bitrate ladder), each detector and the ground-truth oracle, with the
  equivalent no-ROI bitrate; writes OUT/encode-bench.md and OUT/rate-quality.svg.
       mroi export-model --out FILE.onnx [--width 960] [--height 540] [--seed 1] [--history 4] [--decoder-kernel 3]
                         [--channels 1|3] [--skips none|add|add-before-activation|concat] [--int8 0|1] [--scale 0|1]
  The paper's base architecture with random weights, per the model contract (luma or RGB,
  optionally U-Net skips, an int8 QDQ graph, a predicted scale).
       mroi retarget-model --model FILE.onnx --out FILE.onnx [--width 960] [--height 544]
  A model of the executor's family re-targeted to another input size (its weights do not
  depend on the size), as the library re-targets its built-in model.
       mroi check-model FILE.onnx
  A vendor's model file checked offline against the reference: what mroi_create checks
  (contract metadata, the executor's family, output shape), then tract's load, type-check
  and optimisation for the contract's input shape, and the executor's output against
  tract's on one input (relative L2 at most 1e-5; 1e-2 on the int8 integer path).
       mroi model-run --model FILE.onnx --input IN.f32 --output OUT.f32
  Checks a model as mroi_create does and runs it in the library's executor on a raw
  little-endian f32 [n*C, H, W] tensor; writes the [C, H, W] prediction ([2C, H, W]:
  prediction and scale, for mroi.output = prediction_scale).
       mroi serve --annotations DIR[,DIR...] --db sqlite://FILE [--listen 127.0.0.1:8080] [--warmup 4]
  The benchmark server (the workspace member `server`, binary mroi-server beside mroi):
  register a method, upload predictions, scored as mroi eval --predictions scores them
  against annotations that are never served; `mroi serve --help` for its options.";

/// `--key value` options after the subcommand.
struct Options {
    values: HashMap<String, String>,
}

impl Options {
    fn parse(args: &[String], known: &[&str]) -> Result<Self, String> {
        let mut values = HashMap::new();
        let mut iter = args.iter();
        while let Some(arg) = iter.next() {
            let key = arg
                .strip_prefix("--")
                .ok_or_else(|| format!("unexpected argument {arg:?}"))?;
            if !known.contains(&key) {
                return Err(format!("unknown option --{key}"));
            }
            let value = iter
                .next()
                .ok_or_else(|| format!("--{key} needs a value"))?;
            values.insert(key.to_string(), value.clone());
        }
        Ok(Self { values })
    }

    fn get<T: std::str::FromStr>(&self, key: &str, default: T) -> Result<T, String> {
        Ok(self.optional(key)?.unwrap_or(default))
    }

    /// The option's value, `None` when it was not given.
    fn optional<T: std::str::FromStr>(&self, key: &str) -> Result<Option<T>, String> {
        self.values
            .get(key)
            .map(|text| {
                text.parse()
                    .map_err(|_| format!("--{key}: {text:?} is not a valid value"))
            })
            .transpose()
    }

    /// The option's comma-separated paths; `missing` is the message when it was not given.
    fn paths(&self, key: &str, missing: &str) -> Result<Vec<PathBuf>, String> {
        let text = self.values.get(key).ok_or(missing)?;
        Ok(text.split(',').map(PathBuf::from).collect())
    }

    /// The three-way switch's value ([`switch`]), `None` when it was not given.
    fn switch<T: Copy>(&self, key: &str, values: [T; 3]) -> Result<Option<T>, String> {
        self.values
            .get(key)
            .map(|text| switch(key, text, values))
            .transpose()
    }
}

fn synth(args: &[String]) -> Result<(), String> {
    let known = [
        "out",
        "width",
        "height",
        "frames",
        "seed",
        "altitude",
        "pitch-deg",
        "roll-deg",
        "focal",
        "swimmers",
        "boats",
        "sun",
        "wind",
    ];
    let options = Options::parse(args, &known)?;
    let out: PathBuf = options
        .values
        .get("out")
        .ok_or("synth needs --out DIR")?
        .into();
    let defaults = Params::default();
    let params = Params {
        width: options.get("width", defaults.width)?,
        height: options.get("height", defaults.height)?,
        frames: options.get("frames", defaults.frames)?,
        seed: options.get("seed", defaults.seed)?,
        altitude_m: options.get("altitude", defaults.altitude_m)?,
        pitch_deg: options.get("pitch-deg", defaults.pitch_deg)?,
        roll_amplitude_deg: options.get("roll-deg", defaults.roll_amplitude_deg)?,
        focal_length_px: options.get("focal", defaults.focal_length_px)?,
        swimmers: options.get("swimmers", defaults.swimmers)?,
        boats: options.get("boats", defaults.boats)?,
        drift_px: defaults.drift_px,
        sun: match options.values.get("sun") {
            Some(text) => Some(sun(text, options.get("wind", 5.0f32)?)?),
            None => None,
        },
    };
    if params.width < 16
        || params.height < 16
        || !params.width.is_multiple_of(2)
        || !params.height.is_multiple_of(2)
    {
        return Err("--width and --height must be even and at least 16".into());
    }
    if params.width > 8192 || params.height > 8192 || params.frames == 0 {
        return Err("--width/--height at most 8192, --frames at least 1".into());
    }
    let synth = Synth::new(params.clone());
    let mut clip = ClipWriter::create(&out, params.width, params.height)?;
    for t in 0..params.frames {
        let frame = synth.frame(t);
        clip.push(&frame.yuv, &frame.truth, Some(frame.attitude))?;
    }
    let objects = clip.objects;
    clip.finish(serde_json::json!({
        "width": params.width,
        "height": params.height,
        "fps": 30,
        "focal_length_px": params.focal(),
        "seed": params.seed,
    }))?;
    println!(
        "synth: {} frames of {}x{} with {objects} object boxes, focal length {} px -> {}",
        params.frames,
        params.width,
        params.height,
        params.focal(),
        out.display()
    );
    Ok(())
}

/// `--sun ELEVATION,AZIMUTH[,END_AZIMUTH]` (degrees) and the wind (m/s) as a [`Sun`].
fn sun(text: &str, wind_m_s: f32) -> Result<Sun, String> {
    let numbers: Vec<f32> = text
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--sun {text:?}: expected ELEVATION,AZIMUTH[,END_AZIMUTH]"))?;
    let (elevation_deg, azimuth_deg, end_azimuth_deg) = match numbers[..] {
        [e, a] => (e, a, a),
        [e, a, end] => (e, a, end),
        _ => {
            return Err(format!(
                "--sun {text:?}: expected ELEVATION,AZIMUTH[,END_AZIMUTH]"
            ))
        }
    };
    if !(0.0..=90.0).contains(&elevation_deg)
        || !azimuth_deg.is_finite()
        || !end_azimuth_deg.is_finite()
    {
        return Err(format!(
            "--sun {text:?}: the elevation must be 0-90 degrees"
        ));
    }
    if !(0.0..=30.0).contains(&wind_m_s) {
        return Err("--wind must be 0-30 m/s".into());
    }
    Ok(Sun {
        elevation_deg,
        azimuth_deg,
        end_azimuth_deg,
        wind_m_s,
    })
}

/// Two comma-separated numbers.
fn pair(text: &str, what: &str) -> Result<(f32, f32), String> {
    let (a, b) = text
        .split_once(',')
        .ok_or_else(|| format!("--{what} {text:?}: expected A,B"))?;
    let number = |t: &str| {
        t.trim()
            .parse::<f32>()
            .map_err(|_| format!("--{what} {text:?}: {t:?} is not a number"))
    };
    Ok((number(a)?, number(b)?))
}

/// `--boxes X,Y,W,H,CATEGORY;...` (background image pixels) as boxes in the window's
/// pixels; boxes that do not lie wholly inside the window are refused, not cut.
fn background_boxes(
    text: &str,
    (wx, wy, ww, wh): (usize, usize, usize, usize),
) -> Result<Vec<mroi_tools::synth::Truth>, String> {
    let mut boxes = Vec::new();
    for item in text.split(';').filter(|t| !t.trim().is_empty()) {
        let values: Vec<f32> = item
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<f32>()
                    .ok()
                    .filter(|v| v.is_finite() && *v >= 0.0)
                    .ok_or(format!("--boxes: {v:?} is not a number >= 0"))
            })
            .collect::<Result<_, String>>()?;
        let [x, y, w, h, category] = values[..] else {
            return Err(format!("--boxes: {item:?} needs X,Y,W,H,CATEGORY"));
        };
        let inside = x >= wx as f32
            && y >= wy as f32
            && x + w <= (wx + ww) as f32
            && y + h <= (wy + wh) as f32;
        if w <= 0.0 || h <= 0.0 || !inside || category.fract() != 0.0 {
            return Err(format!(
                "--boxes: {item:?} is not a box inside the window with a whole category"
            ));
        }
        boxes.push(mroi_tools::synth::Truth {
            x: x - wx as f32,
            y: y - wy as f32,
            w,
            h,
            category: category as u32,
        });
    }
    Ok(boxes)
}

fn composite(args: &[String]) -> Result<(), String> {
    use mroi_tools::composite::{patches, rgb_to_i420, Composite, Params, Rgb};
    let options = Options::parse(
        args,
        &[
            "dataset",
            "background",
            "window",
            "out",
            "frames",
            "objects",
            "seed",
            "scale",
            "pan",
            "wave",
            "saturation",
            "holdout-last",
            "boxes",
        ],
    )?;
    let required = |key: &str| {
        options
            .values
            .get(key)
            .map(PathBuf::from)
            .ok_or(format!("composite needs --{key}"))
    };
    let (dataset_dir, out) = (required("dataset")?, required("out")?);
    let background_paths = options.paths("background", "composite needs --background")?;
    let window: Vec<usize> = options
        .values
        .get("window")
        .ok_or("composite needs --window X,Y,W,H")?
        .split(',')
        .map(|v| {
            v.trim()
                .parse()
                .map_err(|_| format!("--window: {v:?} is not a number"))
        })
        .collect::<Result<_, String>>()?;
    let [x, y, w, h] = window[..] else {
        return Err("--window needs four numbers X,Y,W,H".into());
    };
    let defaults = Params::default();
    let params = Params {
        frames: options.get("frames", defaults.frames)?,
        objects: options.get("objects", defaults.objects)?,
        seed: options.get("seed", defaults.seed)?,
        scale: options.get("scale", defaults.scale)?,
        pan_px: match options.values.get("pan") {
            Some(text) => pair(text, "pan")?,
            None => defaults.pan_px,
        },
        wave_px: options.get("wave", defaults.wave_px)?,
        saturation: options.get("saturation", defaults.saturation)?,
        background_objects: match options.values.get("boxes") {
            Some(text) => background_boxes(text, (x, y, w, h))?,
            None => Vec::new(),
        },
        ..defaults
    };
    if !(params.scale > 0.05 && params.scale <= 2.0) || params.frames == 0 || params.frames > 1000 {
        return Err("--scale must be in (0.05, 2], --frames in 1..1000".into());
    }
    if !(0.0..=1.0).contains(&params.saturation) {
        return Err("--saturation must be in 0..=1".into());
    }
    let dataset = mroi_tools::dataset::Dataset::load(&dataset_dir)?;
    let objects = patches(&dataset, options.get("holdout-last", 0usize)?)?;
    let backgrounds = background_paths
        .iter()
        .map(|path| {
            let (bw, bh, pixels) = mroi_tools::dataset::read_jpeg(path)?;
            Rgb {
                width: bw as usize,
                height: bh as usize,
                pixels,
            }
            .crop((x, y, w, h))
        })
        .collect::<Result<Vec<_>, String>>()?;
    let patch_count = objects.len();
    let composite = Composite::new(params.clone(), backgrounds, objects)?;
    let (width, height) = composite.size;
    let mut clip = ClipWriter::create(&out, width as u32, height as u32)?;
    for t in 0..params.frames {
        let (frame, truth) = composite.frame(t);
        clip.push(&rgb_to_i420(&frame), &truth, None)?;
    }
    let boxes = clip.objects;
    clip.finish(serde_json::json!({
        "width": width,
        "height": height,
        "fps": 30,
        "composite": {
            "background": background_paths
                .iter()
                .map(|path| path.display().to_string())
                .collect::<Vec<_>>()
                .join(","),
            "window": [x, y, w, h],
            "objects_from": dataset_dir.display().to_string(),
            "seed": params.seed,
            "scale": params.scale,
            "pan_px": [params.pan_px.0, params.pan_px.1],
            "wave_px": params.wave_px,
            "saturation": params.saturation,
            "background_boxes": params.background_objects.len(),
        },
    }))?;
    println!(
        "composite: {} frames of {width}x{height}, {boxes} boxes of {} pasted objects (from {patch_count} labelled boxes) and {} of the background -> {}",
        params.frames,
        params.objects,
        params.background_objects.len(),
        out.display()
    );
    Ok(())
}

fn recall(args: &[String]) -> Result<(), String> {
    let options = Options::parse(args, &["truth", "rois"])?;
    let read = |key: &str| {
        let path = options
            .values
            .get(key)
            .ok_or(format!("recall needs --{key} FILE"))?;
        std::fs::read_to_string(path).map_err(|e| format!("cannot read {path}: {e}"))
    };
    let recall = mroi_tools::metric::clip_recall(&read("truth")?, &read("rois")?)?;
    println!(
        "recall: {} of {} objects found ({:.1}%) in the {} frames with rectangles \
         (an object counts when the rectangles cover at least half of its box; \
         {} first frames filled the detector's history)",
        recall.found,
        recall.objects,
        100.0 * recall.found as f64 / recall.objects.max(1) as f64,
        recall.frames,
        recall.frames_without
    );
    Ok(())
}

/// The range `START..END` of option `--key` (END left out: `open_end`).
fn range<T: std::str::FromStr>(
    key: &str,
    text: &str,
    open_end: T,
) -> Result<std::ops::Range<T>, String> {
    let (start, end) = text
        .split_once("..")
        .ok_or(format!("--{key} takes START..END (END may be left out)"))?;
    let number = |v: &str| {
        v.parse::<T>()
            .map_err(|_| format!("--{key}: {v:?} is not a number"))
    };
    let start = number(start)?;
    let end = if end.is_empty() {
        open_end
    } else {
        number(end)?
    };
    Ok(start..end)
}

/// Writes a result file (pretty JSON) and says where it went.
fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n")
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    println!("results: {}", path.display());
    Ok(())
}

/// The library's value for the three-way switch `--option`'s `auto`, `on` (`1`) or `off`
/// (`0`), given as `[auto, on, off]`.
fn switch<T: Copy>(option: &str, text: &str, [auto, on, off]: [T; 3]) -> Result<T, String> {
    match text {
        "auto" => Ok(auto),
        "on" | "1" => Ok(on),
        "off" | "0" => Ok(off),
        _ => Err(format!("--{option} takes auto, on or off, not {text:?}")),
    }
}

/// [`switch`]'s values of the colour contrast.
const COLOR_CONTRAST: [maritime_roi::ColorContrast; 3] = [
    maritime_roi::ColorContrast::Auto,
    maritime_roi::ColorContrast::On,
    maritime_roi::ColorContrast::Off,
];

fn bench(args: &[String]) -> Result<(), String> {
    let options = Options::parse(
        args,
        &[
            "sizes",
            "detectors",
            "downscales",
            "color-contrast",
            "runs",
            "json",
            "glitter",
            "threads",
        ],
    )?;
    let sizes: Vec<(u32, u32)> = options
        .get("sizes", "1920x1080,3840x2160".to_string())?
        .split(',')
        .map(|s| {
            let (w, h) = s.split_once('x').ok_or(format!("size {s:?} is not WxH"))?;
            Ok((
                w.parse().map_err(|_| format!("bad width in {s:?}"))?,
                h.parse().map_err(|_| format!("bad height in {s:?}"))?,
            ))
        })
        .collect::<Result<_, String>>()?;
    let detectors: Vec<DetectorKind> = options
        .get("detectors", "frame_diff,mean_filter,gmm".to_string())?
        .split(',')
        .map(|name| DetectorKind::from_name(name).ok_or(format!("unknown detector {name:?}")))
        .collect::<Result<_, String>>()?;
    let downscales: Vec<u32> = options
        .get("downscales", "0".to_string())?
        .split(',')
        .map(|d| d.parse().map_err(|_| format!("bad downscale {d:?}")))
        .collect::<Result<_, String>>()?;
    let colors: Vec<maritime_roi::ColorContrast> = options
        .get("color-contrast", "auto".to_string())?
        .split(',')
        .map(|name| switch("color-contrast", name, COLOR_CONTRAST))
        .collect::<Result<_, String>>()?;
    let threads: Vec<u32> = options
        .get("threads", "1".to_string())?
        .split(',')
        .map(|t| t.parse().map_err(|_| format!("bad thread count {t:?}")))
        .collect::<Result<_, String>>()?;
    let runs = options.get("runs", 100usize)?;
    let glitter = options.get("glitter", 0u8)? == 1;
    let measured = mroi_tools::bench::measure(
        &sizes,
        &detectors,
        &downscales,
        &colors,
        &threads,
        runs,
        glitter,
    )?;
    println!("{}", mroi_tools::bench::table(&measured));
    if let Some(path) = options.values.get("json") {
        write_json(Path::new(path), &mroi_tools::bench::json(&measured, runs))?;
    }
    Ok(())
}

/// `mroi eval --predictions FILE`: a predictions file scored against the datasets'
/// annotations, as the benchmark server scores an upload (`mroi_tools::predictions`).
fn eval_predictions(options: &Options, roots: &[PathBuf], path: &Path) -> Result<(), String> {
    let datasets = roots
        .iter()
        .map(|root| mroi_tools::dataset::Dataset::load(root))
        .collect::<Result<Vec<_>, _>>()?;
    let benchmark =
        mroi_tools::predictions::Benchmark::new(&datasets, options.get("warmup", 0usize)?)?;
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let (predictions, scores) = benchmark
        .evaluate(&text)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let method = predictions.method.unwrap_or_else(|| {
        path.file_stem()
            .map_or("predictions".into(), |s| s.to_string_lossy().into_owned())
    });
    println!(
        "{} scored frames ({} lines for warm-up frames left out), {} objects\n",
        scores.frames, scores.lines_not_scored, scores.objects
    );
    println!("{}", scores.table(&method));
    if let Some(json) = options.values.get("json") {
        let mut value = scores.json();
        value["method"] = method.clone().into();
        write_json(Path::new(json), &value)?;
    }
    if let Some(plot) = options.values.get("plot") {
        let curve = mroi_tools::plot::Curve {
            name: method.clone(),
            recall: std::array::from_fn(|i| scores.recall(i)),
            average_recall: scores.average_recall(),
        };
        let svg = mroi_tools::plot::curves_svg(&[curve], &format!("Area recall of {method}"));
        std::fs::write(plot, svg).map_err(|e| format!("cannot write {plot}: {e}"))?;
        println!("plot: {plot}");
    }
    Ok(())
}

fn eval(args: &[String]) -> Result<(), String> {
    let options = Options::parse(
        args,
        &[
            "dataset",
            "detectors",
            "json",
            "plot",
            "dump-rois",
            "pictures",
            "picture-frame",
            "picture-frames",
            "focal-length-px",
            "progress",
            "model",
            "momentum",
            "noise-passes",
            "calibrate",
            "whole-objects",
            "motion",
            "color-contrast",
            "local-contrast",
            "scale-fit",
            "merge",
            "max-rois",
            "max-regions",
            "warmup",
            "predictions",
            "holdout-last",
            "video-frames",
        ],
    )?;
    let roots = options.paths("dataset", "eval needs --dataset DIR[,DIR...]")?;
    if let Some(path) = options.values.get("predictions") {
        return eval_predictions(&options, &roots, Path::new(path));
    }
    let detectors: Vec<DetectorKind> = options
        .get("detectors", "frame_diff,mean_filter,gmm".to_string())?
        .split(',')
        .map(|name| {
            DetectorKind::from_name(name).ok_or(format!(
                "unknown detector {name:?} (frame_diff, mean_filter, gmm, autoencoder)"
            ))
        })
        .collect::<Result<_, String>>()?;
    let focal = options
        .values
        .get("focal-length-px")
        .map(|f| f.parse::<f32>())
        .transpose()
        .map_err(|_| "--focal-length-px: not a number")?;
    let pictures_dir = options.values.get("pictures").map(PathBuf::from);
    // 0: the heat map on black, without the frame's pixels (for pictures published
    // where the footage itself may not be).
    let picture_frame = options.get("picture-frame", 1u8)? == 1;
    let eval_options = mroi_tools::eval::Options {
        detectors,
        focal_length_px: focal,
        progress: options.get(
            "progress",
            std::io::IsTerminal::is_terminal(&std::io::stderr()),
        )?,
        pictures: if pictures_dir.is_some() { 3 } else { 0 },
        picture_frames: match options.values.get("picture-frames") {
            Some(list) => list
                .split(',')
                .map(|n| n.trim().parse::<i64>())
                .collect::<Result<_, _>>()
                .map_err(|_| {
                    format!("--picture-frames: {list:?} is not a list of frame numbers")
                })?,
            None => Vec::new(),
        },
        model: match options.values.get("model") {
            Some(path) => Some(maritime_roi::ModelSource::Bytes(
                std::fs::read(path).map_err(|e| format!("cannot read {path}: {e}"))?,
            )),
            None => None,
        },
        warmup: options.get("warmup", 0usize)?,
        momentum: options.optional("momentum")?,
        noise_passes: options.optional("noise-passes")?,
        calibrate: options.optional::<u8>("calibrate")?.map(|v| v == 1),
        whole_objects: options.optional::<u32>("whole-objects")?,
        merge: options.optional::<u8>("merge")?.map(|v| v == 1),
        max_rois: options.optional::<u32>("max-rois")?,
        max_regions: options.optional::<u32>("max-regions")?,
        scale_fit: options.optional::<u8>("scale-fit")?.map(|v| v == 1),
        motion: options.switch("motion", [Motion::Auto, Motion::On, Motion::Off])?,
        local_contrast: options.switch(
            "local-contrast",
            [LocalContrast::Auto, LocalContrast::On, LocalContrast::Off],
        )?,
        color_contrast: options.switch("color-contrast", COLOR_CONTRAST)?,
    };
    let mut report: Option<mroi_tools::eval::Report> = None;
    let (mut frames, mut sequences) = (0, 0);
    let holdout: Option<usize> = options.optional("holdout-last")?;
    let video_frames = options
        .values
        .get("video-frames")
        .map(|text| range("video-frames", text, i64::MAX))
        .transpose()?;
    for root in &roots {
        let mut dataset = mroi_tools::dataset::Dataset::load(root)?;
        if let Some(last) = holdout {
            dataset = dataset.held_out(last)?;
        }
        if let Some(range) = &video_frames {
            dataset = dataset.video_frames(range.clone())?;
        }
        frames += dataset.frame_count();
        sequences += dataset.sequences.len();
        let part = mroi_tools::eval::evaluate(&dataset, &eval_options)?;
        match &mut report {
            Some(report) => {
                // A sequence named twice (one video split between folders) is told
                // apart by its folder's name.
                let folder = root.file_name().unwrap_or(root.as_os_str());
                report.absorb(part, &folder.to_string_lossy())
            }
            None => report = Some(part),
        }
    }
    let report = report.ok_or("eval needs --dataset DIR[,DIR...]")?;
    let name = roots
        .iter()
        .map(|r| r.display().to_string())
        .collect::<Vec<_>>()
        .join(",");
    println!("{frames} frames in {sequences} sequences of {name}\n");
    println!("{}", report.table());
    println!("Per sequence:\n\n{}", report.sequence_table());
    println!(
        "Reachable per sequence (the recall a selection of each budget's cells can reach at \
         all, cheapest objects first; a lower bound of the best possible):\n\n{}",
        report.reachable_table()
    );
    let json_path = options.values.get("json").map(PathBuf::from);
    if let Some(path) = &json_path {
        let mut value = report.json(&name);
        value["provenance"] = mroi_tools::results::provenance();
        write_json(path, &value)?;
    }
    let plot_path = options
        .values
        .get("plot")
        .map(PathBuf::from)
        .or_else(|| json_path.as_ref().map(|p| p.with_extension("svg")));
    if let Some(path) = plot_path {
        let svg = mroi_tools::plot::area_recall_svg(
            &report,
            &format!(
                "Area recall on {}",
                roots
                    .iter()
                    .map(|r| {
                        r.file_name().map_or(r.display().to_string(), |n| {
                            n.to_string_lossy().into_owned()
                        })
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        );
        std::fs::write(&path, svg).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        println!("plot: {}", path.display());
    }
    if let Some(path) = options.values.get("dump-rois").map(PathBuf::from) {
        std::fs::write(&path, report.dump_lines())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        println!("rectangles at p = 5%: {}", path.display());
    }
    if let Some(dir) = pictures_dir {
        std::fs::create_dir_all(&dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        for result in &report.results {
            for picture in &result.pictures {
                let path = dir.join(format!(
                    "{}-{}-{}.png",
                    result.detector.name(),
                    picture.sequence.replace(['/', '\\'], "_"),
                    picture.id
                ));
                mroi_tools::plot::write_picture(&path, picture, picture_frame)?;
            }
        }
        println!("pictures: {}", dir.display());
    }
    Ok(())
}

fn parse_sizes(text: &str) -> Result<Vec<(u32, u32)>, String> {
    text.split(',')
        .map(|s| {
            let (w, h) = s.split_once('x').ok_or(format!("size {s:?} is not WxH"))?;
            Ok((
                w.parse().map_err(|_| format!("bad width in {s:?}"))?,
                h.parse().map_err(|_| format!("bad height in {s:?}"))?,
            ))
        })
        .collect()
}

#[cfg(feature = "tract")]
fn model_bench(args: &[String]) -> Result<(), String> {
    let options = Options::parse(args, &["sizes", "runs", "decoder-kernel", "model"])?;
    let sizes = parse_sizes(&options.get("sizes", "960x544,1920x1088".to_string())?)?;
    let runs = options.get("runs", 10usize)?;
    let decoder_kernel = options.get("decoder-kernel", 3usize)?;
    let model = match options.get("model", String::new())? {
        path if path.is_empty() => None,
        path => Some(std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?),
    };
    println!(
        "| size | MACs | arithmetic | maritime-roi executor ms (1 thread) | (2 threads) | tract plan ms |\n|---|---:|---|---:|---:|---:|"
    );
    for (w, h) in sizes {
        let t = mroi_tools::model_bench::time(
            w as usize,
            h as usize,
            decoder_kernel,
            runs,
            model.as_deref(),
        )?;
        println!(
            "| {w}x{h} | {:.0} M | {} | {:.2} | {:.2} | {:.2} |",
            t.macs as f64 / 1e6,
            if t.int8 { "int8" } else { "f32" },
            t.ours,
            t.ours_2,
            t.tract
        );
    }
    Ok(())
}

fn hook_bench(args: &[String]) -> Result<(), String> {
    use maritime_roi::Simd;
    let options = Options::parse(args, &["runs", "size"])?;
    let runs = options.get("runs", 50usize)?;
    let (width, height) = match parse_sizes(&options.get("size", "3840x2160".to_string())?)?[..] {
        [size] => size,
        _ => return Err("hook-bench takes one --size WxH".into()),
    };
    let downscale = maritime_roi::Config::new(width, height, maritime_roi::PixelFormat::I420)
        .downscale_factor();
    println!(
        "| input frame | backend tensors | hook path's own work, ms per frame | the same with simd off |\n|---|---|---:|---:|"
    );
    // The built-in (luma) model, and an RGB model of the same layers: the ingest then
    // converts I420 to red, green and blue planes, and packs and compares three.
    let rgb = maritime_roi::model::export::onnx_bytes(&maritime_roi::model::export::Architecture {
        channels: 3,
        predicts_scale: true,
        ..maritime_roi::model::export::Architecture::base(
            (width / downscale) as usize,
            (height / downscale) as usize,
        )
    });
    for (model, name) in [(None, "luma"), (Some(rgb), "RGB")] {
        for element in [
            maritime_roi::ElementType::F32,
            maritime_roi::ElementType::F16,
        ] {
            let time = |simd| {
                mroi_tools::model_bench::hook_overhead(
                    width,
                    height,
                    element,
                    simd,
                    model.clone(),
                    runs,
                )
            };
            let (auto, off) = (time(Simd::Auto)?, time(Simd::Off)?);
            println!(
                "| {width}x{height} I420 (analysis {}x{}), {name} model | {element:?} | {auto:.2} | {off:.2} |",
                width / downscale,
                height / downscale
            );
        }
    }
    Ok(())
}

fn encode_bench(args: &[String]) -> Result<(), String> {
    use mroi_tools::encode_bench;
    let options = Options::parse(
        args,
        &[
            "dataset",
            "roi-encode",
            "out",
            "kbps",
            "ladder",
            "detectors",
            "fps",
            "focal-length-px",
            "frames",
            "qp-offset",
            "roi-args",
            "json",
        ],
    )?;
    let numbers = |key: &str, default: &str| -> Result<Vec<f64>, String> {
        options
            .get(key, default.to_string())?
            .split(',')
            .map(|v| v.parse().map_err(|e| format!("--{key} {v}: {e}")))
            .collect()
    };
    let bench = encode_bench::EncodeBenchOptions {
        dataset: options
            .values
            .get("dataset")
            .ok_or("encode-bench needs --dataset")?
            .into(),
        roi_encode: options
            .get("roi-encode", "c_examples/roi_encode".to_string())?
            .into(),
        out: options.get("out", "out/encode-bench".to_string())?.into(),
        kbps: numbers("kbps", "200,400,800")?,
        ladder_kbps: numbers(
            "ladder",
            "100,141,200,283,400,566,800,1131,1600,2263,3200,4525,6400",
        )?,
        detectors: options
            .get(
                "detectors",
                "frame_diff,mean_filter,gmm,autoencoder".to_string(),
            )?
            .split(',')
            .map(String::from)
            .collect(),
        frames: range(
            "frames",
            &options.get("frames", "0..".to_string())?,
            usize::MAX,
        )?,
        fps: (options.get("fps", 2u32)?, 1),
        focal_length_px: options.get("focal-length-px", 0.0f32)?,
        qp_offset: options.get("qp-offset", -8)?,
        roi_args: options
            .get("roi-args", String::new())?
            .split_whitespace()
            .map(String::from)
            .collect(),
    };
    let results = encode_bench::run(&bench)?;
    let table = encode_bench::markdown(&results);
    println!("{table}");
    std::fs::write(bench.out.join("encode-bench.md"), &table).map_err(|e| e.to_string())?;
    let json = options
        .values
        .get("json")
        .map_or_else(|| bench.out.join("encode-bench.json"), PathBuf::from);
    write_json(&json, &encode_bench::json(&bench, &results))?;
    let name = bench.dataset.file_name().map_or_else(
        || bench.dataset.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let title = format!(
        "{name}: libx264 CBR at {} fps, QP offset {}",
        bench.fps.0, bench.qp_offset
    );
    std::fs::write(
        bench.out.join("rate-quality.svg"),
        encode_bench::rate_quality_svg(&results, &title),
    )
    .map_err(|e| e.to_string())
}

fn figures(args: &[String]) -> Result<(), String> {
    let check = match args {
        [] => false,
        [flag] if flag == "--check" => true,
        _ => return Err("figures takes only --check".into()),
    };
    for path in mroi_tools::figures::update(Path::new("."), check)? {
        println!("regenerated {}", path.display());
    }
    Ok(())
}

fn model_run(args: &[String]) -> Result<(), String> {
    let options = Options::parse(args, &["model", "input", "output"])?;
    let path = |key: &str| -> Result<PathBuf, String> {
        Ok(options
            .values
            .get(key)
            .ok_or(format!("model-run needs --{key}"))?
            .into())
    };
    let (n, c, w, h) =
        mroi_tools::model_bench::run_file(&path("model")?, &path("input")?, &path("output")?)?;
    println!("history {n}, channels {c}, {w}x{h}");
    Ok(())
}

#[cfg(feature = "tract")]
fn check_model(args: &[String]) -> Result<(), String> {
    let [path] = args else {
        return Err("check-model needs one FILE.onnx".into());
    };
    let check = mroi_tools::model_bench::check_file(std::path::Path::new(path))?;
    let info = &check.info;
    println!(
        "{path}: history {}, {} channels ({}), {}x{}, {} layers{}",
        info.history,
        info.channels,
        info.color,
        info.width,
        info.height,
        check.layers,
        if check.quantized { ", int8 QDQ" } else { "" }
    );
    println!("tract loads, type-checks and optimises it; output shape as the contract's");
    println!(
        "executor against tract: float path {:.1e} relative L2 (at most {:.0e})",
        check.float_distance,
        mroi_tools::model_bench::FLOAT_TOLERANCE
    );
    if let Some(d) = check.int8_distance {
        println!(
            "executor against tract: integer path {d:.1e} relative L2 (at most {:.0e})",
            mroi_tools::model_bench::INT8_TOLERANCE
        );
    }
    println!("ok");
    Ok(())
}

fn motion(args: &[String]) -> Result<(), String> {
    let options = Options::parse(args, &["input"])?;
    let input: PathBuf = options
        .values
        .get("input")
        .ok_or("motion needs --input")?
        .into();
    let file = std::fs::File::open(&input).map_err(|e| format!("{}: {e}", input.display()))?;
    let mut reader = mroi_tools::y4m::Reader::new(std::io::BufReader::new(file))
        .map_err(|e| format!("{}: {e}", input.display()))?;
    let (width, height) = (
        reader.header().width as usize,
        reader.header().height as usize,
    );
    let mut estimator =
        maritime_roi::MotionEstimator::new(width, height).map_err(|e| e.to_string())?;
    let mut pixels = Vec::new();
    while reader.read_frame(&mut pixels).map_err(|e| e.to_string())? {
        let luma = &pixels[..width * height];
        let (dx, dy) = estimator.estimate(luma);
        estimator.commit(luma);
        println!("{dx} {dy}");
    }
    Ok(())
}

fn export_model(args: &[String]) -> Result<(), String> {
    let options = Options::parse(
        args,
        &[
            "width",
            "height",
            "out",
            "seed",
            "history",
            "decoder-kernel",
            "channels",
            "skips",
            "int8",
            "scale",
        ],
    )?;
    let mut arch = maritime_roi::model::export::Architecture::base(
        options.get("width", 960usize)?,
        options.get("height", 540usize)?,
    );
    arch.seed = options.get("seed", 1u64)?;
    arch.history = options.get("history", 4usize)?;
    arch.decoder_kernel = options.get("decoder-kernel", 3usize)?;
    if !matches!(arch.decoder_kernel, 2 | 3) {
        return Err("--decoder-kernel must be 2 or 3".into());
    }
    arch.channels = options.get("channels", 1usize)?;
    if !matches!(arch.channels, 1 | 3) {
        return Err("--channels must be 1 (luma) or 3 (RGB)".into());
    }
    use maritime_roi::model::export::Skips;
    arch.skips = match options.values.get("skips").map(String::as_str) {
        None | Some("none") => Skips::None,
        Some("add") => Skips::Add,
        Some("add-before-activation") => Skips::AddBeforeActivation,
        Some("concat") => Skips::Concat,
        Some(other) => {
            return Err(format!(
                "--skips {other}: expected none, add, add-before-activation or concat"
            ))
        }
    };
    arch.int8 = options.get("int8", 0u8)? == 1;
    arch.predicts_scale = options.get("scale", 0u8)? == 1;
    let out: PathBuf = options
        .values
        .get("out")
        .ok_or("export-model needs --out FILE.onnx")?
        .into();
    std::fs::write(&out, maritime_roi::model::export::onnx_bytes(&arch))
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    println!(
        "{}x{} base model (random weights, seed {}) -> {}",
        arch.width,
        arch.height,
        arch.seed,
        out.display()
    );
    Ok(())
}

/// `mroi serve`: runs the benchmark server, `mroi-server` beside this binary (a
/// workspace member of its own, so that the tools need no web stack).
fn serve(args: &[String]) -> Result<(), String> {
    let me = std::env::current_exe().map_err(|e| format!("cannot find mroi's own path: {e}"))?;
    let server = me.with_file_name(format!("mroi-server{}", std::env::consts::EXE_SUFFIX));
    let status = std::process::Command::new(&server)
        .args(args)
        .status()
        .map_err(|e| {
            format!(
                "cannot start {} ({e}): build it with `cargo build --release -p mroi-server`",
                server.display()
            )
        })?;
    match status.code() {
        Some(0) => Ok(()),
        _ => Err(format!("the server stopped: {status}")),
    }
}

fn retarget_model(args: &[String]) -> Result<(), String> {
    use maritime_roi::model::network::retargeted_bytes;
    let options = Options::parse(args, &["model", "width", "height", "out"])?;
    let path: String = options.get("model", String::new())?;
    let out: String = options.get("out", String::new())?;
    if path.is_empty() || out.is_empty() {
        return Err("retarget-model needs --model FILE.onnx and --out FILE.onnx".into());
    }
    let (width, height) = (
        options.get("width", 960usize)?,
        options.get("height", 544usize)?,
    );
    let bytes = std::fs::read(&path).map_err(|e| format!("cannot read {path}: {e}"))?;
    let resized = retargeted_bytes(&bytes, width, height).map_err(|e| e.to_string())?;
    std::fs::write(&out, resized.as_deref().unwrap_or(&bytes))
        .map_err(|e| format!("cannot write {out}: {e}"))?;
    println!("{path} re-targeted to {width}x{height} -> {out}");
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("synth") => synth(&args[1..]),
        Some("composite") => composite(&args[1..]),
        Some("bench") => bench(&args[1..]),
        Some("eval") => eval(&args[1..]),
        Some("serve") => serve(&args[1..]),
        #[cfg(feature = "tract")]
        Some("model-bench") => model_bench(&args[1..]),
        Some("export-model") => export_model(&args[1..]),
        Some("retarget-model") => retarget_model(&args[1..]),
        Some("model-run") => model_run(&args[1..]),
        #[cfg(feature = "tract")]
        Some("check-model") => check_model(&args[1..]),
        #[cfg(not(feature = "tract"))]
        Some(command @ ("model-bench" | "check-model")) => Err(format!(
            "{command} runs tract, the reference: this mroi was built without the `tract` feature"
        )),
        Some("motion") => motion(&args[1..]),
        Some("hook-bench") => hook_bench(&args[1..]),
        Some("recall") => recall(&args[1..]),
        Some("encode-bench") => encode_bench(&args[1..]),
        Some("figures") => figures(&args[1..]),
        Some("-h" | "--help") | None => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Some(other) => Err(format!("unknown command {other:?}\n{USAGE}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("mroi: {message}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::background_boxes;

    #[test]
    fn background_boxes_are_moved_into_the_window_and_checked() {
        let window = (100, 50, 400, 300);
        let boxes = background_boxes("120,60,20,10,2; 300,200,8,8,1;", window).unwrap();
        assert_eq!(boxes.len(), 2);
        let b = boxes[0];
        assert_eq!(
            (b.x, b.y, b.w, b.h, b.category),
            (20.0, 10.0, 20.0, 10.0, 2)
        );
        assert_eq!(
            (boxes[1].x, boxes[1].y, boxes[1].category),
            (200.0, 150.0, 1)
        );
        for bad in [
            "90,60,20,10,2",    // starts left of the window
            "490,60,20,10,2",   // ends right of it
            "120,60,0,10,2",    // empty
            "120,60,20,10,1.5", // no whole category
            "120,60,20,10",     // no category
            "120,60,20,NaN,2",  // not a number
            "120,-1,20,10,2",   // negative
        ] {
            assert!(background_boxes(bad, window).is_err(), "{bad}");
        }
    }
}
