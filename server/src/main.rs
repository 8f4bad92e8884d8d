//! `mroi-server` (also started as `mroi serve`): the benchmark server.

use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "usage: mroi serve --annotations DIR[,DIR...] --db sqlite://FILE|postgres://...
                  [--listen 127.0.0.1:8080] [--warmup 4] [--max-upload-mb 64]
                  [--writes-per-minute 30] [--write-burst 30]
The annotations (SeaDronesSee/COCO annotations.json or mroi synth clips) are read at start
and never served; predictions files are scored as `mroi eval --predictions` scores them.";

fn run(args: &[String]) -> Result<(), String> {
    let mut values = std::collections::HashMap::new();
    let mut rest = args.iter();
    while let Some(key) = rest.next() {
        if key == "--help" || key == "-h" {
            println!("{USAGE}");
            return Ok(());
        }
        let name = key
            .strip_prefix("--")
            .filter(|k| {
                [
                    "annotations",
                    "db",
                    "listen",
                    "warmup",
                    "max-upload-mb",
                    "writes-per-minute",
                    "write-burst",
                ]
                .contains(k)
            })
            .ok_or_else(|| format!("unknown option {key}\n{USAGE}"))?;
        let value = rest.next().ok_or_else(|| format!("{key} needs a value"))?;
        values.insert(name, value.clone());
    }
    let number = |name: &str, default: f64| -> Result<f64, String> {
        values.get(name).map_or(Ok(default), |v| {
            v.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| format!("--{name}: {v:?} is not a non-negative number"))
        })
    };
    let annotations: Vec<PathBuf> = values
        .get("annotations")
        .ok_or_else(|| format!("--annotations DIR is needed\n{USAGE}"))?
        .split(',')
        .map(PathBuf::from)
        .collect();
    let db = values
        .get("db")
        .ok_or_else(|| format!("--db sqlite://FILE is needed\n{USAGE}"))?;
    let mut settings = mroi_server::Settings::new(annotations, db);
    settings.warmup = number("warmup", settings.warmup as f64)? as usize;
    let default_mb = settings.max_upload_bytes as f64 / (1 << 20) as f64;
    settings.max_upload_bytes = (number("max-upload-mb", default_mb)? * (1 << 20) as f64) as usize;
    settings.writes_per_minute = number("writes-per-minute", settings.writes_per_minute)?;
    settings.write_burst = number("write-burst", settings.write_burst)?.max(1.0);
    let listen = values
        .get("listen")
        .cloned()
        .unwrap_or_else(|| "127.0.0.1:8080".into());
    let runtime = tokio::runtime::Runtime::new().map_err(|e| e.to_string())?;
    runtime.block_on(async move {
        let server = mroi_server::Server::start(settings).await?;
        let listener = tokio::net::TcpListener::bind(&listen)
            .await
            .map_err(|e| format!("cannot listen on {listen}: {e}"))?;
        let address = listener.local_addr().map_err(|e| e.to_string())?;
        println!("mroi serve: http://{address}/ (Ctrl-C stops)");
        server
            .serve(listener, async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .map_err(|e| e.to_string())
    })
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
