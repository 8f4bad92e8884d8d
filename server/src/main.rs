//! `mroi-server` (also started as `mroi serve`): the benchmark server, and the backup
//! and restore of its SQLite database.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const USAGE: &str = "usage: mroi serve --annotations DIR[,DIR...] --db sqlite://FILE|postgres://...
                  [--listen 127.0.0.1:8080] [--warmup 4] [--max-upload-mb 64]
                  [--writes-per-minute 30] [--write-burst 30]
                  [--submissions-per-day 5] [--submissions-total 100]
                  [--split-seed 0] [--split-block-frames 50] [--private-share 0.5]
                  [--admin-token-file FILE] [--publish-private]
       mroi serve backup --db sqlite://FILE --to BACKUP   (while the server runs)
       mroi serve restore --from BACKUP --db sqlite://FILE (server stopped, FILE moved away)
The annotations (SeaDronesSee/COCO annotations.json or mroi synth clips) are read at start
and never served; predictions files are scored as `mroi eval --predictions` scores them, on
the public and the private part of the frames. 0 for a submission limit: no limit.
--admin-token-file: a file whose first line is the operator's token (POST /api/admin/...).
--publish-private: serve the private part's scores from now on (kept in the database).
The log (one JSON object per line, every write) goes to standard error.";

/// Options and their values; `flags` take none.
fn options(
    args: &[String],
    names: &[&'static str],
    flags: &[&'static str],
) -> Result<HashMap<&'static str, String>, String> {
    let mut values = HashMap::new();
    let mut rest = args.iter();
    while let Some(key) = rest.next() {
        let name = key.strip_prefix("--").unwrap_or("");
        if let Some(flag) = flags.iter().find(|f| **f == name) {
            values.insert(*flag, String::new());
            continue;
        }
        let name = names
            .iter()
            .find(|k| **k == name)
            .ok_or_else(|| format!("unknown option {key}\n{USAGE}"))?;
        let value = rest.next().ok_or_else(|| format!("{key} needs a value"))?;
        values.insert(*name, value.clone());
    }
    Ok(values)
}

fn needed<'a>(values: &'a HashMap<&str, String>, name: &str) -> Result<&'a str, String> {
    values
        .get(name)
        .map(String::as_str)
        .ok_or_else(|| format!("--{name} is needed\n{USAGE}"))
}

fn serve(args: &[String]) -> Result<(), String> {
    let values = options(
        args,
        &[
            "annotations",
            "db",
            "listen",
            "warmup",
            "max-upload-mb",
            "writes-per-minute",
            "write-burst",
            "submissions-per-day",
            "submissions-total",
            "split-seed",
            "split-block-frames",
            "private-share",
            "admin-token-file",
        ],
        &["publish-private"],
    )?;
    let number = |name: &str, default: f64| -> Result<f64, String> {
        values.get(name).map_or(Ok(default), |v| {
            v.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| format!("--{name}: {v:?} is not a non-negative number"))
        })
    };
    let whole = |name: &str, default: u64| -> Result<u64, String> {
        values.get(name).map_or(Ok(default), |v| {
            v.parse::<u64>()
                .map_err(|_| format!("--{name}: {v:?} is not a whole number"))
        })
    };
    let annotations: Vec<PathBuf> = needed(&values, "annotations")?
        .split(',')
        .map(PathBuf::from)
        .collect();
    let mut settings = mroi_server::Settings::new(annotations, needed(&values, "db")?);
    settings.warmup = whole("warmup", settings.warmup as u64)? as usize;
    let default_mb = settings.max_upload_bytes as f64 / (1 << 20) as f64;
    settings.max_upload_bytes = (number("max-upload-mb", default_mb)? * (1 << 20) as f64) as usize;
    settings.writes_per_minute = number("writes-per-minute", settings.writes_per_minute)?;
    settings.write_burst = number("write-burst", settings.write_burst)?.max(1.0);
    let limit = |name: &str, default: u32| -> Result<u32, String> {
        u32::try_from(whole(name, default.into())?).map_err(|_| format!("--{name}: too large"))
    };
    settings.submissions_per_day = limit("submissions-per-day", settings.submissions_per_day)?;
    settings.submissions_total = limit("submissions-total", settings.submissions_total)?;
    settings.split_seed = whole("split-seed", settings.split_seed)?;
    settings.split_block_frames =
        (whole("split-block-frames", settings.split_block_frames as u64)? as usize).max(1);
    settings.private_share = number("private-share", settings.private_share)?;
    if settings.private_share > 1.0 {
        return Err("--private-share is a share of the frames, 0 to 1".into());
    }
    settings.publish_private = values.contains_key("publish-private");
    if let Some(file) = values.get("admin-token-file") {
        let text =
            std::fs::read_to_string(file).map_err(|e| format!("--admin-token-file {file}: {e}"))?;
        let token = text.lines().next().unwrap_or("").trim().to_string();
        if token.len() < 16 {
            return Err(format!(
                "--admin-token-file {file}: the token's line is shorter than 16 characters"
            ));
        }
        settings.admin_token = Some(token);
    }
    let listen = values
        .get("listen")
        .cloned()
        .unwrap_or_else(|| "127.0.0.1:8080".into());
    let log = settings.log.clone();
    runtime()?.block_on(async move {
        let server = mroi_server::Server::start(settings).await?;
        let listener = tokio::net::TcpListener::bind(&listen)
            .await
            .map_err(|e| format!("cannot listen on {listen}: {e}"))?;
        let address = listener.local_addr().map_err(|e| e.to_string())?;
        println!("mroi serve: http://{address}/ (Ctrl-C or SIGTERM stops)");
        log.write(&serde_json::json!({"event": "start", "listen": format!("http://{address}/")}));
        server
            .serve(listener, stop_signal())
            .await
            .map_err(|e| e.to_string())?;
        log.write(&serde_json::json!({"event": "stop"}));
        Ok(())
    })
}

/// Ctrl-C (SIGINT) or SIGTERM (what systemd and container runtimes send): the server
/// then finishes the requests in flight and stops.
async fn stop_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}

fn runtime() -> Result<tokio::runtime::Runtime, String> {
    tokio::runtime::Runtime::new().map_err(|e| e.to_string())
}

fn run(args: &[String]) -> Result<(), String> {
    match args.first().map(String::as_str) {
        Some("--help" | "-h") => {
            println!("{USAGE}");
            Ok(())
        }
        Some("backup") => {
            let values = options(&args[1..], &["db", "to"], &[])?;
            let to = Path::new(needed(&values, "to")?);
            runtime()?.block_on(mroi_server::db::backup(needed(&values, "db")?, to))?;
            println!("mroi serve backup: {}", to.display());
            Ok(())
        }
        Some("restore") => {
            let values = options(&args[1..], &["db", "from"], &[])?;
            let db = needed(&values, "db")?;
            runtime()?.block_on(mroi_server::db::restore(
                Path::new(needed(&values, "from")?),
                db,
            ))?;
            println!("mroi serve restore: {db}");
            Ok(())
        }
        _ => serve(args),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("mroi serve: {message}");
            ExitCode::FAILURE
        }
    }
}
