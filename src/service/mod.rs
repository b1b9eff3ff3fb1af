//! `recmv serve`: the HTTP API over the durable job queue (axum, tokio, tower-http).
//! The root composes: the route table, shared layers, the state; resources live in their own modules.
//!
//! Layers: every request gets an `x-request-id` (kept from the client or made), a tracing span carrying
//! it, CORS for the configured origins and a latency observation; /v1 routes are authenticated, then rate
//! limited per tenant. Short routes also get a timeout and a global concurrency limit that sheds load
//! with 503; uploads and streams (SSE, downloads) get their own limits and no timeout, so neither is ever
//! cut off while in progress. Beside the job workers runs the webhook dispatcher (`jobs::webhook`).

mod artifacts;
mod captures;
pub mod config;
mod dashboard;
mod error;
mod events;
mod extract;
mod jobs_api;
mod limits;
mod ops;
mod webhooks;

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use axum::error_handling::HandleErrorLayer;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderName, HeaderValue, Method, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodRouter, delete, get, post};
use tower::ServiceBuilder;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;

use crate::body::BodyModel;
use crate::capture::Limits;
use crate::jobs::Notice;
use crate::jobs::metrics::{Histogram, label_value};
use crate::jobs::webhook::retry::Backoff;
use crate::jobs::webhook::{ClientError, Deliveries, TargetPolicy, WebhookConfig};
use crate::jobs::{Jobs, JobsConfig};
use crate::store::{Blobs, JobStore, Signal, SqlStore, StoreError, WebhookStore, scratch_for};

pub use config::{ApiKeys, ConfigError, Role, ServeConfig};
pub use error::ApiError;
use extract::Tenant;

