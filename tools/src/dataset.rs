//! Evaluation data: a SeaDronesSee/COCO folder (`annotations.json` beside `images/`) or
//! a clip from `mroi synth` (`clip.y4m`, `truth.jsonl`, optional `attitude.csv` and
//! `clip.json`). Images are grouped into sequences: by `source.video`, ordered by
//! `source.frame_no`; an image without a video is a sequence of its own.

use crate::{attitude_csv, y4m};
use maritime_roi::{Attitude, PixelFormat};
use serde_json::Value;
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

/// Category id of areas to ignore (blacked out in SeaDronesSee; never counted).
pub const IGNORED: u32 = 0;

/// A ground-truth box in input pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTruth {
    /// Left.
    pub x: f64,
    /// Top.
    pub y: f64,
    /// Width.
    pub w: f64,
    /// Height.
    pub h: f64,
    /// Category id (0 = ignored).
    pub category: u32,
}

/// Where a sample's pixels come from.
#[derive(Clone, Debug)]
pub enum Pixels {
    /// A JPEG image file (decoded to RGB24).
    Image(PathBuf),
    /// Frame `n` of the dataset's Y4M clip (I420).
    Y4mFrame(usize),
}

/// One image or video frame with its boxes.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Image id (COCO) or frame number (Y4M).
    pub id: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The pixels.
    pub pixels: Pixels,
    /// Boxes, including ignored ones.
    pub boxes: Vec<GroundTruth>,
    /// Camera attitude, when the metadata gives one.
    pub attitude: Option<Attitude>,
    /// Its frame number in the video (`source.frame_no`; a clip's frame index; 0 for an
    /// image of its own).
    pub frame_no: i64,
}

/// Consecutive frames of one video.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// Video name (or image file for a single image).
    pub name: String,
    /// Frames in order.
    pub samples: Vec<Sample>,
}

/// A loaded dataset.
pub struct Dataset {
    /// Where it was read from.
    pub root: PathBuf,
    /// Its sequences.
    pub sequences: Vec<Sequence>,
    /// Focal length the dataset itself gives (the synthetic clip's), pixels.
    pub focal_length_px: Option<f32>,
    /// The decoded Y4M frames (I420) of a synthetic clip.
    clip: Vec<Vec<u8>>,
}

fn read(path: &Path) -> Result<String, String> {
    std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))
}

fn number(value: &Value, what: &str) -> Result<f64, String> {
    value
        .as_f64()
        .ok_or_else(|| format!("{what} is not a number: {value}"))
}

impl Dataset {
    /// Loads either kind of folder.
    pub fn load(root: &Path) -> Result<Self, String> {
        if root.join("annotations.json").exists() {
            Self::load_coco(root)
        } else if root.join("clip.y4m").exists() {
            Self::load_synth(root)
        } else {
            Err(format!(
                "{}: neither annotations.json (SeaDronesSee/COCO) nor clip.y4m (mroi synth) found",
                root.display()
            ))
        }
    }

