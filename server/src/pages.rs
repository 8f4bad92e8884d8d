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

/// (year, month, day) of a day counted from 1970-01-01 (Howard Hinnant's algorithm).
pub(crate) fn civil_date(days: i64) -> (i64, i64, i64) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(month <= 2), month, day)
}

/// `2026-12-17 03:04 UTC` for seconds since 1970.
pub(crate) fn date(seconds: i64) -> String {
    let (year, month, day) = civil_date(seconds.div_euclid(86_400));
    let minute = seconds.rem_euclid(86_400) / 60;
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        minute / 60,
        minute % 60
    )
}

/// `2026-12-17 03:04:05 UTC` for seconds since 1970.
pub(crate) fn date_seconds(seconds: i64) -> String {
    let (year, month, day) = civil_date(seconds.div_euclid(86_400));
    let second = seconds.rem_euclid(86_400);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        second / 3600,
        second / 60 % 60,
        second % 60
    )
}

/// The benchmark's two parts, as the pages describe them.
pub struct Parts {
    /// Scored frames and objects of the public part.
    pub public_frames: usize,
    /// ...
    pub public_objects: usize,
    /// Scored frames and objects of the private part.
    pub private_frames: usize,
    /// ...
    pub private_objects: usize,
    /// Whether the private part's scores are served.
    pub published: bool,
}

impl Parts {
    /// Whether the leaderboard ranks by the private part (published, and not empty).
    pub fn ranked_by_private(&self) -> bool {
        self.published && self.private_frames > 0
    }

    /// The scores the leaderboard ranks `s` by: the private part's once published, the
    /// public part's before.
    pub fn ranked<'a>(&self, s: &'a Submission) -> Option<&'a serde_json::Value> {
        if self.ranked_by_private() {
            s.private_results.as_ref()
        } else {
            s.results.as_ref()
        }
    }

    fn sentence(&self) -> String {
        let public = format!(
            "The public part ({} frames, {} objects) is scored at once",
            self.public_frames, self.public_objects
        );
        if self.private_frames == 0 {
            return format!("{public}; this benchmark has no private part.");
        }
        format!(
            "{public}; the private part ({} frames, {} objects) {}.",
            self.private_frames,
            self.private_objects,
            if self.published {
                "has been published, and the leaderboard ranks by it"
            } else {
                "is scored too but shown only when the operator publishes it; until then the \
                 leaderboard ranks by the public part"
            }
        )
    }
}

fn percent(results: &serde_json::Value, name: &str) -> String {
    results[name]
        .as_f64()
        .map_or("-".into(), |v| format!("{:.1}", 100.0 * v))
}

