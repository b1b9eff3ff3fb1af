//! `recmv serve`'s settings, each a flag with an environment variable, and the API key file.
//! Keys map to tenants (with their webhook secrets); without keys the server only binds loopback.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::jobs::webhook::{Net, Secret, SecretError, TargetPolicy};

#[derive(Debug, Clone, clap::Args)]
pub struct ServeConfig {
    /// Address to listen on.
    #[arg(long, env = "RECMV_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// Folder for captures, artifacts and checkpoints.
    #[arg(long, env = "RECMV_DATA_DIR", default_value = "./var")]
    pub data_dir: PathBuf,
    /// Database URL: `sqlite://PATH` (default: `recmv.db` inside --data-dir), or `postgres://...` for a
    /// queue that API and worker hosts share.
    #[arg(long, env = "RECMV_DATABASE_URL")]
    pub database_url: Option<String>,
    /// Where captures, artifacts and checkpoints are kept: `file:///ABS/DIR` (default: --data-dir) or
    /// `s3://BUCKET/PREFIX`, with credentials, region and endpoint from the usual AWS environment variables
    /// (AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION, AWS_ENDPOINT, AWS_ALLOW_HTTP, ...).
    #[arg(long, env = "RECMV_OBJECT_STORE")]
    pub object_store: Option<String>,
    /// What this process does: `api` serves the HTTP API from the shared store, `worker` claims and runs
    /// jobs within its own thread budget (and serves only health, readiness and metrics), `all` both.
    #[arg(long, env = "RECMV_ROLE", value_enum, default_value_t = Role::All)]
    pub role: Role,
    /// Jobs that may run at once.
    #[arg(long, env = "RECMV_WORKERS", default_value_t = 2)]
    pub workers: usize,
    /// Threads all running jobs share (0 = the machine's cores); a job's own `threads` come out of it.
    #[arg(long, env = "RECMV_TOTAL_THREADS", default_value_t = 0)]
    pub total_threads: usize,
    /// Threads a job gets when its request names none.
    #[arg(long, env = "RECMV_JOB_THREADS", default_value_t = 1)]
    pub job_threads: usize,
    /// Largest capture upload in bytes.
    #[arg(long, env = "RECMV_MAX_UPLOAD_BYTES", default_value_t = 2 << 30)]
    pub max_upload_bytes: u64,
    /// Largest uncompressed capture in bytes (zip bombs stop here).
    #[arg(long, env = "RECMV_MAX_CAPTURE_BYTES", default_value_t = 8 << 30)]
    pub max_capture_bytes: u64,
    /// Seconds a finished job and its artifacts are kept (0 = forever); a capture no job uses is kept as
    /// long after its upload.
    #[arg(long, env = "RECMV_ARTIFACT_RETENTION_SECS", default_value_t = 7 * 24 * 3600)]
    pub artifact_retention_secs: u64,
    /// File of API keys, one `KEY TENANT [WEBHOOK_SECRET]` per line; when set every /v1 route needs
    /// `Authorization: Bearer KEY`. A tenant without a `whsec_...` secret gets one generated, shown once.
    #[arg(long, env = "RECMV_API_KEYS")]
    pub api_keys: Option<PathBuf>,
    /// Requests per second each tenant may make to /v1 routes, refilled continuously (0 = unlimited).
    #[arg(long, env = "RECMV_RATE_LIMIT_PER_SECOND", default_value_t = 0)]
    pub rate_limit_per_second: u32,
    /// Requests a tenant may make at once before the per-second rate applies (0 = the per-second rate).
    #[arg(long, env = "RECMV_RATE_LIMIT_BURST", default_value_t = 0)]
    pub rate_limit_burst: u32,
    /// Origins allowed by CORS (comma separated), e.g. a dashboard's `https://dash.example.com`.
    #[arg(long, env = "RECMV_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
    /// Seconds before a short request (everything but uploads, downloads and event streams) times out.
    #[arg(long, env = "RECMV_REQUEST_TIMEOUT_SECS", default_value_t = 30)]
    pub request_timeout_secs: u64,
    /// Short requests served at once; more are refused with 503.
    #[arg(long, env = "RECMV_MAX_CONCURRENT_REQUESTS", default_value_t = 1024)]
    pub max_concurrent_requests: usize,
    /// Uploads received at once; more are refused with 503.
    #[arg(long, env = "RECMV_MAX_CONCURRENT_UPLOADS", default_value_t = 8)]
    pub max_concurrent_uploads: usize,
    /// Event streams and downloads open at once; more are refused with 503.
    #[arg(long, env = "RECMV_MAX_STREAMS", default_value_t = 4096)]
    pub max_streams: usize,
    /// Attempts per job before it fails for good.
    #[arg(long, env = "RECMV_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: i64,
    /// Milliseconds between lease heartbeats of a running job.
    #[arg(long, env = "RECMV_HEARTBEAT_MS", default_value_t = 2000)]
    pub heartbeat_ms: u64,
    /// Milliseconds without a heartbeat after which a running job is re-queued.
    #[arg(long, env = "RECMV_LEASE_TIMEOUT_MS", default_value_t = 30_000)]
    pub lease_timeout_ms: u64,
    /// Seconds between SSE keep-alive comments.
    #[arg(long, env = "RECMV_SSE_KEEPALIVE_SECS", default_value_t = 15)]
    pub sse_keepalive_secs: u64,
    /// Networks webhooks may reach although private, loopback or link-local (comma-separated CIDRs such
    /// as `10.20.0.0/16`); without them such addresses are refused.
    #[arg(long, env = "RECMV_WEBHOOK_ALLOW", value_delimiter = ',')]
    pub webhook_allow: Vec<String>,
    /// Testing aid: accept http:// webhook URLs to loopback hosts (which --webhook-allow must list too).
    #[arg(long, env = "RECMV_WEBHOOK_ALLOW_HTTP")]
    pub webhook_allow_http: bool,
    /// Attempts per webhook delivery before it is marked failed.
    #[arg(long, env = "RECMV_WEBHOOK_MAX_ATTEMPTS", default_value_t = 8)]
    pub webhook_max_attempts: i64,
    /// Milliseconds before a delivery's first retry; each later one waits twice as long (jittered, at most
    /// an hour), and at least as long as the receiver's Retry-After.
    #[arg(long, env = "RECMV_WEBHOOK_BACKOFF_MS", default_value_t = 2000)]
    pub webhook_backoff_ms: u64,
    /// Milliseconds one delivery attempt may take, connecting and answering.
    #[arg(long, env = "RECMV_WEBHOOK_TIMEOUT_MS", default_value_t = 10_000)]
    pub webhook_timeout_ms: u64,
    /// Seconds at least between two `progress` deliveries of a job; the progress events in between are not
    /// delivered (the event stream has them all).
    #[arg(long, env = "RECMV_WEBHOOK_PROGRESS_SECS", default_value_t = 5)]
    pub webhook_progress_secs: u64,
    /// SMPL-layout body model (.npz); default the embedded open body. Set from the global `--body-model`.
    #[arg(skip)]
    pub body_model: Option<PathBuf>,
    /// Testing aid, off by default: milliseconds the pipeline sleeps after each finished stage, so tests
    /// can interrupt a job between checkpoints. Never set it in production.
    #[arg(long, env = "RECMV_STAGE_DELAY_MS", default_value_t = 0)]
    pub stage_delay_ms: u64,
}

