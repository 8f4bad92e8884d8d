//! What the server's tests share: a synthetic benchmark with real detectors'
//! predictions, and a server on a loopback port with a new database: a temporary
//! SQLite file, and where `MROI_TEST_POSTGRES_URL` names a PostgreSQL server
//! (`postgres://USER@HOST:PORT`, as scripts/test.sh starts one), a new database on it
//! too: every test runs once per engine ([`engines`]).

#![allow(dead_code)]

use maritime_roi::DetectorKind;
use mroi_server::{Server, Settings};
use mroi_tools::clip::ClipWriter;
use mroi_tools::synth::{Params, Synth};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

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

/// A database engine the tests run against.
#[derive(Clone, Debug)]
pub enum Engine {
    /// A new SQLite file per server.
    Sqlite,
    /// A new database per server on the PostgreSQL server at this URL (no database
    /// name in it).
    Postgres(String),
}

/// SQLite, and PostgreSQL where `MROI_TEST_POSTGRES_URL` is set.
pub fn engines() -> Vec<Engine> {
    let mut engines = vec![Engine::Sqlite];
    if let Ok(url) = std::env::var("MROI_TEST_POSTGRES_URL") {
        if !url.is_empty() {
            engines.push(Engine::Postgres(url.trim_end_matches('/').to_string()));
        }
    }
    engines
}

impl Engine {
    /// A new, empty database's URL.
    pub async fn new_database(&self, dir: &Path) -> String {
        match self {
            Engine::Sqlite => format!(
                "sqlite://{}",
                dir.join(format!("bench-{}.sqlite", rand_suffix()))
                    .display()
            ),
            Engine::Postgres(server) => {
                use sqlx::migrate::MigrateDatabase;
                sqlx::any::install_default_drivers();
                let url = format!(
                    "{server}/mroi_test_{}_{}",
                    std::process::id(),
                    rand_suffix()
                );
                sqlx::Any::create_database(&url)
                    .await
                    .unwrap_or_else(|e| panic!("cannot create a database {url}: {e}"));
                url
            }
        }
    }

    /// "sqlite" or "postgres", for messages.
    pub fn name(&self) -> &'static str {
        match self {
            Engine::Sqlite => "sqlite",
            Engine::Postgres(_) => "postgres",
        }
    }
}

/// A log that the test can read: what the server wrote, one JSON object per line.
#[derive(Clone, Default)]
pub struct LogBuffer(Arc<Mutex<Vec<u8>>>);

impl Write for LogBuffer {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl LogBuffer {
    /// The lines so far, parsed.
    pub fn lines(&self) -> Vec<serde_json::Value> {
        String::from_utf8(self.0.lock().unwrap().clone())
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    }
}

/// A running server: its address, database and log.
pub struct Running {
    pub url: String,
    pub database_url: String,
    pub store: mroi_server::db::Store,
    pub log: LogBuffer,
    pub stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }
}

/// Starts a server on 127.0.0.1 (a free port) with a new database of `engine`.
pub async fn start(
    engine: &Engine,
    dir: &Path,
    clip: &Path,
    adjust: impl FnOnce(&mut Settings),
) -> Running {
    let url = engine.new_database(dir).await;
    start_on(&url, clip, adjust).await
}

/// Starts a server on 127.0.0.1 (a free port) with the database at `database_url`.
pub async fn start_on(
    database_url: &str,
    clip: &Path,
    adjust: impl FnOnce(&mut Settings),
) -> Running {
    let mut settings = Settings::new(vec![clip.to_path_buf()], database_url);
    let log = LogBuffer::default();
    settings.log = mroi_server::log::Log::to(Box::new(log.clone()));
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
        database_url: database_url.to_string(),
        store,
        log,
        stop: Some(stop),
    }
}

/// Registers a method through the JSON API; returns its id and token.
pub async fn register(client: &reqwest::Client, url: &str, name: &str) -> (i64, String) {
    let response = client
        .post(format!("{url}/api/methods"))
        .json(&serde_json::json!({"name": name, "description": "the library's detector"}))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), reqwest::StatusCode::CREATED);
    let body: serde_json::Value = response.json().await.unwrap();
    (
        body["id"].as_i64().unwrap(),
        body["token"].as_str().unwrap().to_string(),
    )
}

/// Uploads `file` for `method` through the JSON API, with `token` as its bearer token
/// where given.
pub async fn upload(
    client: &reqwest::Client,
    url: &str,
    method: i64,
    token: Option<&str>,
    file: &str,
) -> reqwest::Response {
    let mut request = client
        .post(format!("{url}/api/methods/{method}/submissions"))
        .body(file.to_string());
    if let Some(token) = token {
        request = request.bearer_auth(token);
    }
    request.send().await.unwrap()
}

/// Polls a submission until the worker has scored it.
pub async fn scored(client: &reqwest::Client, url: &str, id: i64) -> serde_json::Value {
    for _ in 0..600 {
        let s: serde_json::Value = get_json(client, &format!("{url}/api/submissions/{id}")).await;
        if s["status"] != "queued" {
            return s;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("submission {id} was not scored within 30 s");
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
