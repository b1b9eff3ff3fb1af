//! The server's limits and start-up: per-tenant rate limits answer 429 with Retry-After, the database
//! lives in the data folder by default, and every start-up failure names the path at fault.

mod service_common;

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use service_common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tenant_over_its_rate_gets_429_until_retry_after_passes() {
    let dir = tempfile::tempdir().unwrap();
    let keys = two_tenant_keys(dir.path());
    let data = dir.path().join("data");
    let s = Server::start(
        &data,
        &[
            "--api-keys",
            keys.to_str().unwrap(),
            "--rate-limit-per-second",
            "1",
            "--rate-limit-burst",
            "3",
        ],
    );
    let c = client();
    let as_key = |key: &str| {
        c.get(s.url("/v1/jobs"))
            .header("authorization", format!("Bearer {key}"))
            .send()
    };
    for i in 0..3 {
        assert_eq!(
            as_key("key-alice").await.unwrap().status(),
            200,
            "request {i} of the burst"
        );
    }
    let r = as_key("key-alice").await.unwrap();
    assert_eq!(r.status(), 429);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let retry: u64 = r.headers()["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((1..=2).contains(&retry), "Retry-After {retry}");
    let p: serde_json::Value = r.json().await.unwrap();
    assert_eq!(
        (p["type"].as_str(), p["status"].as_u64()),
        (Some("/problems/rate-limited"), Some(429))
    );

    // Another tenant has its own bucket, and health and metrics are never limited.
    assert_eq!(as_key("key-bob").await.unwrap().status(), 200);
    for path in ["/healthz", "/metrics", "/healthz", "/metrics", "/healthz"] {
        assert_eq!(c.get(s.url(path)).send().await.unwrap().status(), 200, "{path}");
    }

    tokio::time::sleep(Duration::from_secs(retry)).await;
    assert_eq!(as_key("key-alice").await.unwrap().status(), 200);
    assert_eq!(
        as_key("key-alice").await.unwrap().status(),
        429,
        "one request refilled, not more"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_default_database_lives_in_the_data_folder() {
    let cwd = tempfile::tempdir().unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let data = elsewhere.path().join("data");
    let mut cmd = serve_command(&data);
    cmd.current_dir(cwd.path());
    let s = Server::launch(cmd, &data);
    let r = client().get(s.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(data.join("recmv.db").is_file(), "no database in the data folder");
    assert!(
        !cwd.path().join("var").exists(),
        "the working directory was written to"
    );
}

/// Runs `recmv serve` with `args` (after the data folder) and answers its stderr; it must fail quickly.
fn start_fails(data: &Path, args: &[&str]) -> String {
    let mut child = serve_command(data)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the server started with {args:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(!status.success());
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    err
}

#[test]
fn start_up_errors_name_the_path_at_fault() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-plain-file");
    std::fs::write(&file, b"not a folder").unwrap();
    let data = dir.path().join("data");

    let under_file = file.join("data");
    let err = start_fails(&under_file, &[]);
    assert!(err.contains(&under_file.display().to_string()), "{err}");

    let db = format!("sqlite://{}", dir.path().join("missing/recmv.db").display());
    let err = start_fails(&data, &["--database-url", &db]);
    assert!(err.contains(&db) && err.contains("--database-url"), "{err}");

    let keys = dir.path().join("no-such-keys");
    let err = start_fails(&data, &["--api-keys", keys.to_str().unwrap()]);
    assert!(err.contains(&keys.display().to_string()), "{err}");

    let err = start_fails(&data, &["--workers", "0"]);
    assert!(err.contains("--workers"), "{err}");
}