/// Largest JSON body accepted.
pub const JSON_LIMIT: usize = 64 * 1024;

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("the data folder {path} (--data-dir) is not usable: {source}")]
    DataDir {
        path: String,
        #[source]
        source: StoreError,
    },
    #[error("the object store {url} (--object-store) is not usable: {source}")]
    ObjectStore {
        url: String,
        #[source]
        source: StoreError,
    },
    #[error("opening the database {what}: {source}")]
    Database {
        what: String,
        #[source]
        source: StoreError,
    },
    #[error("body model: {0}")]
    Body(#[from] crate::body::BodyError),
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("validation thread pool: {0}")]
    Pool(#[from] rayon::ThreadPoolBuildError),
    #[error("webhook secrets: {0}")]
    Secrets(#[from] webhooks::SecretsError),
    #[error("{0}")]
    WebhookClient(#[from] ClientError),
}

/// The one shared state: configuration, the stores, the running queue.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

pub struct Inner {
    config: ServeConfig,
    keys: Option<ApiKeys>,
    store: Arc<dyn JobStore>,
    /// The webhook outbox and secrets (the same database as `store`).
    hooks: Arc<dyn WebhookStore>,
    files: Arc<Blobs>,
    jobs: Arc<Jobs>,
    deliveries: Arc<Deliveries>,
    webhook_policy: TargetPolicy,
    /// Per-tenant request rate on /v1; `None` when unlimited.
    limiter: Option<limits::TenantLimiter>,
    /// Uploads are validated here, one at a time, so validation never takes a running job's cores.
    validation_pool: Arc<rayon::ThreadPool>,
    /// The body model jobs run with; the capture check poses it too.
    body: Arc<BodyModel>,
    http_latency: Histogram,
    thread_budget: usize,
}

impl std::ops::Deref for AppState {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

/// Which layers a route gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Group {
    Short,
    Upload,
    Stream,
    /// Unauthenticated operations routes (health, metrics, spec).
    Ops,
    /// The dashboard's static files: unauthenticated (they hold no data), served where the API is.
    Static,
}

fn route_table() -> Vec<(Method, &'static str, Group, MethodRouter<AppState>)> {
    use Group::*;
    vec![
        (Method::GET, "/healthz", Ops, get(ops::healthz)),
        (Method::GET, "/readyz", Ops, get(ops::readyz)),
        (Method::GET, "/metrics", Ops, get(ops::metrics)),
        (Method::GET, "/openapi.yaml", Ops, get(ops::openapi)),
        (Method::GET, "/", Static, get(dashboard::index)),
        (Method::GET, "/dashboard/{*name}", Static, get(dashboard::asset)),
        (Method::POST, "/v1/captures", Upload, post(captures::create)),
        (
            Method::GET,
            "/v1/captures/{capture_id}",
            Short,
            get(captures::get_one),
        ),
        (
            Method::GET,
            "/v1/captures/{capture_id}/preview.png",
            Stream,
            get(captures::preview),
        ),
        (
            Method::DELETE,
            "/v1/captures/{capture_id}",
            Short,
            delete(captures::remove),
        ),
        (Method::POST, "/v1/jobs", Short, post(jobs_api::create)),
        (Method::GET, "/v1/jobs", Short, get(jobs_api::list)),
        (Method::GET, "/v1/jobs/{job_id}", Short, get(jobs_api::get_one)),
        (
            Method::DELETE,
            "/v1/jobs/{job_id}",
            Short,
            delete(jobs_api::remove),
        ),
        (
            Method::POST,
            "/v1/jobs/{job_id}/cancel",
            Short,
            post(jobs_api::cancel),
        ),
        (
            Method::GET,
            "/v1/jobs/{job_id}/events",
            Stream,
            get(events::follow),
        ),
        (
            Method::GET,
            "/v1/jobs/{job_id}/deliveries",
            Short,
            get(webhooks::list),
        ),
        (
            Method::GET,
            "/v1/jobs/{job_id}/result.glb",
            Stream,
            get(artifacts::result_glb),
        ),
        (
            Method::GET,
            "/v1/jobs/{job_id}/artifacts/{*name}",
            Stream,
            get(artifacts::one),
        ),
    ]
}

/// Every (method, path template) the router serves, with `{*name}` written `{name}` as OpenAPI does.
pub fn routes() -> Vec<(String, String)> {
    route_table()
        .into_iter()
        .map(|(m, p, _, _)| (m.as_str().to_ascii_lowercase(), p.replace("{*", "{")))
        .collect()
}

async fn shed(err: tower::BoxError) -> ApiError {
    if err.is::<tower::timeout::error::Elapsed>() {
        ApiError::Timeout
    } else if err.is::<tower::load_shed::error::Overloaded>() {
        ApiError::Overloaded
    } else {
        ApiError::Internal(format!("middleware: {err}"))
    }
}

/// The whole application, state attached.
pub fn router(state: AppState) -> Router {
    let c = &state.config;
    let mut groups: Vec<(Group, Router<AppState>)> = [
        Group::Short,
        Group::Upload,
        Group::Stream,
        Group::Ops,
        Group::Static,
    ]
    .into_iter()
    .map(|g| (g, Router::new()))
    .collect();
    // A worker host serves only the operations routes: probes and scrapers reach it, clients never do.
    if !c.role.serves_api() {
        groups.retain(|(g, _)| *g == Group::Ops);
    }
    for (_, path, group, handler) in route_table() {
        if let Some((_, r)) = groups.iter_mut().find(|(g, _)| *g == group) {
            *r = std::mem::take(r).route(path, handler);
        }
    }
    let mut app = Router::new();
    for (group, r) in groups {
        let r = match group {
            Group::Short => r.layer(axum::extract::DefaultBodyLimit::max(JSON_LIMIT)).layer(
                ServiceBuilder::new()
                    .layer(HandleErrorLayer::new(shed))
                    .layer(tower::load_shed::LoadShedLayer::new())
                    .layer(tower::limit::GlobalConcurrencyLimitLayer::new(
                        c.max_concurrent_requests,
                    ))
                    .layer(tower::timeout::TimeoutLayer::new(Duration::from_secs(
                        c.request_timeout_secs.max(1),
                    ))),
            ),
            Group::Upload => r.layer(
                ServiceBuilder::new()
                    .layer(HandleErrorLayer::new(shed))
                    .layer(tower::load_shed::LoadShedLayer::new())
                    .layer(tower::limit::GlobalConcurrencyLimitLayer::new(
                        c.max_concurrent_uploads,
                    )),
            ),
            Group::Stream => r.layer(
                ServiceBuilder::new()
                    .layer(HandleErrorLayer::new(shed))
                    .layer(tower::load_shed::LoadShedLayer::new())
                    .layer(tower::limit::GlobalConcurrencyLimitLayer::new(c.max_streams)),
            ),
            Group::Ops | Group::Static => r,
        };
        // Route layers added later run first: authenticate finds the tenant the throttle counts against.
        let r = if matches!(group, Group::Ops | Group::Static) {
            r
        } else {
            r.route_layer(middleware::from_fn_with_state(state.clone(), limits::throttle))
                .route_layer(middleware::from_fn_with_state(state.clone(), authenticate))
        };
        app = app.merge(r);
    }
    let x_request_id = HeaderName::from_static("x-request-id");
    app.fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), observe))
        .layer(cors(&state.config.cors_origins))
        .layer(PropagateRequestIdLayer::new(x_request_id.clone()))
        .layer(TraceLayer::new_for_http().make_span_with(|req: &Request| {
            let id = req
                .headers()
                .get("x-request-id")
                .and_then(|v| v.to_str().ok())
                .unwrap_or("-");
            tracing::info_span!("request", id = %id, method = %req.method(), uri = %req.uri())
        }))
        .layer(SetRequestIdLayer::new(x_request_id, MakeRequestUuid))
        .with_state(state)
}