/// A process's part in a deployment; API and worker hosts scale apart over a shared database and store.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    Api,
    Worker,
    All,
}

impl Role {
    /// Serves /v1 (uploads, jobs, events, downloads).
    pub fn serves_api(self) -> bool {
        matches!(self, Role::Api | Role::All)
    }

    /// Claims and runs jobs, reaps lost ones, delivers webhooks and sweeps retention.
    pub fn runs_jobs(self) -> bool {
        matches!(self, Role::Worker | Role::All)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("reading the API key file {path}: {source}")]
    KeyFile {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: expected `KEY TENANT [WEBHOOK_SECRET]`")]
    KeyLine { path: String, line: usize },
    #[error("{path}:{line}: the webhook secret: {source}")]
    KeySecret {
        path: String,
        line: usize,
        #[source]
        source: SecretError,
    },
    #[error("{path}:{line}: tenant {tenant} has another webhook secret on an earlier line")]
    SecondSecret {
        path: String,
        line: usize,
        tenant: String,
    },
    #[error("{path}: no API keys in the file")]
    NoKeys { path: String },
    #[error("refusing to listen on {0} without API keys: pass --api-keys FILE, or bind a loopback address")]
    PublicWithoutKeys(SocketAddr),
    #[error("{0}")]
    Invalid(String),
}

/// API keys by the sha256 of the key, so a lookup compares digests, not the secrets themselves; and the
/// webhook secrets the file gives its tenants.
#[derive(Debug, Clone, Default)]
pub struct ApiKeys {
    by_digest: HashMap<[u8; 32], String>,
    secrets: HashMap<String, Secret>,
}

impl ApiKeys {
    pub fn load(path: &Path) -> Result<ApiKeys, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::KeyFile {
            path: shown.clone(),
            source,
        })?;
        let mut keys = ApiKeys::default();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut parts = line.split_whitespace();
            match (parts.next(), parts.next(), parts.next(), parts.next()) {
                (Some(key), Some(tenant), secret, None) => {
                    keys.by_digest.insert(digest(key), tenant.to_string());
                    if let Some(secret) = secret {
                        keys.add_secret(&shown, i + 1, tenant, secret)?;
                    }
                }
                _ => {
                    return Err(ConfigError::KeyLine {
                        path: shown,
                        line: i + 1,
                    });
                }
            }
        }
        if keys.by_digest.is_empty() {
            return Err(ConfigError::NoKeys { path: shown });
        }
        Ok(keys)
    }

    fn add_secret(&mut self, path: &str, line: usize, tenant: &str, text: &str) -> Result<(), ConfigError> {
        let secret = Secret::parse(text).map_err(|source| ConfigError::KeySecret {
            path: path.to_string(),
            line,
            source,
        })?;
        match self.secrets.get(tenant) {
            Some(known) if *known != secret => Err(ConfigError::SecondSecret {
                path: path.to_string(),
                line,
                tenant: tenant.to_string(),
            }),
            _ => {
                self.secrets.insert(tenant.to_string(), secret);
                Ok(())
            }
        }
    }

    pub fn tenant(&self, key: &str) -> Option<&str> {
        self.by_digest.get(&digest(key)).map(String::as_str)
    }

    /// Every tenant of the file, sorted.
    pub fn tenants(&self) -> Vec<String> {
        let mut t: Vec<String> = self.by_digest.values().cloned().collect();
        t.sort();
        t.dedup();
        t
    }

    /// The webhook secret the file gives the tenant.
    pub fn secret(&self, tenant: &str) -> Option<&Secret> {
        self.secrets.get(tenant)
    }
}