    fn load_coco(root: &Path) -> Result<Self, String> {
        let path = root.join("annotations.json");
        let json: Value = serde_json::from_str(&read(&path)?)
            .map_err(|e| format!("{} is not valid JSON: {e}", path.display()))?;
        let categories: HashSet<u64> = json["categories"]
            .as_array()
            .ok_or_else(|| format!("{}: no \"categories\" array", path.display()))?
            .iter()
            .map(|c| {
                c["id"]
                    .as_u64()
                    .ok_or_else(|| format!("category without an integer id: {c}"))
            })
            .collect::<Result<_, _>>()?;
        let mut boxes: BTreeMap<u64, Vec<GroundTruth>> = BTreeMap::new();
        for annotation in json["annotations"]
            .as_array()
            .ok_or_else(|| format!("{}: no \"annotations\" array", path.display()))?
        {
            let image = annotation["image_id"]
                .as_u64()
                .ok_or_else(|| format!("annotation without an image_id: {annotation}"))?;
            let category = annotation["category_id"]
                .as_u64()
                .ok_or_else(|| format!("annotation without a category_id: {annotation}"))?;
            if !categories.contains(&category) {
                return Err(format!(
                    "annotation {} has unknown category {category}",
                    annotation["id"]
                ));
            }
            let bbox = annotation["bbox"]
                .as_array()
                .filter(|b| b.len() == 4)
                .ok_or_else(|| {
                    format!("annotation {} has no [x, y, w, h] bbox", annotation["id"])
                })?;
            boxes.entry(image).or_default().push(GroundTruth {
                x: number(&bbox[0], "bbox x")?,
                y: number(&bbox[1], "bbox y")?,
                w: number(&bbox[2], "bbox width")?,
                h: number(&bbox[3], "bbox height")?,
                category: category as u32,
            });
        }
        let mut videos: BTreeMap<String, Vec<(i64, Sample)>> = BTreeMap::new();
        for image in json["images"]
            .as_array()
            .ok_or_else(|| format!("{}: no \"images\" array", path.display()))?
        {
            let id = image["id"]
                .as_u64()
                .ok_or_else(|| format!("image without an integer id: {image}"))?;
            let file = image["file_name"]
                .as_str()
                .ok_or_else(|| format!("image {id} has no file_name"))?;
            let width = image["width"]
                .as_u64()
                .ok_or_else(|| format!("image {id} has no width"))? as u32;
            let height = image["height"]
                .as_u64()
                .ok_or_else(|| format!("image {id} has no height"))?
                as u32;
            let meta = &image["meta"];
            let altitude = meta
                .get("height_above_takeoff(meter)")
                .or_else(|| meta.get("altitude"))
                .and_then(Value::as_f64);
            let gimbal = meta
                .get("gimbal_pitch(degrees)")
                .or_else(|| meta.get("gimbal_pitch"))
                .and_then(Value::as_f64);
            let attitude = match (altitude, gimbal) {
                (Some(h), Some(pitch)) => {
                    Some(Attitude::from_gimbal_degrees(h as f32, pitch as f32))
                }
                _ => None,
            };
            let (video, order) = match image["source"]["video"].as_str() {
                Some(video) => (
                    video.to_string(),
                    image["source"]["frame_no"].as_i64().unwrap_or(id as i64),
                ),
                None => (format!("image {file}"), 0),
            };
            videos.entry(video).or_default().push((
                order,
                Sample {
                    id,
                    width,
                    height,
                    pixels: Pixels::Image(root.join("images").join(file)),
                    boxes: boxes.remove(&id).unwrap_or_default(),
                    attitude,
                    frame_no: order,
                },
            ));
        }
        if let Some(orphan) = boxes.keys().next() {
            return Err(format!(
                "annotations refer to image {orphan}, which is not in \"images\""
            ));
        }
        let sequences = videos
            .into_iter()
            .map(|(name, mut frames)| {
                frames.sort_by_key(|(order, sample)| (*order, sample.id));
                Sequence {
                    name,
                    samples: frames.into_iter().map(|(_, s)| s).collect(),
                }
            })
            .collect();
        Ok(Self {
            root: root.to_path_buf(),
            sequences,
            focal_length_px: None,
            clip: Vec::new(),
        })
    }