fn cors(origins: &[String]) -> CorsLayer {
    let list: Vec<HeaderValue> = origins
        .iter()
        .filter_map(|o| HeaderValue::from_str(o.trim()).ok())
        .collect();
    if list.is_empty() {
        return CorsLayer::new();
    }
    CorsLayer::new()
        .allow_origin(AllowOrigin::list(list))
        .allow_methods([Method::GET, Method::POST, Method::DELETE])
        .allow_headers([
            header::AUTHORIZATION,
            header::CONTENT_TYPE,
            header::RANGE,
            header::IF_NONE_MATCH,
            HeaderName::from_static("idempotency-key"),
            HeaderName::from_static("last-event-id"),
        ])
        .expose_headers([
            header::LOCATION,
            header::ETAG,
            header::CONTENT_RANGE,
            header::ACCEPT_RANGES,
            header::RETRY_AFTER,
            HeaderName::from_static("x-request-id"),
            HeaderName::from_static("idempotent-replayed"),
        ])
        .max_age(Duration::from_secs(600))
}

async fn authenticate(State(app): State<AppState>, mut req: Request, next: Next) -> Response {
    let tenant = match &app.keys {
        None => "default".to_string(),
        Some(keys) => {
            let presented = req
                .headers()
                .get(header::AUTHORIZATION)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| {
                    let (scheme, key) = v.split_once(' ')?;
                    scheme.eq_ignore_ascii_case("bearer").then(|| key.trim())
                });
            match presented {
                None => {
                    return ApiError::Unauthorized("this route needs `Authorization: Bearer KEY`".into())
                        .into_response();
                }
                Some(key) => match keys.tenant(key) {
                    Some(t) => t.to_string(),
                    None => return ApiError::Unauthorized("the API key is not known".into()).into_response(),
                },
            }
        }
    };
    req.extensions_mut().insert(Tenant(tenant));
    next.run(req).await
}

async fn observe(State(app): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_string())
        .unwrap_or_else(|| "unmatched".into());
    let method = req.method().clone();
    let t0 = Instant::now();
    let resp = next.run(req).await;
    let labels = format!(
        "method=\"{}\",route=\"{}\",status=\"{}\"",
        method,
        label_value(&route),
        resp.status().as_u16()
    );
    app.http_latency.observe(&labels, t0.elapsed().as_secs_f64());
    resp
}

async fn not_found(req: Request) -> ApiError {
    ApiError::RouteNotFound(format!("{} {}", req.method(), req.uri().path()))
}

async fn method_not_allowed(req: Request) -> ApiError {
    ApiError::MethodNotAllowed(req.method().to_string())
}

/// The configured database, else `recmv.db` in the data folder; a failure names which one.
async fn open_database(config: &ServeConfig) -> Result<SqlStore, ServeError> {
    let (what, opened) = match &config.database_url {
        Some(url) => (format!("{url} (--database-url)"), SqlStore::open(url).await),
        None => {
            let path = config.data_dir.join("recmv.db");
            (path.display().to_string(), SqlStore::open_file(&path).await)
        }
    };
    opened.map_err(|source| ServeError::Database { what, source })
}

/// The configured object store, else the data folder; scratch files stay in the local temp folder.
fn open_objects(config: &ServeConfig) -> Result<Blobs, ServeError> {
    let Some(url) = &config.object_store else {
        return Blobs::in_dir(&config.data_dir).map_err(|source| ServeError::DataDir {
            path: config.data_dir.display().to_string(),
            source,
        });
    };
    // The S3 client reads its settings as the AWS SDKs do, from AWS_* variables.
    let aws: Vec<(String, String)> = std::env::vars().filter(|(k, _)| k.starts_with("AWS_")).collect();
    url::Url::parse(url)
        .map_err(|_| StoreError::Url(url.clone()))
        .and_then(|u| Blobs::open(&u, &scratch_for(&config.data_dir), &aws))
        .map_err(|source| ServeError::ObjectStore {
            url: url.clone(),
            source,
        })
}

/// Turns what other hosts announce through the database into this host's notices: queued jobs wake its
/// workers, new events wake its event streams and webhook dispatcher.
fn relay(jobs: Arc<Jobs>, mut signals: tokio::sync::mpsc::Receiver<Signal>) {
    tokio::spawn(async move {
        while let Some(signal) = signals.recv().await {
            match signal {
                Signal::Queued { .. } => jobs.wake(),
                Signal::Events { job_id } => jobs.announce(Notice::Events { job_id }),
                Signal::Deleted { job_id } => jobs.announce(Notice::Deleted { job_id }),
                Signal::Reconnected => {
                    jobs.wake();
                    jobs.announce(Notice::Resync);
                }
            }
        }
    });
}