fn digest(key: &str) -> [u8; 32] {
    Sha256::digest(key.as_bytes()).into()
}

impl ServeConfig {
    /// Keys when configured; refuses a non-loopback bind without them.
    pub fn keys(&self) -> Result<Option<ApiKeys>, ConfigError> {
        let keys = self.api_keys.as_deref().map(ApiKeys::load).transpose()?;
        if keys.is_none() && !self.bind.ip().is_loopback() {
            return Err(ConfigError::PublicWithoutKeys(self.bind));
        }
        Ok(keys)
    }

    pub fn check(&self) -> Result<(), ConfigError> {
        if self.workers == 0 {
            return Err(ConfigError::Invalid("--workers must be at least 1".into()));
        }
        if self.job_threads == 0 {
            return Err(ConfigError::Invalid("--job-threads must be at least 1".into()));
        }
        if self.heartbeat_ms == 0 || self.lease_timeout_ms <= self.heartbeat_ms {
            return Err(ConfigError::Invalid(
                "--lease-timeout-ms must be longer than --heartbeat-ms (and that above 0)".into(),
            ));
        }
        if self.max_attempts < 1 {
            return Err(ConfigError::Invalid("--max-attempts must be at least 1".into()));
        }
        if self.webhook_max_attempts < 1 {
            return Err(ConfigError::Invalid(
                "--webhook-max-attempts must be at least 1".into(),
            ));
        }
        if self.webhook_timeout_ms == 0 || self.webhook_backoff_ms == 0 {
            return Err(ConfigError::Invalid(
                "--webhook-timeout-ms and --webhook-backoff-ms must be above 0".into(),
            ));
        }
        self.webhook_policy().map(|_| ())
    }