/// `/`: each method's latest scored submission, with the scores of the part it is
/// ranked by.
pub fn leaderboard(rows: &[Submission], benchmark: &Benchmark, parts: &Parts) -> String {
    let mut body = format!(
        "<p>Recall R@p: the share of objects whose box is at least half covered by the proposals \
         when they may cover p of the frame (a method's rectangles in order of falling score; p in whole cells of a 48 x 27 grid). \
         {} frames of {} are scored ({} objects; the first {} frames of each sequence \
         only warm a detector up). The annotations stay on the server. {}</p>\n\
         <p id=\"ranked-by\">Ranked by the {} part.</p>\n\
         <table id=\"leaderboard\"><tr><th>#</th><th class=\"name\">method</th><th>R@1</th><th>R@2</th><th>R@5</th>\
         <th>AR (5..95)</th><th>boxes per frame</th><th>submitted</th></tr>\n",
        benchmark.scored_frames(),
        match benchmark.sequences.len() {
            1 => "one sequence".to_string(),
            n => format!("{n} sequences"),
        },
        benchmark.objects(),
        benchmark.warmup,
        parts.sentence(),
        if parts.ranked_by_private() {
            "private"
        } else {
            "public"
        }
    );
    for (rank, s) in rows.iter().enumerate() {
        let Some(r) = parts.ranked(s) else { continue };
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
         <label>The method's token (registration showed it) <input type=\"password\" name=\"token\" id=\"token\" required autocomplete=\"off\"></label>\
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

fn submission_rows(submissions: &[Submission], published: bool) -> String {
    let mut rows = String::from(
        "<table><tr><th>submission</th><th>status</th><th>R@1</th><th>R@2</th><th>R@5</th><th>AR</th>",
    );
    if published {
        rows += "<th>private R@1</th><th>private R@2</th><th>private R@5</th><th>private AR</th>";
    }
    rows += "<th>uploaded</th></tr>\n";
    for s in submissions {
        let _ = write!(
            rows,
            "<tr><td><a href=\"/submissions/{}\">{}</a></td><td>{}</td>",
            s.id,
            s.id,
            status_name(s.status),
        );
        let mut parts = vec![s.results.clone().unwrap_or_default()];
        if published {
            parts.push(s.private_results.clone().unwrap_or_default());
        }
        for results in &parts {
            for name in ["R@1", "R@2", "R@5", "AR"] {
                let _ = write!(rows, "<td>{}</td>", percent(results, name));
            }
        }
        let _ = writeln!(rows, "<td>{}</td></tr>", date(s.created));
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

/// `/methods/{id}`; right after registration with the method's token, shown this once.
pub fn method(
    method: &Method,
    submissions: &[Submission],
    token: Option<&str>,
    published: bool,
) -> String {
    let token = token.map_or(String::new(), |t| {
        format!(
            "<p class=\"token\">The method's upload token, shown only now: keep it, uploads \
             need it. <code id=\"token\">{}</code></p>",
            escape(t)
        )
    });
    let body = format!(
        "{token}<p>{}</p><p>Registered {}.</p><h2>Submissions</h2>{}",
        escape(&method.description),
        date(method.created),
        submission_rows(submissions, published)
    );
    page(&method.name, &body)
}

/// One part's scores: every share, AR, boxes per frame, frames, objects, and the same
/// per sequence.
fn scores_tables(body: &mut String, results: &serde_json::Value, id: &str) {
    let _ = write!(body, "<table id=\"{id}\"><tr>");
    for p in SHARES {
        let _ = write!(body, "<th>{}</th>", share_name(p));
    }
    *body += "<th>AR</th><th>boxes per frame</th><th>frames</th><th>objects</th></tr><tr>";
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
    *body += "<table><tr><th>sequence</th><th>R@1</th><th>R@2</th><th>R@5</th><th>AR</th><th>frames</th><th>objects</th></tr>\n";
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
    *body += "</table>\n";
}

fn curve(name: &str, results: &serde_json::Value) -> Curve {
    Curve {
        name: name.to_string(),
        recall: std::array::from_fn(|i| results[share_name(SHARES[i])].as_f64().unwrap_or(0.0)),
        average_recall: results["AR"].as_f64().unwrap_or(0.0),
    }
}

/// `/submissions/{id}`: the scores of each part shown (per sequence too) and the
/// area-recall plot.
pub fn submission(s: &Submission, parts: &Parts) -> String {
    let mut body = format!(
        "<p>Method <a href=\"/methods/{}\">{}</a>, uploaded {}, {} lines, SHA-256 <code>{}</code>.</p>\n<p>{}</p>\n",
        s.method_id,
        escape(&s.method),
        date(s.created),
        s.lines,
        s.sha256,
        parts.sentence()
    );
    match (&s.results, s.status) {
        (Some(results), _) => {
            body += "<h2>Public part</h2>\n";
            scores_tables(&mut body, results, "scores");
            let mut curves = vec![curve(&format!("{} (public)", s.method), results)];
            if let Some(private) = &s.private_results {
                body += "<h2>Private part</h2>\n";
                scores_tables(&mut body, private, "private-scores");
                curves.push(curve(&format!("{} (private)", s.method), private));
            }
            body += &curves_svg(&curves, &format!("Area recall of {}", s.method));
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
