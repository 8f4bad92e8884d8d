//! The HTML pages (no scripts: forms and links only).

use crate::db::{Method, Status, Submission};
use crate::Settings;
use axum::http::StatusCode;
use mroi_tools::eval::{share_name, SHARES};
use mroi_tools::plot::{curves_svg, escape, Curve};
use mroi_tools::predictions::Benchmark;
use std::fmt::Write as _;

const STYLE: &str =
    "body{font-family:sans-serif;margin:2em auto;max-width:70em;padding:0 1em;color:#222}\
nav a{margin-right:1.2em}table{border-collapse:collapse;margin:1em 0}\
th,td{border:1px solid #ccc;padding:.3em .6em;text-align:right}th{background:#eef}\
td:first-child,th:first-child,.name{text-align:left}.error{color:#a00;font-weight:bold}\
form label{display:block;margin:.6em 0}input,select,textarea{font-size:1em}";

fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{} - Maritime Anomaly Detection Benchmark</title>\
         <style>{STYLE}</style></head><body><nav><a href=\"/\">Leaderboard</a><a href=\"/register\">Register a method</a>\
         <a href=\"/upload\">Upload predictions</a></nav>\n<h1>{}</h1>\n{body}\n</body></html>\n",
        escape(title),
        escape(title)
    )
}

/// `2026-12-17 03:04 UTC` for seconds since 1970.
fn date(seconds: i64) -> String {
    let days = seconds.div_euclid(86_400);
    let minute = seconds.rem_euclid(86_400) / 60;
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        minute / 60,
        minute % 60
    )
}

fn percent(results: &serde_json::Value, name: &str) -> String {
    results[name]
        .as_f64()
        .map_or("-".into(), |v| format!("{:.1}", 100.0 * v))
}

/// `/`: each method's latest scored submission.
pub fn leaderboard(rows: &[Submission], benchmark: &Benchmark) -> String {
    let mut body = format!(
        "<p>Recall R@p: the share of objects whose box is at least half covered by the proposals \
         when they may cover p of the frame (a method's rectangles in order of falling score; p in whole cells of a 48 x 27 grid). \
         {} frames of {} are scored ({} objects; the first {} frames of each sequence \
         only warm a detector up). The annotations stay on the server.</p>\n\
         <table id=\"leaderboard\"><tr><th>#</th><th class=\"name\">method</th><th>R@1</th><th>R@2</th><th>R@5</th>\
         <th>AR (5..95)</th><th>boxes per frame</th><th>submitted</th></tr>\n",
        benchmark.scored_frames(),
        match benchmark.sequences.len() {
            1 => "one sequence".to_string(),
            n => format!("{n} sequences"),
        },
        benchmark.objects(),
        benchmark.warmup
    );
    for (rank, s) in rows.iter().enumerate() {
        let Some(r) = &s.results else { continue };
        let _ = writeln!(
            body,
            "<tr><td>{}</td><td class=\"name\"><a href=\"/methods/{}\">{}</a></td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{:.1}</td><td><a href=\"/submissions/{}\">{}</a></td></tr>",
            rank + 1,
            s.method_id,
            escape(&s.method),
            percent(r, "R@1"),
            percent(r, "R@2"),
            percent(r, "R@5"),
            percent(r, "AR"),
            r["boxes_per_frame"].as_f64().unwrap_or(0.0),
            s.id,
            date(s.created)
        );
    }
    body += "</table>\n";
    if rows.is_empty() {
        body += "<p>No scored submission yet.</p>\n";
    }
    page("Maritime Anomaly Detection Benchmark", &body)
}

/// `/register`.
pub fn register() -> String {
    page(
        "Register a method",
        "<form method=\"post\" action=\"/register\">\
         <label>Name (unique, 1 to 64 characters) <input name=\"name\" id=\"name\" required maxlength=\"64\"></label>\
         <label>Description<br><textarea name=\"description\" id=\"description\" rows=\"4\" cols=\"60\" maxlength=\"2000\"></textarea></label>\
         <button type=\"submit\" id=\"register\">Register</button></form>",
    )
}

/// `/upload`.
pub fn upload(methods: &[Method], settings: &Settings) -> String {
    let mut options = String::new();
    for m in methods {
        let _ = write!(
            options,
            "<option value=\"{}\">{}</option>",
            m.id,
            escape(&m.name)
        );
    }
    let body = format!(
        "<p>A file of JSON lines, one per frame, as <code>mroi eval --dump-rois</code> writes it: \
         <code>{{\"image_id\": 17, \"method\": \"...\", \"rois\": [[x, y, w, h, score], ...]}}</code> \
         in input pixels, every scored frame once, at most {} bytes.</p>\
         <form method=\"post\" action=\"/upload\" enctype=\"multipart/form-data\">\
         <label>Method <select name=\"method\" id=\"method\">{options}</select></label>\
         <label>Predictions <input type=\"file\" name=\"predictions\" id=\"predictions\" required></label>\
         <button type=\"submit\" id=\"upload\">Upload</button></form>{}",
        settings.max_upload_bytes,
        if methods.is_empty() {
            "<p>Register a method first.</p>"
        } else {
            ""
        }
    );
    page("Upload predictions", &body)
}