    /// What webhooks may reach, from --webhook-allow and --webhook-allow-http.
    pub fn webhook_policy(&self) -> Result<TargetPolicy, ConfigError> {
        let allow = self
            .webhook_allow
            .iter()
            .filter(|n| !n.trim().is_empty())
            .map(|n| n.parse::<Net>())
            .collect::<Result<Vec<Net>, String>>()
            .map_err(|e| ConfigError::Invalid(format!("--webhook-allow: {e}")))?;
        Ok(TargetPolicy {
            allow,
            allow_http: self.webhook_allow_http,
        })
    }

    /// The thread budget, with 0 meaning every core.
    pub fn thread_budget(&self) -> usize {
        if self.total_threads > 0 {
            self.total_threads
        } else {
            std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_file_maps_keys_to_tenants() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("keys");
        std::fs::write(&p, "# comment\nk1 alice\n\n  k2   bob \n").unwrap();
        let keys = ApiKeys::load(&p).unwrap();
        assert_eq!(keys.tenant("k1"), Some("alice"));
        assert_eq!(keys.tenant("k2"), Some("bob"));
        assert_eq!(keys.tenant("k3"), None);
        std::fs::write(&p, "k1 alice extra\n").unwrap();
        assert!(matches!(
            ApiKeys::load(&p),
            Err(ConfigError::KeySecret { line: 1, .. })
        ));
        std::fs::write(&p, "# none\n").unwrap();
        assert!(matches!(ApiKeys::load(&p), Err(ConfigError::NoKeys { .. })));
    }

    #[test]
    fn key_file_gives_webhook_secrets() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("keys");
        let s1 = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw";
        std::fs::write(&p, format!("k1 alice {s1}\nk2 alice {s1}\nk3 bob\n")).unwrap();
        let keys = ApiKeys::load(&p).unwrap();
        assert_eq!(keys.tenants(), ["alice", "bob"]);
        assert_eq!(keys.secret("alice").map(Secret::encode).as_deref(), Some(s1));
        assert!(keys.secret("bob").is_none());
        std::fs::write(&p, "k1 alice whsec_short\n").unwrap();
        assert!(matches!(
            ApiKeys::load(&p),
            Err(ConfigError::KeySecret { line: 1, .. })
        ));
        let other = Secret::generate().unwrap().encode();
        std::fs::write(&p, format!("k1 alice {s1}\nk2 alice {other}\n")).unwrap();
        assert!(matches!(
            ApiKeys::load(&p),
            Err(ConfigError::SecondSecret { line: 2, .. })
        ));
        std::fs::write(&p, format!("k1 alice {s1} extra\n")).unwrap();
        assert!(matches!(
            ApiKeys::load(&p),
            Err(ConfigError::KeyLine { line: 1, .. })
        ));
    }
}
