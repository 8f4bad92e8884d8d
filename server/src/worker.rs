//! The evaluation worker: scores stored submissions one at a time, off the request
//! threads, so a large file never holds up the pages.

use crate::db::Store;
use mroi_tools::predictions::Benchmark;
use std::sync::Arc;
use tokio::sync::mpsc;

/// Starts the worker; submission ids sent to the returned queue are scored in order.
pub fn start(store: Store, benchmark: Arc<Benchmark>) -> mpsc::UnboundedSender<i64> {
    let (queue, mut ids) = mpsc::unbounded_channel::<i64>();
    tokio::spawn(async move {
        while let Some(id) = ids.recv().await {
            let outcome = match store.predictions(id).await {
                Ok(Some(text)) => {
                    let benchmark = benchmark.clone();
                    tokio::task::spawn_blocking(move || {
                        benchmark
                            .evaluate(&text)
                            .map(|(_, scores)| scores.json())
                            .map_err(|e| e.to_string())
                    })
                    .await
                    .unwrap_or_else(|e| Err(format!("the evaluation failed: {e}")))
                }
                Ok(None) => continue,
                Err(e) => Err(e.to_string()),
            };
            if let Err(e) = store.finish(id, outcome).await {
                eprintln!("mroi-server: cannot store the scores of submission {id}: {e}");
            }
        }
    });
    queue
}