    fn load_synth(root: &Path) -> Result<Self, String> {
        let clip_path = root.join("clip.y4m");
        let file = std::fs::File::open(&clip_path)
            .map_err(|e| format!("cannot open {}: {e}", clip_path.display()))?;
        let mut reader = y4m::Reader::new(std::io::BufReader::new(file))
            .map_err(|e| format!("{}: {e}", clip_path.display()))?;
        let header = reader.header().clone();
        if header.chroma != y4m::Chroma::Yuv420 {
            return Err(format!(
                "{}: only 4:2:0 clips are supported for evaluation",
                clip_path.display()
            ));
        }
        let mut clip = Vec::new();
        let mut pixels = Vec::new();
        while reader
            .read_frame(&mut pixels)
            .map_err(|e| format!("{}: {e}", clip_path.display()))?
        {
            clip.push(pixels.clone());
        }
        let truth_path = root.join("truth.jsonl");
        let mut boxes = vec![Vec::new(); clip.len()];
        for (line_index, line) in read(&truth_path)?
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let json: Value = serde_json::from_str(line).map_err(|e| {
                format!(
                    "{} line {}: not valid JSON: {e}",
                    truth_path.display(),
                    line_index + 1
                )
            })?;
            let frame = json["frame"].as_u64().ok_or_else(|| {
                format!("{} line {}: no frame", truth_path.display(), line_index + 1)
            })? as usize;
            let slot = boxes.get_mut(frame).ok_or_else(|| {
                format!("{}: frame {frame} is beyond the clip", truth_path.display())
            })?;
            for b in json["boxes"].as_array().ok_or_else(|| {
                format!("{} line {}: no boxes", truth_path.display(), line_index + 1)
            })? {
                slot.push(GroundTruth {
                    x: number(&b["x"], "box x")?,
                    y: number(&b["y"], "box y")?,
                    w: number(&b["w"], "box w")?,
                    h: number(&b["h"], "box h")?,
                    category: b["category"].as_u64().unwrap_or(1) as u32,
                });
            }
        }
        let attitudes = match root.join("attitude.csv") {
            path if path.exists() => attitude_csv::parse(&read(&path)?)?,
            _ => Vec::new(),
        };
        let focal_length_px = match root.join("clip.json") {
            path if path.exists() => {
                let json: Value = serde_json::from_str(&read(&path)?)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                json["focal_length_px"].as_f64().map(|f| f as f32)
            }
            _ => None,
        };
        let samples = boxes
            .into_iter()
            .enumerate()
            .map(|(index, boxes)| Sample {
                id: index as u64,
                width: header.width,
                height: header.height,
                pixels: Pixels::Y4mFrame(index),
                boxes,
                attitude: attitudes.get(index).copied(),
                frame_no: index as i64,
            })
            .collect();
        Ok(Self {
            root: root.to_path_buf(),
            sequences: vec![Sequence {
                // The clip's folder names it (several clips are several sequences).
                name: root
                    .file_name()
                    .map_or("clip.y4m".into(), |n| n.to_string_lossy().into_owned()),
                samples,
            }],
            focal_length_px,
            clip,
        })
    }

    /// The sample's pixels and their format (RGB24 for images, I420 for a clip), checked
    /// against the size the annotations give.
    pub fn pixels(&self, sample: &Sample) -> Result<(PixelFormat, Vec<u8>), String> {
        match &sample.pixels {
            Pixels::Y4mFrame(index) => Ok((PixelFormat::I420, self.clip[*index].clone())),
            Pixels::Image(path) => {
                let (width, height, rgb) = read_jpeg(path)?;
                if (width, height) != (sample.width, sample.height) {
                    return Err(format!(
                        "{} is {width}x{height}, the annotations say {}x{}",
                        path.display(),
                        sample.width,
                        sample.height
                    ));
                }
                Ok((PixelFormat::Rgb24, rgb))
            }
        }
    }

    /// A dataset of annotations alone (no pixels): for scoring predictions and tests.
    pub fn from_sequences(sequences: Vec<Sequence>) -> Self {
        Self {
            root: PathBuf::new(),
            sequences,
            focal_length_px: None,
            clip: Vec::new(),
        }
    }

    /// Only the last `frames` frames of the longest sequence, which the trainer holds
    /// out from training (its `--holdout-last`), without the other sequences.
    pub fn held_out(mut self, frames: usize) -> Result<Self, String> {
        let longest = (0..self.sequences.len())
            .max_by_key(|&i| (self.sequences[i].samples.len(), std::cmp::Reverse(i)))
            .ok_or("the dataset has no sequence to hold frames out of")?;
        let mut sequence = self.sequences.swap_remove(longest);
        if frames == 0 || frames > sequence.samples.len() {
            return Err(format!(
                "cannot hold out {frames} frames of {} ({} frames)",
                sequence.name,
                sequence.samples.len()
            ));
        }
        sequence.samples.drain(..sequence.samples.len() - frames);
        self.sequences = vec![sequence];
        Ok(self)
    }

    /// Only the frames whose video frame number lies in `range`, in every sequence;
    /// sequences left without frames are dropped. Each part of a cut sequence fills the
    /// detectors' history from its own first frames, as a video starting there would.
    pub fn video_frames(mut self, range: std::ops::Range<i64>) -> Result<Self, String> {
        for sequence in &mut self.sequences {
            sequence.samples.retain(|s| range.contains(&s.frame_no));
        }
        self.sequences.retain(|s| !s.samples.is_empty());
        if self.sequences.is_empty() {
            return Err(format!(
                "no frame of {} has a frame number in {}..{}",
                self.root.display(),
                range.start,
                range.end
            ));
        }
        Ok(self)
    }

    /// Frames in all sequences.
    pub fn frame_count(&self) -> usize {
        self.sequences.iter().map(|s| s.samples.len()).sum()
    }
}