/// Builds the state: database (migrated), the object store, body model, and the started queue.
pub async fn build(config: ServeConfig) -> Result<AppState, ServeError> {
    config.check()?;
    let keys = config.keys()?;
    std::fs::create_dir_all(&config.data_dir).map_err(|source| ServeError::Io {
        what: format!("creating the data folder {}", config.data_dir.display()),
        source,
    })?;
    let files = open_objects(&config)?;
    let sql = open_database(&config).await?;
    let signals = sql.listen().await.map_err(|source| ServeError::Database {
        what: "listening for other hosts' notifications".into(),
        source,
    })?;
    let body_path = config.body_model.clone();
    let body = tokio::task::spawn_blocking(move || BodyModel::resolve(body_path.as_deref()))
        .await
        .map_err(|e| ServeError::Io {
            what: "loading the body model".into(),
            source: std::io::Error::other(e),
        })??;
    let thread_budget = config.thread_budget();
    let limits = Limits {
        max_total_bytes: config.max_capture_bytes,
        ..Limits::default()
    };
    let jobs_config = JobsConfig {
        workers: config.workers,
        total_threads: thread_budget,
        heartbeat: Duration::from_millis(config.heartbeat_ms),
        lease_timeout: Duration::from_millis(config.lease_timeout_ms),
        poll: Duration::from_millis(500),
        retention: (config.artifact_retention_secs > 0)
            .then(|| Duration::from_secs(config.artifact_retention_secs)),
        stage_delay: Duration::from_millis(config.stage_delay_ms),
        capture_limits: limits,
        owner: format!("{}-{}", std::process::id(), uuid::Uuid::new_v4().simple()),
    };
    let sql = Arc::new(sql);
    let store: Arc<dyn JobStore> = sql.clone();
    let hooks: Arc<dyn WebhookStore> = sql;
    let deliveries = Deliveries::new(
        hooks.clone(),
        Arc::new(webhooks::JobPayloads(store.clone())),
        webhooks::secrets(hooks.as_ref(), keys.as_ref()).await?,
        webhook_config(&config)?,
    )?;
    let files = Arc::new(files);
    let body = Arc::new(body);
    let jobs = Jobs::new(store.clone(), files.clone(), body.clone(), jobs_config);
    if let Some(signals) = signals {
        relay(jobs.clone(), signals);
    }
    let limiter = limits::TenantLimiter::new(config.rate_limit_per_second, config.rate_limit_burst);
    let validation_pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .thread_name(|i| format!("validate-{i}"))
        .build()?;
    Ok(AppState(Arc::new(Inner {
        webhook_policy: config.webhook_policy()?,
        config,
        keys,
        store,
        hooks,
        files,
        jobs,
        deliveries,
        limiter,
        validation_pool: Arc::new(validation_pool),
        body,
        http_latency: Histogram::new(&[
            0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0,
        ]),
        thread_budget,
    })))
}

fn webhook_config(config: &ServeConfig) -> Result<WebhookConfig, ConfigError> {
    Ok(WebhookConfig {
        policy: config.webhook_policy()?,
        timeout: Duration::from_millis(config.webhook_timeout_ms),
        max_attempts: config.webhook_max_attempts,
        backoff: Backoff {
            base: Duration::from_millis(config.webhook_backoff_ms),
            max: Duration::from_secs(3600),
        },
        concurrency: 8,
        poll: Duration::from_secs(5),
    })
}

/// Runs the server until SIGINT or SIGTERM, on its own tokio runtime.
pub fn serve(config: ServeConfig) -> Result<(), ServeError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("recmv-http")
        .build()
        .map_err(|source| ServeError::Io {
            what: "starting the async runtime".into(),
            source,
        })?;
    rt.block_on(run(config))
}

async fn run(config: ServeConfig) -> Result<(), ServeError> {
    let bind = config.bind;
    let state = build(config).await?;
    if state.config.role.runs_jobs() {
        state.jobs.start();
        state.deliveries.start(state.jobs.subscribe());
    }
    let listener = tokio::net::TcpListener::bind(bind)
        .await
        .map_err(|source| ServeError::Io {
            what: format!("binding {bind}"),
            source,
        })?;
    let addr = listener.local_addr().map_err(|source| ServeError::Io {
        what: "reading the bound address".into(),
        source,
    })?;
    tracing::info!(%addr, auth = state.keys.is_some(), threads = state.thread_budget, role = ?state.config.role,
        "listening");
    // Tests and scripts read the port from this line when they bind port 0.
    println!("recmv listening on http://{addr}");
    let app = router(state);
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown())
        .await
        .map_err(|source| ServeError::Io {
            what: "serving".into(),
            source,
        })
}

async fn shutdown() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
    tracing::info!("shutting down; running jobs resume on the next start");
}
