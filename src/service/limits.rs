//! Per-tenant request rate limits on the /v1 routes (GCRA token buckets from `governor`, keyed by tenant).
//! A request over its tenant's rate answers 429 with the whole seconds until one more is allowed.

use std::num::NonZeroU32;
use std::time::Duration;

use axum::extract::{Request, State};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use governor::clock::Clock;
use governor::{DefaultKeyedRateLimiter, Quota, RateLimiter};

use super::AppState;
use super::error::ApiError;
use super::extract::Tenant;

/// One bucket per tenant. Tenants come from the key file (or are the one `default`), so the map is bounded.
pub struct TenantLimiter(DefaultKeyedRateLimiter<String>);

impl TenantLimiter {
    /// `None` when `per_second` is 0 (unlimited); a `burst` of 0 means one second's worth.
    pub fn new(per_second: u32, burst: u32) -> Option<TenantLimiter> {
        let rate = NonZeroU32::new(per_second)?;
        let burst = NonZeroU32::new(burst).unwrap_or(rate);
        Some(TenantLimiter(RateLimiter::keyed(
            Quota::per_second(rate).allow_burst(burst),
        )))
    }

    /// `Err(wait)` when the tenant is over its rate: how long until its next request is allowed.
    pub fn check(&self, tenant: &str) -> Result<(), Duration> {
        self.0
            .check_key(&tenant.to_string())
            .map_err(|not_until| not_until.wait_time_from(self.0.clock().now()))
    }
}

/// Whole seconds a client should wait, never 0: `Retry-After: 0` would invite an immediate retry that
/// fails again.
pub fn retry_after_secs(wait: Duration) -> u64 {
    (wait.as_secs() + u64::from(wait.subsec_nanos() > 0)).max(1)
}

/// Runs after authentication, which put the tenant in the request.
pub async fn throttle(State(app): State<AppState>, req: Request, next: Next) -> Response {
    if let (Some(limiter), Some(tenant)) = (&app.limiter, req.extensions().get::<Tenant>())
        && let Err(wait) = limiter.check(&tenant.0)
    {
        return ApiError::RateLimited(retry_after_secs(wait)).into_response();
    }
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retry_after_rounds_up_to_whole_seconds() {
        assert_eq!(retry_after_secs(Duration::ZERO), 1);
        assert_eq!(retry_after_secs(Duration::from_millis(1)), 1);
        assert_eq!(retry_after_secs(Duration::from_secs(1)), 1);
        assert_eq!(retry_after_secs(Duration::from_millis(1001)), 2);
        assert_eq!(retry_after_secs(Duration::from_secs(3)), 3);
    }

    #[test]
    fn burst_then_limited_per_tenant() {
        assert!(TenantLimiter::new(0, 5).is_none());
        let l = TenantLimiter::new(1, 3).unwrap();
        for _ in 0..3 {
            assert_eq!(l.check("a"), Ok(()));
        }
        let wait = l.check("a").unwrap_err();
        assert!(
            wait > Duration::ZERO && wait <= Duration::from_secs(1),
            "{wait:?}"
        );
        assert_eq!(l.check("b"), Ok(()));
    }
}