/// Decodes a JPEG file to packed RGB24: (width, height, pixels).
pub fn read_jpeg(path: &Path) -> Result<(u32, u32, Vec<u8>), String> {
    let file =
        std::fs::File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let mut decoder = jpeg_decoder::Decoder::new(std::io::BufReader::new(file));
    let pixels = decoder
        .decode()
        .map_err(|e| format!("cannot decode {}: {e}", path.display()))?;
    let info = decoder
        .info()
        .ok_or_else(|| format!("{}: no image information", path.display()))?;
    let rgb = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&v| [v, v, v]).collect(),
        other => {
            return Err(format!(
                "{}: unsupported JPEG pixel format {other:?}",
                path.display()
            ))
        }
    };
    Ok((info.width as u32, info.height as u32, rgb))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str, annotations: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("mroi-dataset-{name}-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("images")).unwrap();
        std::fs::write(dir.join("annotations.json"), annotations).unwrap();
        dir
    }

    const CATEGORIES: &str =
        r#""categories": [{"id": 0, "name": "ignored"}, {"id": 1, "name": "swimmer"}]"#;

    #[test]
    fn groups_videos_in_frame_order_and_reads_meta() {
        let dir = folder(
            "order",
            &format!(
                r#"{{{CATEGORIES}, "images": [
                {{"id": 2, "file_name": "b.jpg", "width": 8, "height": 8, "source": {{"video": "v.mp4", "frame_no": 20}}, "meta": null}},
                {{"id": 1, "file_name": "a.jpg", "width": 8, "height": 8, "source": {{"video": "v.mp4", "frame_no": 10}},
                  "meta": {{"height_above_takeoff(meter)": 50.0, "gimbal_pitch(degrees)": 30.0}}}},
                {{"id": 3, "file_name": "c.jpg", "width": 8, "height": 8, "source": {{}}, "meta": {{"altitude": 100.0, "gimbal_pitch": 90.0}}}}],
                "annotations": [{{"id": 7, "image_id": 1, "bbox": [1, 2, 3, 4], "category_id": 1}}]}}"#
            ),
        );
        let dataset = Dataset::load(&dir).unwrap();
        assert_eq!(dataset.sequences.len(), 2);
        let video = dataset
            .sequences
            .iter()
            .find(|s| s.name == "v.mp4")
            .unwrap();
        assert_eq!(
            video.samples.iter().map(|s| s.id).collect::<Vec<_>>(),
            [1, 2]
        );
        let first = &video.samples[0];
        assert_eq!(
            first.boxes,
            [GroundTruth {
                x: 1.0,
                y: 2.0,
                w: 3.0,
                h: 4.0,
                category: 1
            }]
        );
        let attitude = first.attitude.unwrap();
        assert_eq!(attitude.altitude_m, 50.0);
        assert!((attitude.pitch_rad + 30f32.to_radians()).abs() < 1e-6);
        assert!(video.samples[1].attitude.is_none());
        let single = dataset
            .sequences
            .iter()
            .find(|s| s.name != "v.mp4")
            .unwrap();
        assert_eq!(single.samples[0].attitude.unwrap().altitude_m, 100.0);
        // A range of video frame numbers keeps the video's frames in it, and drops the
        // image of its own (frame number 0) and a video left empty.
        let frame_numbers = |dataset: &Dataset| -> Vec<Vec<i64>> {
            let numbers = |s: &Sequence| s.samples.iter().map(|s| s.frame_no).collect();
            dataset.sequences.iter().map(numbers).collect()
        };
        let part = Dataset::load(&dir).unwrap().video_frames(15..30).unwrap();
        assert_eq!(frame_numbers(&part), [[20]]);
        let none = Dataset::load(&dir)
            .unwrap()
            .video_frames(30..40)
            .err()
            .unwrap();
        assert!(none.contains("no frame"), "{none}");
        // Holding out the last frame of the longest sequence keeps that one alone.
        let held = Dataset::load(&dir).unwrap().held_out(1).unwrap();
        assert_eq!(frame_numbers(&held), [[20]]);
        assert!(Dataset::load(&dir).unwrap().held_out(3).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn clear_errors_for_bad_input() {
        let missing = Dataset::load(Path::new("/nonexistent/mroi")).err().unwrap();
        assert!(missing.contains("neither annotations.json"), "{missing}");
        let dir = folder("malformed", "{ not json");
        assert!(Dataset::load(&dir)
            .err()
            .unwrap()
            .contains("not valid JSON"));
        let dir = folder(
            "category",
            &format!(
                r#"{{{CATEGORIES}, "images": [{{"id": 1, "file_name": "a.jpg", "width": 8, "height": 8, "source": {{}}}}],
                "annotations": [{{"id": 9, "image_id": 1, "bbox": [1, 2, 3, 4], "category_id": 42}}]}}"#
            ),
        );
        let err = Dataset::load(&dir).err().unwrap();
        assert!(err.contains("unknown category 42"), "{err}");
        // An image file that is missing or has another size than annotated.
        let dir = folder(
            "size",
            &format!(
                r#"{{{CATEGORIES}, "images": [{{"id": 1, "file_name": "a.jpg", "width": 8, "height": 8, "source": {{}}}}], "annotations": []}}"#
            ),
        );
        let dataset = Dataset::load(&dir).unwrap();
        let sample = &dataset.sequences[0].samples[0];
        assert!(dataset
            .pixels(sample)
            .err()
            .unwrap()
            .contains("cannot open"));
        let jpeg = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gray-16x8.jpg");
        std::fs::copy(&jpeg, dir.join("images/a.jpg")).unwrap();
        let err = dataset.pixels(sample).err().unwrap();
        assert!(err.contains("is 16x8, the annotations say 8x8"), "{err}");
        let mut right = sample.clone();
        right.width = 16;
        let (format, pixels) = dataset.pixels(&right).unwrap();
        assert_eq!((format, pixels.len()), (PixelFormat::Rgb24, 16 * 8 * 3));
        std::fs::remove_dir_all(&dir).ok();
    }
}