fn submission_rows(submissions: &[Submission]) -> String {
    let mut rows = String::from(
        "<table><tr><th>submission</th><th>status</th><th>R@1</th><th>R@2</th><th>R@5</th><th>AR</th><th>uploaded</th></tr>\n",
    );
    for s in submissions {
        let results = s.results.clone().unwrap_or_default();
        let _ = writeln!(
            rows,
            "<tr><td><a href=\"/submissions/{}\">{}</a></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            s.id,
            s.id,
            status_name(s.status),
            percent(&results, "R@1"),
            percent(&results, "R@2"),
            percent(&results, "R@5"),
            percent(&results, "AR"),
            date(s.created)
        );
    }
    rows + "</table>\n"
}

fn status_name(status: Status) -> &'static str {
    match status {
        Status::Queued => "queued",
        Status::Done => "scored",
        Status::Failed => "failed",
    }
}

/// `/methods/{id}`.
pub fn method(method: &Method, submissions: &[Submission]) -> String {
    let body = format!(
        "<p>{}</p><p>Registered {}.</p><h2>Submissions</h2>{}",
        escape(&method.description),
        date(method.created),
        submission_rows(submissions)
    );
    page(&method.name, &body)
}

/// `/submissions/{id}`: the scores, per sequence, and the area-recall plot.
pub fn submission(s: &Submission) -> String {
    let mut body = format!(
        "<p>Method <a href=\"/methods/{}\">{}</a>, uploaded {}, {} lines, SHA-256 <code>{}</code>.</p>\n",
        s.method_id,
        escape(&s.method),
        date(s.created),
        s.lines,
        s.sha256
    );
    match (&s.results, s.status) {
        (Some(results), _) => {
            body += "<table id=\"scores\"><tr>";
            for p in SHARES {
                let _ = write!(body, "<th>{}</th>", share_name(p));
            }
            body += "<th>AR</th><th>boxes per frame</th><th>frames</th><th>objects</th></tr><tr>";
            for p in SHARES {
                let _ = write!(body, "<td>{}</td>", percent(results, &share_name(p)));
            }
            let _ = writeln!(
                body,
                "<td>{}</td><td>{:.1}</td><td>{}</td><td>{}</td></tr></table>",
                percent(results, "AR"),
                results["boxes_per_frame"].as_f64().unwrap_or(0.0),
                results["frames_evaluated"],
                results["objects"]
            );
            body += "<h2>Per sequence</h2><table><tr><th>sequence</th><th>R@1</th><th>R@2</th><th>R@5</th><th>AR</th><th>frames</th><th>objects</th></tr>\n";
            if let Some(sequences) = results["sequences"].as_object() {
                for (name, r) in sequences {
                    let _ = writeln!(
                        body,
                        "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                        escape(name),
                        percent(r, "R@1"),
                        percent(r, "R@2"),
                        percent(r, "R@5"),
                        percent(r, "AR"),
                        r["frames_evaluated"],
                        r["objects"]
                    );
                }
            }
            body += "</table>\n";
            let curve = Curve {
                name: s.method.clone(),
                recall: std::array::from_fn(|i| {
                    results[share_name(SHARES[i])].as_f64().unwrap_or(0.0)
                }),
                average_recall: results["AR"].as_f64().unwrap_or(0.0),
            };
            body += &curves_svg(&[curve], &format!("Area recall of {}", s.method));
        }
        (None, Status::Failed) => {
            let _ = write!(
                body,
                "<p class=\"error\">Scoring failed: {}</p>",
                escape(s.error.as_deref().unwrap_or(""))
            );
        }
        (None, _) => {
            body += "<p id=\"queued\">Queued for scoring; reload in a moment.</p>";
        }
    }
    page(&format!("Submission {}", s.id), &body)
}

/// A 4xx/5xx page.
pub fn error(status: StatusCode, message: &str) -> String {
    page(
        &format!(
            "{} {}",
            status.as_u16(),
            status.canonical_reason().unwrap_or("")
        ),
        &format!("<p class=\"error\" id=\"error\">{}</p>", escape(message)),
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn dates_in_utc() {
        assert_eq!(super::date(0), "1970-01-01 00:00 UTC");
        // 2026-12-17 02:08:47 UTC.
        assert_eq!(super::date(1_797_473_327), "2026-12-17 02:08 UTC");
        assert_eq!(super::date(951_782_400), "2000-02-29 00:00 UTC");
    }
}
