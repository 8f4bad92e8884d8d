//! Structured logs: one JSON object per line, with its time (UTC, RFC 3339) first, for
//! every write the server answers (its client, route, status, method and submission)
//! and every score the worker stores. To standard error by default (where systemd's
//! journal collects it), or into any writer (the tests read their server's log).

use std::io::Write;
use std::sync::{Arc, Mutex};

/// Where log lines go; cheap to clone (clones share the writer).
#[derive(Clone)]
pub struct Log(Arc<Mutex<Box<dyn Write + Send>>>);

impl std::fmt::Debug for Log {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Log")
    }
}

impl Default for Log {
    /// Standard error.
    fn default() -> Self {
        Self::to(Box::new(std::io::stderr()))
    }
}

impl Log {
    /// Lines into `writer`.
    pub fn to(writer: Box<dyn Write + Send>) -> Self {
        Self(Arc::new(Mutex::new(writer)))
    }

    /// Writes `event` (a JSON object) as one line, with `"time"` added first. A log that
    /// cannot be written never fails the request it describes.
    pub fn write(&self, event: &serde_json::Value) {
        let mut line = serde_json::Map::new();
        line.insert("time".into(), rfc3339(std::time::SystemTime::now()).into());
        if let Some(fields) = event.as_object() {
            for (key, value) in fields {
                if !value.is_null() {
                    line.insert(key.clone(), value.clone());
                }
            }
        }
        let text = serde_json::Value::Object(line).to_string();
        let mut writer = self.0.lock().unwrap_or_else(|p| p.into_inner());
        let _ = writeln!(writer, "{text}");
        let _ = writer.flush();
    }
}

/// `2026-12-25T13:04:05.123Z`.
fn rfc3339(time: std::time::SystemTime) -> String {
    let since = time
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let seconds = since.as_secs() as i64;
    let (year, month, day) = crate::pages::civil_date(seconds.div_euclid(86_400));
    let second_of_day = seconds.rem_euclid(86_400);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{:03}Z",
        second_of_day / 3600,
        second_of_day / 60 % 60,
        second_of_day % 60,
        since.subsec_millis()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_in_utc() {
        let t = std::time::UNIX_EPOCH + std::time::Duration::from_millis(1_797_473_327_250);
        assert_eq!(rfc3339(t), "2026-12-17T02:08:47.250Z");
    }
}
