//! What the server's tests share: a synthetic benchmark with real detectors'
//! predictions, and a server on a loopback port with a temporary SQLite file.

#![allow(dead_code)]

use maritime_roi::DetectorKind;
use mroi_server::{Server, Settings};
use mroi_tools::clip::ClipWriter;
use mroi_tools::synth::{Params, Synth};
use std::path::{Path, PathBuf};

/// Frames of the warm-up the tests' benchmark uses (the server's default).
pub const WARMUP: usize = 4;

/// A fresh folder under the target directory's temporary folder.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes a synthetic clip (the benchmark's hidden annotations) into `dir/clip` and
/// returns it with the library's detectors' predictions files for it, as
/// `mroi eval --dump-rois --warmup 4` writes them, one file per detector.
pub fn benchmark(dir: &Path, detectors: &[DetectorKind]) -> (PathBuf, Vec<(String, String)>) {
    let params = Params {
        width: 480,
        height: 270,
        frames: 14,
        seed: 5,
        swimmers: 5,
        boats: 1,
        ..Params::default()
    };
    let clip = dir.join("clip");
    let synth = Synth::new(params.clone());
    let mut writer = ClipWriter::create(&clip, params.width, params.height).unwrap();
    for t in 0..params.frames {
        let frame = synth.frame(t);
        writer
            .push(&frame.yuv, &frame.truth, Some(frame.attitude))
            .unwrap();
    }
    writer
        .finish(serde_json::json!({"focal_length_px": params.focal()}))
        .unwrap();
    let dataset = mroi_tools::dataset::Dataset::load(&clip).unwrap();
    let options = mroi_tools::eval::Options {
        detectors: detectors.to_vec(),
        focal_length_px: None,
        progress: false,
        pictures: 0,
        picture_frames: Vec::new(),
        model: None,
        momentum: None,
        noise_passes: None,
        calibrate: None,
        whole_objects: None,
        motion: None,
        color_contrast: None,
        local_contrast: None,
        scale_fit: None,
        merge: None,
        max_rois: None,
        max_regions: None,
        warmup: WARMUP,
    };
    let report = mroi_tools::eval::evaluate(&dataset, &options).unwrap();
    let lines = report.dump_lines();
    let files = detectors
        .iter()
        .map(|d| {
            let tag = format!("\"detector\":\"{}\"", d.name());
            let file: String = lines
                .lines()
                .filter(|l| l.contains(&tag))
                .map(|l| l.to_string() + "\n")
                .collect();
            (d.name().to_string(), file)
        })
        .collect();
    (clip, files)
}

/// A running server: its address and database.
pub struct Running {
    pub url: String,
    pub store: mroi_server::db::Store,
    pub stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }
}

/// Starts a server on 127.0.0.1 (a free port) with a new SQLite file in `dir`.
pub async fn start(dir: &Path, clip: &Path, adjust: impl FnOnce(&mut Settings)) -> Running {
    let db = dir.join(format!("bench-{}.sqlite", rand_suffix()));
    start_on(&db, clip, adjust).await
}

/// Starts a server on 127.0.0.1 (a free port) with the SQLite file `db`.
pub async fn start_on(db: &Path, clip: &Path, adjust: impl FnOnce(&mut Settings)) -> Running {
    let mut settings = Settings::new(
        vec![clip.to_path_buf()],
        &format!("sqlite://{}", db.display()),
    );
    adjust(&mut settings);
    let server = Server::start(settings).await.unwrap();
    let store = server.store().clone();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(server.serve(listener, async move {
        let _ = stopped.await;
    }));
    Running {
        url,
        store,
        stop: Some(stop),
    }
}

fn rand_suffix() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos()
}

/// GET `url` as JSON.
pub async fn get_json(client: &reqwest::Client, url: &str) -> serde_json::Value {
    client.get(url).send().await.unwrap().json().await.unwrap()
}

/// GET `url` as text.
pub async fn get_text(client: &reqwest::Client, url: &str) -> String {
    client.get(url).send().await.unwrap().text().await.unwrap()
}
