//! A bounded load test of the benchmark server on loopback (BENCHMARKS.md, "The benchmark server under load"):
//! 20 methods (each with the token its registration returned) upload a 100-frame
//! predictions file at the same moment while pages are
//! requested at 200 per second for 30 s; reports errors and the page latency's
//! percentiles, and how long the worker took to score every upload.
//!
//! `cargo run --release -p mroi-server --example load [-- --uploads 20 --frames 100
//! --rate 200 --seconds 30] [--json FILE --label NAME]`: with `--json`, the run's
//! figures are added to FILE's `runs` under NAME (scripts/server-load.sh makes
//! results/server-load.json so, in rounds alternating with a build of another commit);
//! `--import-output TEXT --json FILE --label NAME` adds the figures that a run printed
//! (another commit's build of this test prints the same two summary lines).
//!
//! The server runs in this process (its own runtime threads), with a temporary SQLite
//! file, on a synthetic benchmark: one 1920x1080 sequence of `frames` scored frames
//! (after the 4 warm-up frames), 6 objects per frame; every file has 65 rectangles
//! per frame (what the library proposes at 5% on its 48 x 27 grid). The pages cycle
//! through `/`, `/api/leaderboard`, a method's page and a submission's page (the upload
//! form until the first upload has answered). All requests come
//! from one address, so the write limit is raised to let 20 registrations and 20
//! uploads through at once.

use mroi_server::{Server, Settings};
use std::time::{Duration, Instant};

struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn option(args: &[String], name: &str, default: usize) -> usize {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| v.parse().expect("a number"))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() as f64 * p).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn text_option<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// The number after `before` in `text` (up to the next space or comma).
fn number_after(text: &str, before: &str) -> f64 {
    let rest = &text[text
        .find(before)
        .unwrap_or_else(|| panic!("no {before:?} in {text:?}"))
        + before.len()..];
    let end = rest.find([' ', ',', ';']).unwrap_or(rest.len());
    rest[..end]
        .parse()
        .unwrap_or_else(|_| panic!("no number after {before:?} in {text:?}"))
}

/// A run's figures from the two summary lines it printed.
fn figures_of(output: &str) -> serde_json::Value {
    let uploads = output
        .lines()
        .find(|l| l.contains(" uploads of a "))
        .expect("the uploads' line");
    let pages = output
        .lines()
        .find(|l| l.contains(" page requests ("))
        .expect("the pages' line");
    serde_json::json!({
        "page_requests": number_after(&format!(" {pages}"), " "),
        "page_errors": number_after(pages, "s): "),
        "p50_ms": number_after(pages, "latency p50 "),
        "p99_ms": number_after(pages, "p99 "),
        "max_ms": number_after(pages, "max "),
        "uploads": number_after(&format!(" {uploads}"), " "),
        "uploads_accepted": number_after(uploads, "at once: "),
        "upload_p50_ms": number_after(uploads, "upload answers p50 "),
        "upload_max_ms": number_after(uploads, "max "),
        "scored_after_s": number_after(uploads, "all scored "),
    })
}

