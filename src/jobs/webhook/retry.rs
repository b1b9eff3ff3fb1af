//! When a delivery is tried again: on network errors, 408, 429 and 5xx, after an exponential backoff with
//! jitter that is at least the receiver's Retry-After; any other answer, or the last attempt, ends it.

use std::time::{Duration, SystemTime};

/// What an answer (or its absence) means for the delivery.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Delivered,
    Retry,
    GiveUp,
}

/// 2xx delivers; the receiver being busy or broken is worth another try; anything else will not change.
pub fn verdict(status: u16) -> Verdict {
    match status {
        200..=299 => Verdict::Delivered,
        408 | 429 | 500..=599 => Verdict::Retry,
        _ => Verdict::GiveUp,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    /// The delay after the first failed attempt.
    pub base: Duration,
    pub max: Duration,
}

impl Backoff {
    /// The delay after attempt `attempt` (from 1) failed: base * 2^(attempt-1), scaled by a jitter in
    /// [0.75, 1] from `unit` in [0, 1), capped at `max`. The jitter keeps each delay above the one before,
    /// so retries spread out without ever coming closer together.
    pub fn delay(&self, attempt: i64, unit: f64) -> Duration {
        let doublings = attempt.clamp(1, 32) - 1;
        let full = self.base.saturating_mul(1u32 << doublings.min(31)).min(self.max);
        full.mul_f64(0.75 + 0.25 * unit.clamp(0.0, 1.0))
    }

    /// The delay before the next attempt, honouring the receiver's Retry-After (capped at `max`).
    pub fn next(&self, attempt: i64, unit: f64, retry_after: Option<Duration>) -> Duration {
        let ours = self.delay(attempt, unit);
        match retry_after {
            Some(theirs) => ours.max(theirs.min(self.max)),
            None => ours,
        }
    }
}

/// A Retry-After value: delay-seconds or an HTTP date, as a delay from `now`.
pub fn retry_after(value: &str, now: SystemTime) -> Option<Duration> {
    let value = value.trim();
    if let Ok(secs) = value.parse::<u64>() {
        return Some(Duration::from_secs(secs));
    }
    let at = httpdate::parse_http_date(value).ok()?;
    Some(at.duration_since(now).unwrap_or(Duration::ZERO))
}

/// A uniform number in [0, 1) from the system's random source (0.5 if it fails: jitter is no secret).
pub fn unit_random() -> f64 {
    getrandom::u64().map_or(0.5, |r| (r >> 11) as f64 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_decide() {
        assert_eq!(verdict(200), Verdict::Delivered);
        assert_eq!(verdict(204), Verdict::Delivered);
        assert_eq!(verdict(500), Verdict::Retry);
        assert_eq!(verdict(503), Verdict::Retry);
        assert_eq!(verdict(429), Verdict::Retry);
        assert_eq!(verdict(408), Verdict::Retry);
        assert_eq!(verdict(301), Verdict::GiveUp, "redirects are not followed");
        assert_eq!(verdict(400), Verdict::GiveUp);
        assert_eq!(verdict(404), Verdict::GiveUp);
    }

    #[test]
    fn backoff_doubles_with_jitter_and_caps() {
        let b = Backoff {
            base: Duration::from_secs(1),
            max: Duration::from_secs(60),
        };
        assert_eq!(b.delay(1, 0.0), Duration::from_millis(750));
        assert_eq!(b.delay(1, 1.0), Duration::from_secs(1));
        assert_eq!(b.delay(2, 0.0), Duration::from_millis(1500));
        assert_eq!(b.delay(3, 0.5), Duration::from_millis(3500));
        assert_eq!(b.delay(40, 1.0), Duration::from_secs(60));
        // The shortest next delay is longer than the longest one before it.
        for n in 1..6 {
            assert!(b.delay(n + 1, 0.0) > b.delay(n, 1.0), "attempt {n}");
        }
        assert_eq!(
            b.next(1, 1.0, Some(Duration::from_secs(7))),
            Duration::from_secs(7)
        );
        assert_eq!(
            b.next(3, 1.0, Some(Duration::from_secs(1))),
            Duration::from_secs(4)
        );
        assert_eq!(
            b.next(1, 1.0, Some(Duration::from_secs(3600))),
            Duration::from_secs(60)
        );
        for _ in 0..100 {
            let u = unit_random();
            assert!((0.0..1.0).contains(&u));
        }
    }

    #[test]
    fn retry_after_seconds_and_dates() {
        let now = httpdate::parse_http_date("Sun, 06 Nov 1994 08:49:37 GMT").unwrap();
        assert_eq!(retry_after("120", now), Some(Duration::from_secs(120)));
        assert_eq!(
            retry_after("Sun, 06 Nov 1994 08:50:07 GMT", now),
            Some(Duration::from_secs(30))
        );
        assert_eq!(
            retry_after("Sun, 06 Nov 1994 08:00:00 GMT", now),
            Some(Duration::ZERO)
        );
        assert_eq!(retry_after("soon", now), None);
        assert_eq!(retry_after("-5", now), None);
    }
}
