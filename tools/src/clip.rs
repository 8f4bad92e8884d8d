//! Writes a labelled clip in the folder layout `mroi eval` reads: `clip.y4m` (I420),
//! `truth.jsonl` (one line of boxes per frame), `attitude.csv` when the frames have an
//! attitude, and `clip.json` (size, frame count and how it was made).

use crate::synth::Truth;
use crate::{attitude_csv, y4m};
use maritime_roi::Attitude;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A clip being written.
pub struct ClipWriter {
    out: PathBuf,
    writer: y4m::Writer<std::io::BufWriter<std::fs::File>>,
    truth: String,
    attitudes: Vec<Attitude>,
    frames: u32,
    /// Boxes written so far.
    pub objects: usize,
}

impl ClipWriter {
    /// Creates `out` (and its parents) and starts `out/clip.y4m`, 4:2:0 at 30 fps.
    pub fn create(out: &Path, width: u32, height: u32) -> Result<Self, String> {
        std::fs::create_dir_all(out)
            .map_err(|e| format!("cannot create {}: {e}", out.display()))?;
        let header = y4m::Header {
            width,
            height,
            chroma: y4m::Chroma::Yuv420,
            fps: (30, 1),
        };
        let path = out.join("clip.y4m");
        let file = std::fs::File::create(&path)
            .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        let writer =
            y4m::Writer::new(std::io::BufWriter::new(file), &header).map_err(|e| e.to_string())?;
        Ok(Self {
            out: out.to_path_buf(),
            writer,
            truth: String::new(),
            attitudes: Vec::new(),
            frames: 0,
            objects: 0,
        })
    }

    /// Appends a frame (I420 pixels), its boxes and, for every frame or none, its
    /// attitude.
    pub fn push(
        &mut self,
        yuv: &[u8],
        boxes: &[Truth],
        attitude: Option<Attitude>,
    ) -> Result<(), String> {
        self.writer.write_frame(yuv).map_err(|e| e.to_string())?;
        self.attitudes.extend(attitude);
        let boxes: Vec<String> = boxes
            .iter()
            .map(|b| {
                format!(
                    "{{\"x\":{},\"y\":{},\"w\":{},\"h\":{},\"category\":{}}}",
                    b.x, b.y, b.w, b.h, b.category
                )
            })
            .collect();
        self.objects += boxes.len();
        let _ = writeln!(
            self.truth,
            "{{\"frame\":{},\"boxes\":[{}]}}",
            self.frames,
            boxes.join(",")
        );
        self.frames += 1;
        Ok(())
    }

    /// Finishes the clip: writes `truth.jsonl`, `attitude.csv` (if the frames had
    /// attitudes) and `clip.json` from `description`, to which the frame count is added.
    pub fn finish(self, mut description: serde_json::Value) -> Result<(), String> {
        self.writer.finish().map_err(|e| e.to_string())?;
        let write = |name: &str, text: &str| {
            std::fs::write(self.out.join(name), text)
                .map_err(|e| format!("cannot write {name}: {e}"))
        };
        if !self.attitudes.is_empty() {
            write("attitude.csv", &attitude_csv::write(&self.attitudes))?;
        }
        write("truth.jsonl", &self.truth)?;
        description["frames"] = self.frames.into();
        write("clip.json", &(description.to_string() + "\n"))
    }
}