/// Adds a run's figures to the result file `path` under `label`.
fn record(path: &str, label: &str, output: &str) {
    let mut file: serde_json::Value = std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_else(|| serde_json::json!({"runs": []}));
    let mut run = figures_of(output);
    run["label"] = label.into();
    if let Some(runs) = file["runs"].as_array_mut() {
        runs.push(run);
    }
    file["provenance"] = mroi_tools::results::provenance();
    // The command that made the whole file (scripts/server-load.sh says), else this one.
    file["provenance"]["command"] = std::env::var("MROI_LOAD_COMMAND")
        .unwrap_or_else(|_| {
            let args: Vec<String> = std::env::args().skip(1).collect();
            format!(
                "cargo run --release -p mroi-server --example load -- {}",
                args.join(" ")
            )
        })
        .into();
    file["machine"] = "loopback, the server and its clients in one process".into();
    std::fs::write(path, serde_json::to_string_pretty(&file).unwrap() + "\n").unwrap();
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let json = text_option(&args, "--json");
    let label = text_option(&args, "--label").unwrap_or("this build");
    if let Some(text) = text_option(&args, "--import-output") {
        let output = std::fs::read_to_string(text).unwrap();
        record(
            json.expect("--import-output needs --json FILE"),
            label,
            &output,
        );
        return;
    }
    let uploads = option(&args, "--uploads", 20);
    let frames = option(&args, "--frames", 100);
    let rate = option(&args, "--rate", 200);
    let seconds = option(&args, "--seconds", 30);
    let warmup = 4;

    // The hidden annotations.
    let dir = std::env::temp_dir().join(format!("mroi-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut random = Lcg(17);
    let (mut images, mut annotations) = (Vec::new(), Vec::new());
    for i in 0..frames + warmup {
        images.push(
            serde_json::json!({"id": i, "file_name": format!("{i}.jpg"), "width": 1920,
            "height": 1080, "source": {"video": "load", "frame_no": i}}),
        );
        for k in 0..6 {
            annotations.push(
                serde_json::json!({"id": i * 6 + k, "image_id": i, "category_id": 1,
                "bbox": [random.next() * 1800.0, random.next() * 1000.0, 30, 20]}),
            );
        }
    }
    let coco = serde_json::json!({"images": images, "annotations": annotations,
        "categories": [{"id": 0, "name": "ignored"}, {"id": 1, "name": "swimmer"}]});
    std::fs::write(dir.join("annotations.json"), coco.to_string()).unwrap();

    // The predictions files: one per method, 40x40 cells with random scores.
    let files: Vec<String> = (0..uploads)
        .map(|m| {
            let mut random = Lcg(1000 + m as u64);
            let mut text = String::new();
            for i in warmup..frames + warmup {
                let rois: Vec<String> = (0..65)
                    .map(|_| {
                        let (cx, cy) = ((random.next() * 48.0) as u32, (random.next() * 27.0) as u32);
                        format!("[{},{},40,40,{:.4}]", cx * 40, cy * 40, random.next())
                    })
                    .collect();
                text += &format!(
                    "{{\"image_id\":{i},\"method\":\"load-{m}\",\"bandwidth\":0.05,\"rois\":[{}]}}\n",
                    rois.join(",")
                );
            }
            text
        })
        .collect();

    let mut settings = Settings::new(
        vec![dir.clone()],
        &format!("sqlite://{}", dir.join("load.sqlite").display()),
    );
    // The structured log as in service, into a file (not the terminal).
    settings.log = mroi_server::log::Log::to(Box::new(
        std::fs::File::create(dir.join("server.log")).unwrap(),
    ));
    settings.writes_per_minute = 600.0;
    settings.write_burst = (2 * uploads) as f64 + 1.0;
    let server = Server::start(settings).await.unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    tokio::spawn(server.serve(listener, std::future::pending()));
    let client = reqwest::Client::new();

    let mut methods = Vec::new();
    for m in 0..uploads {
        let response = client
            .post(format!("{url}/api/methods"))
            .json(&serde_json::json!({"name": format!("load-{m}")}))
            .send()
            .await
            .unwrap();
        assert_eq!(response.status(), 201);
        let body: serde_json::Value = response.json().await.unwrap();
        methods.push((
            body["id"].as_i64().unwrap(),
            body["token"].as_str().unwrap().to_string(),
        ));
    }

    // Pages at `rate` per second for `seconds`, beside the uploads (a submission's page
    // once the upload has answered with its id).
    let accepted = std::sync::Arc::new(std::sync::Mutex::new(Vec::<i64>::new()));
    let pages = {
        let (client, url, methods) = (client.clone(), url.clone(), methods.clone());
        let accepted = accepted.clone();
        tokio::spawn(async move {
            let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / rate as f64));
            let end = Instant::now() + Duration::from_secs(seconds as u64);
            let mut requests = Vec::new();
            let mut n = 0usize;
            while Instant::now() < end {
                ticker.tick().await;
                let path = match n % 4 {
                    0 => "/".to_string(),
                    1 => "/api/leaderboard".to_string(),
                    2 => format!("/methods/{}", methods[n / 4 % methods.len()].0),
                    _ => {
                        let ids = accepted.lock().unwrap();
                        match ids.len() {
                            0 => "/upload".to_string(),
                            k => format!("/submissions/{}", ids[n / 4 % k]),
                        }
                    }
                };
                n += 1;
                let (client, url) = (client.clone(), url.clone());
                requests.push(tokio::spawn(async move {
                    let start = Instant::now();
                    let status = client
                        .get(format!("{url}{path}"))
                        .send()
                        .await
                        .map(|r| r.status());
                    (start.elapsed().as_secs_f64() * 1000.0, status)
                }));
            }
            let mut results = Vec::new();
            for request in requests {
                results.push(request.await.unwrap());
            }
            results
        })
    };

    let start = Instant::now();
    let upload_tasks: Vec<_> = methods
        .iter()
        .zip(&files)
        .map(|((method, token), file)| {
            let (client, url, file) = (client.clone(), url.clone(), file.clone());
            let (method, token) = (*method, token.clone());
            let accepted = accepted.clone();
            tokio::spawn(async move {
                let begin = Instant::now();
                let response = client
                    .post(format!("{url}/api/methods/{method}/submissions"))
                    .bearer_auth(&token)
                    .body(file)
                    .send()
                    .await
                    .unwrap();
                let status = response.status();
                let body: serde_json::Value = response.json().await.unwrap();
                if let Some(id) = body["id"].as_i64() {
                    accepted.lock().unwrap().push(id);
                }
                (
                    begin.elapsed().as_secs_f64() * 1000.0,
                    status,
                    body["id"].as_i64(),
                )
            })
        })
        .collect();
    let mut upload_ms = Vec::new();
    let mut ids = Vec::new();
    let mut upload_errors = 0;
    for task in upload_tasks {
        let (ms, status, id) = task.await.unwrap();
        upload_ms.push(ms);
        if status == 202 {
            ids.push(id.unwrap());
        } else {
            upload_errors += 1;
        }
    }
    // Until the worker has scored every upload.
    let mut scored_after = None;
    while scored_after.is_none() {
        let mut waiting = 0;
        for id in &ids {
            let s: serde_json::Value = client
                .get(format!("{url}/api/submissions/{id}"))
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            waiting += usize::from(s["status"] != "done");
        }
        if waiting == 0 {
            scored_after = Some(start.elapsed().as_secs_f64());
        } else {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    let results = pages.await.unwrap();
    let page_errors = results
        .iter()
        .filter(|(_, s)| !matches!(s, Ok(s) if s.is_success()))
        .count();
    for (ms, status) in results
        .iter()
        .filter(|(_, s)| !matches!(s, Ok(s) if s.is_success()))
        .take(5)
    {
        println!("page error after {ms:.1} ms: {status:?}");
    }
    let mut latencies: Vec<f64> = results.iter().map(|(ms, _)| *ms).collect();
    latencies.sort_by(f64::total_cmp);
    upload_ms.sort_by(f64::total_cmp);
    let summary = format!(
        "{} uploads of a {frames}-frame file ({} bytes each) at once: {} accepted, {upload_errors} refused; \
         upload answers p50 {:.0} ms, max {:.0} ms; all scored {:.1} s after they started\n\
         {} page requests ({rate} per second for {seconds} s): {page_errors} errors; latency p50 {:.1} ms, \
         p99 {:.1} ms, max {:.1} ms",
        uploads,
        files[0].len(),
        ids.len(),
        percentile(&upload_ms, 0.5),
        percentile(&upload_ms, 1.0),
        scored_after.unwrap(),
        results.len(),
        percentile(&latencies, 0.5),
        percentile(&latencies, 0.99),
        percentile(&latencies, 1.0)
    );
    println!("{summary}");
    if let Some(path) = json {
        record(path, label, &summary);
    }
    std::fs::remove_dir_all(&dir).ok();
    if upload_errors + page_errors > 0 {
        std::process::exit(1);
    }
}
