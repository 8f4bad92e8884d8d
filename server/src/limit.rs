//! Per-client rate limit of the requests that write (registrations and uploads): a
//! token bucket per client address.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::Instant;

/// Token buckets by client address.
#[derive(Debug)]
pub struct RateLimit {
    /// Requests a client may make at once (the bucket's size).
    pub burst: f64,
    /// Tokens a client gets back per second.
    pub per_second: f64,
    buckets: Mutex<HashMap<IpAddr, (f64, Instant)>>,
}

impl RateLimit {
    /// `per_minute` requests a minute, up to `burst` at once.
    pub fn new(per_minute: f64, burst: f64) -> Self {
        Self {
            burst,
            per_second: per_minute / 60.0,
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// Takes a token for `client`: `Ok`, or `Err(seconds)` until the next one.
    pub fn take(&self, client: IpAddr) -> Result<(), f64> {
        self.take_at(client, Instant::now())
    }

    fn take_at(&self, client: IpAddr, now: Instant) -> Result<(), f64> {
        let mut buckets = self.buckets.lock().unwrap_or_else(|p| p.into_inner());
        // Full buckets carry no information: drop them now and then so the map stays
        // as small as the set of recent clients.
        if buckets.len() > 10_000 {
            let (burst, rate) = (self.burst, self.per_second);
            buckets.retain(|_, (tokens, at)| {
                *tokens + rate * now.duration_since(*at).as_secs_f64() < burst
            });
        }
        let (tokens, at) = buckets.entry(client).or_insert((self.burst, now));
        *tokens =
            (*tokens + self.per_second * now.duration_since(*at).as_secs_f64()).min(self.burst);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else if self.per_second > 0.0 {
            Err((1.0 - *tokens) / self.per_second)
        } else {
            Err(f64::INFINITY)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_burst_then_one_per_refill_per_client() {
        let limit = RateLimit::new(60.0, 3.0);
        let (a, b): (IpAddr, IpAddr) = ("127.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let start = Instant::now();
        for _ in 0..3 {
            assert!(limit.take_at(a, start).is_ok());
        }
        let wait = limit.take_at(a, start).unwrap_err();
        assert!((wait - 1.0).abs() < 1e-9, "{wait}");
        // Another client has its own bucket.
        assert!(limit.take_at(b, start).is_ok());
        // One second later, one more.
        let later = start + Duration::from_secs(1);
        assert!(limit.take_at(a, later).is_ok());
        assert!(limit.take_at(a, later).is_err());
    }
}
