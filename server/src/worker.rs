//! The evaluation worker: scores stored submissions one at a time, off the request
//! threads, so a large file never holds up the pages; each submission on the public
//! and the private part of the frames.

use crate::db::Store;
use crate::log::Log;
use crate::split::Split;
use mroi_tools::predictions::Benchmark;
use std::sync::Arc;
use tokio::sync::mpsc;

/// Starts the worker; submission ids sent to the returned queue are scored in order.
pub fn start(
    store: Store,
    benchmark: Arc<Benchmark>,
    split: Arc<Split>,
    log: Log,
) -> mpsc::UnboundedSender<i64> {
    let (queue, mut ids) = mpsc::unbounded_channel::<i64>();
    tokio::spawn(async move {
        while let Some(id) = ids.recv().await {
            let outcome = match store.predictions(id).await {
                Ok(Some(text)) => {
                    let (benchmark, split) = (benchmark.clone(), split.clone());
                    tokio::task::spawn_blocking(move || {
                        let predictions =
                            mroi_tools::predictions::parse(&text).map_err(|e| e.to_string())?;
                        benchmark.check(&predictions).map_err(|e| e.to_string())?;
                        let (public, private) = split.score(&benchmark, &predictions);
                        Ok((public.json(), private.map(|p| p.json())))
                    })
                    .await
                    .unwrap_or_else(|e| Err(format!("the evaluation failed: {e}")))
                }
                Ok(None) => continue,
                Err(e) => Err(e.to_string()),
            };
            let status = if outcome.is_ok() { "done" } else { "failed" };
            let error = outcome.as_ref().err().cloned();
            let stored = store.finish(id, outcome).await;
            log.write(&serde_json::json!({
                "event": "scored",
                "submission": id,
                "status": status,
                "error": error,
                "stored": stored.is_ok(),
            }));
            if let Err(e) = stored {
                log.write(&serde_json::json!({
                    "event": "error",
                    "submission": id,
                    "error": format!("cannot store the scores: {e}"),
                }));
            }
        }
    });
    queue
}
