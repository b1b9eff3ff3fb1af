//! Webhooks against a real receiver on loopback: a Python server that checks every delivery with the
//! Standard Webhooks reference library (`standardwebhooks` from PyPI, in a venv scripts/webhooks/venv.sh
//! makes), never with our own code. Signed events, retries with growing gaps, a kill -9 between the event
//! and its delivery, and the URLs the server refuses.

mod service_common;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::OnceLock;
use std::sync::mpsc::{Receiver as Channel, RecvTimeoutError};
use std::time::Duration;

use serde_json::{Value, json};
use service_common::*;

/// The spec's example secret, given to alice in the key file.
const ALICE_SECRET: &str = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw";

/// The venv's python, made once per test run.
fn python() -> &'static PathBuf {
    static PYTHON: OnceLock<PathBuf> = OnceLock::new();
    PYTHON.get_or_init(|| {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/webhooks/venv.sh");
        let out = Command::new("bash").arg(script).output().expect("run venv.sh");
        assert!(
            out.status.success(),
            "venv.sh: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        PathBuf::from(text.lines().last().expect("venv.sh prints the python").trim())
    })
}

/// The Python receiver, one JSON record per request it got.
struct Receiver {
    child: Child,
    /// Held open: the receiver stops when its standard input closes.
    _stdin: ChildStdin,
    url: String,
    records: Channel<Value>,
}

impl Receiver {
    fn start(secret: &str, args: &[&str]) -> Receiver {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/webhooks/receiver.py");
        let mut child = Command::new(python())
            .arg(script)
            .arg(secret)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start the receiver");
        let stdin = child.stdin.take().unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let first = lines.next().expect("the receiver printed nothing").unwrap();
        let port = first
            .strip_prefix("listening ")
            .expect("listening PORT")
            .to_string();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in lines.map_while(Result::ok) {
                let _ = tx.send(serde_json::from_str::<Value>(&line).unwrap());
            }
        });
        Receiver {
            child,
            _stdin: stdin,
            url: format!("http://127.0.0.1:{port}/hook"),
            records: rx,
        }
    }

    fn next(&self, within: Duration) -> Value {
        self.records
            .recv_timeout(within)
            .expect("no delivery arrived in time")
    }

    /// Records until one carries the `terminal` event.
    fn until_terminal(&self, within: Duration) -> Vec<Value> {
        let deadline = std::time::Instant::now() + within;
        let mut out = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let r = self.next(left);
            let done = r["payload"]["kind"] == "terminal";
            out.push(r);
            if done {
                return out;
            }
        }
    }

    fn quiet_for(&self, d: Duration) -> bool {
        matches!(self.records.recv_timeout(d), Err(RecvTimeoutError::Timeout))
    }
}

impl Drop for Receiver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Each request verified by the library, which also refused the tampered body and the stale timestamp,
/// and whose own signature of the request is the one we sent.
fn assert_verified(r: &Value) {
    assert_eq!(r["verified"], true, "{r}");
    assert_eq!(r["tampered"], "rejected: No matching signature found", "{r}");
    assert_eq!(r["stale"], "rejected: Message timestamp too old", "{r}");
    assert_eq!(r["signature"], r["library_signature"], "{r}");
    assert_eq!(r["content_type"], "application/json");
    let id = r["id"].as_str().unwrap();
    assert!(id.starts_with("msg_") && id.len() == 36, "{id}");
}

fn authed(key: &str) -> reqwest::Client {
    let mut h = reqwest::header::HeaderMap::new();
    h.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {key}").parse().unwrap(),
    );
    client_with(h)
}

/// A server with one worker whose webhooks may go to http receivers on loopback, with `extra` flags.
fn hooked_server(dir: &std::path::Path, extra: &[&str]) -> Server {
    let mut flags = vec![
        "--workers",
        "1",
        "--webhook-allow",
        "127.0.0.0/8",
        "--webhook-allow-http",
    ];
    flags.extend(extra);
    Server::start(dir, &flags)
}

async fn get_json(c: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = c.get(url).send().await.unwrap();
    (r.status().as_u16(), r.json().await.unwrap())
}

async fn deliveries(c: &reqwest::Client, s: &Server, job: &str) -> Vec<Value> {
    let (status, v) = get_json(c, &s.url(&format!("/v1/jobs/{job}/deliveries"))).await;
    assert_eq!(status, 200, "{v}");
    v["deliveries"].as_array().unwrap().clone()
}

async fn cancel(c: &reqwest::Client, s: &Server, job: &str) {
    let r = c
        .post(s.url(&format!("/v1/jobs/{job}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
}

/// A job on a fresh capture, answering its id.
async fn job_with_hook(c: &reqwest::Client, s: &Server, hook: Value) -> String {
    let cap = upload(c, s, zip_of(&bundle_files(&capture(3)))).await;
    let mut body = json!({ "capture_id": cap, "preset": "preview", "threads": 1 });
    for (k, v) in hook.as_object().unwrap() {
        body[k] = v.clone();
    }
    create_job(c, s, body).await["id"].as_str().unwrap().to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_jobs_events_arrive_signed_and_the_reference_library_verifies_them() {
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    std::fs::write(&keys, format!("key-alice alice {ALICE_SECRET}\nkey-bob bob\n")).unwrap();
    let s = hooked_server(dir.path(), &["--api-keys", keys.to_str().unwrap()]);
    assert_eq!(s.new_webhook_secrets.len(), 1, "only bob's secret is made");
    assert_eq!(s.new_webhook_secrets[0].0, "bob");
    let alice = authed("key-alice");
    let rx = Receiver::start(ALICE_SECRET, &[]);
    let events = ["terminal", "artifact", "started"];
    let id = job_with_hook(&alice, &s, json!({ "webhook": rx.url, "webhook_events": events })).await;

    let (_, job) = get_json(&alice, &s.url(&format!("/v1/jobs/{id}"))).await;
    assert_eq!(job["webhook"], rx.url.as_str());
    assert_eq!(job["webhook_events"], json!(["started", "artifact", "terminal"]));
    let got = rx.until_terminal(Duration::from_secs(240));
    got.iter().for_each(assert_verified);
    let kinds: Vec<&str> = got
        .iter()
        .map(|r| r["payload"]["kind"].as_str().unwrap())
        .collect();
    let (_, done) = get_json(&alice, &s.url(&format!("/v1/jobs/{id}"))).await;
    assert_eq!(done["status"], "succeeded");
    let artifacts = done["artifacts"].as_array().unwrap().len();
    assert!(artifacts >= 3);
    let mut expected = vec!["started"];
    expected.extend(std::iter::repeat_n("artifact", artifacts));
    expected.push("terminal");
    assert_eq!(kinds, expected);

    // The payload is the event as SSE carries it, plus the job.
    let sse = follow(
        &alice,
        &s.url(&format!("/v1/jobs/{id}/events")),
        None,
        Duration::from_secs(30),
        |_| false,
    )
    .await;
    for r in &got {
        let mut p = r["payload"].clone();
        let job = p.as_object_mut().unwrap().remove("job").unwrap();
        let e = sse.iter().find(|e| e.id == p["id"].as_i64().unwrap()).unwrap();
        assert_eq!(p, e.data);
        assert_eq!(
            (job["id"].as_str(), job["webhook"].as_str()),
            (Some(id.as_str()), Some(rx.url.as_str()))
        );
    }
    let terminal = &got.last().unwrap()["payload"];
    assert_eq!(terminal["data"]["status"], "succeeded");
    assert_eq!(terminal["job"]["status"], "succeeded");

    // Each delivery was sent once, in event order, answered 200, under its own id.
    let listed = deliveries(&alice, &s, &id).await;
    assert_eq!(listed.len(), got.len());
    for (d, r) in listed.iter().zip(&got) {
        assert_eq!(d["id"], r["id"]);
        assert_eq!(d["event_id"], r["payload"]["id"]);
        assert_eq!(
            (d["status"].as_str(), d["next_attempt_at"].is_null()),
            (Some("delivered"), true)
        );
        let attempts = d["attempts"].as_array().unwrap();
        assert_eq!(attempts.len(), 1);
        assert_eq!(
            (
                attempts[0]["status_code"].as_i64(),
                attempts[0]["error"].is_null()
            ),
            (Some(200), true)
        );
    }
    let (status, _) = get_json(&authed("key-bob"), &s.url(&format!("/v1/jobs/{id}/deliveries"))).await;
    assert_eq!(status, 404, "another tenant's job");

    // By default only the terminal event is delivered: a cancelled job sends exactly that.
    let quiet = Receiver::start(ALICE_SECRET, &[]);
    let id2 = job_with_hook(&alice, &s, json!({ "webhook": quiet.url })).await;
    cancel(&alice, &s, &id2).await;
    let got = quiet.until_terminal(Duration::from_secs(60));
    assert_eq!(got.len(), 1);
    assert_verified(&got[0]);
    assert_eq!(got[0]["payload"]["data"]["status"], "cancelled");
    let listed = deliveries(&alice, &s, &id2).await;
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0]["kind"], "terminal");
}

fn gap(a: &Value, b: &Value) -> f64 {
    b["t"].as_f64().unwrap() - a["t"].as_f64().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_receiver_failing_twice_gets_three_attempts_with_growing_gaps() {
    let dir = tempfile::tempdir().unwrap();
    let s = hooked_server(
        dir.path(),
        &["--webhook-backoff-ms", "1000", "--webhook-max-attempts", "5"],
    );
    let (tenant, secret) = s.new_webhook_secrets[0].clone();
    assert_eq!(tenant, "default");
    let c = client();
    let rx = Receiver::start(&secret, &["--fail", "2"]);
    let id = job_with_hook(&c, &s, json!({ "webhook": rx.url })).await;
    cancel(&c, &s, &id).await;
    let got: Vec<Value> = (0..3).map(|_| rx.next(Duration::from_secs(60))).collect();
    got.iter().for_each(assert_verified);
    assert!(
        got.iter().all(|r| r["id"] == got[0]["id"]),
        "one webhook-id for every attempt"
    );
    // Backoff 1 s doubling, each jittered to 75-100 %: gaps near 0.75-1 s, then 1.5-2 s.
    let (g1, g2) = (gap(&got[0], &got[1]), gap(&got[1], &got[2]));
    assert!(g1 >= 0.7, "first gap {g1:.3} s");
    assert!(g2 >= 1.4, "second gap {g2:.3} s");
    assert!(g2 > g1, "gaps {g1:.3} s then {g2:.3} s");
    assert!(
        rx.quiet_for(Duration::from_secs(3)),
        "delivered: no fourth attempt"
    );
    let listed = deliveries(&c, &s, &id).await;
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0]["status"], "delivered");
    let attempts = listed[0]["attempts"].as_array().unwrap();
    let codes: Vec<i64> = attempts
        .iter()
        .map(|a| a["status_code"].as_i64().unwrap())
        .collect();
    assert_eq!(codes, [500, 500, 200]);
    assert_eq!(attempts[0]["error"], "the receiver answered 500");
    let started: Vec<&str> = attempts
        .iter()
        .map(|a| a["started_at"].as_str().unwrap())
        .collect();
    assert!(started.windows(2).all(|w| w[0] < w[1]), "{started:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_receivers_retry_after_is_honoured_over_a_shorter_backoff() {
    let dir = tempfile::tempdir().unwrap();
    let s = hooked_server(dir.path(), &["--webhook-backoff-ms", "100"]);
    let secret = s.new_webhook_secrets[0].1.clone();
    let c = client();
    let rx = Receiver::start(&secret, &["--fail", "1", "--retry-after", "2"]);
    let id = job_with_hook(&c, &s, json!({ "webhook": rx.url })).await;
    cancel(&c, &s, &id).await;
    let (first, second) = (rx.next(Duration::from_secs(60)), rx.next(Duration::from_secs(60)));
    assert_eq!(first["id"], second["id"]);
    // Our own backoff would be 75-100 ms; the receiver asked for 2 s.
    let g = gap(&first, &second);
    assert!(g >= 1.9, "retried after {g:.3} s");
    assert_eq!(
        wait_for_status(&c, &s, &id, "delivered").await["attempts"][1]["status_code"],
        200
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_delivery_that_never_succeeds_is_given_up_after_the_configured_attempts() {
    let dir = tempfile::tempdir().unwrap();
    let s = hooked_server(
        dir.path(),
        &["--webhook-backoff-ms", "100", "--webhook-max-attempts", "3"],
    );
    let c = client();
    // A port nobody listens on: every attempt is refused by the network.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let id = job_with_hook(&c, &s, json!({ "webhook": format!("http://127.0.0.1:{port}/x") })).await;
    cancel(&c, &s, &id).await;
    let failed = wait_for_status(&c, &s, &id, "failed").await;
    let attempts = failed["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 3);
    assert!(
        attempts
            .iter()
            .all(|a| a["status_code"].is_null() && a["error"].is_string())
    );
}

/// The job's only delivery once its status is `status`.
async fn wait_for_status(c: &reqwest::Client, s: &Server, job: &str, status: &str) -> Value {
    for _ in 0..300 {
        let listed = deliveries(c, s, job).await;
        if let Some(d) = listed.first().filter(|d| d["status"] == status) {
            assert_eq!(listed.len(), 1);
            return d.clone();
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the delivery never became {status}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_between_the_event_and_its_delivery_delivers_after_restart_under_one_id() {
    let dir = tempfile::tempdir().unwrap();
    let flags = ["--webhook-timeout-ms", "5000"];
    let mut first = hooked_server(dir.path(), &flags);
    let secret = first.new_webhook_secrets[0].1.clone();
    let c = client();
    // The first request gets no answer: the server is killed while it waits.
    let rx = Receiver::start(&secret, &["--hold-first", "60"]);
    let id = job_with_hook(&c, &first, json!({ "webhook": rx.url })).await;
    cancel(&c, &first, &id).await;
    let before = rx.next(Duration::from_secs(60));
    assert_verified(&before);
    first.kill9();

    let second = hooked_server(dir.path(), &flags);
    assert!(
        second.new_webhook_secrets.is_empty(),
        "the secret was shown once, and is kept"
    );
    let after = rx.next(Duration::from_secs(60));
    assert_verified(&after);
    assert_eq!(after["id"], before["id"], "one webhook-id for the event");
    assert_eq!(after["payload"], before["payload"], "the same body");
    assert_eq!(after["payload"]["kind"], "terminal");
    assert!(rx.quiet_for(Duration::from_secs(2)));
    let d = wait_for_status(&c, &second, &id, "delivered").await;
    assert_eq!(d["id"], before["id"]);
    let attempts = d["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 2);
    assert!(attempts[0]["finished_at"].is_null() && attempts[0]["status_code"].is_null());
    assert_eq!(
        attempts[0]["error"],
        "interrupted: the server stopped during the attempt"
    );
    assert_eq!(attempts[1]["status_code"], 200);
    assert_eq!(count_rows(&second.data, "webhook_delivery").await, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn webhook_urls_to_private_addresses_and_bad_fields_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--workers", "1"]);
    let c = client();
    let cap = upload(&c, &s, zip_of(&bundle_files(&capture(3)))).await;
    let refused = [
        (
            json!({ "webhook": "http://hooks.example.com/h" }),
            "webhook: the scheme must be https",
        ),
        (
            json!({ "webhook": "https://127.0.0.1:9/h" }),
            "webhook: 127.0.0.1 is 127.0.0.1, a loopback address",
        ),
        (json!({ "webhook": "https://10.1.2.3/h" }), "a private address"),
        (
            json!({ "webhook": "https://169.254.169.254/latest" }),
            "a link-local address",
        ),
        (json!({ "webhook": "https://[::1]/h" }), "a loopback address"),
        (
            json!({ "webhook": "https://[::ffff:192.168.1.1]/h" }),
            "a private address",
        ),
        (json!({ "webhook": "not a url" }), "webhook: not an absolute URL"),
        (
            json!({ "webhook_events": ["terminal"] }),
            "webhook_events: there is no `webhook`",
        ),
        (
            json!({ "webhook": "https://hooks.example.com/h", "webhook_events": ["terminal", "queued"] }),
            "webhook_events[1]: \"queued\" is not a webhook event",
        ),
        (
            json!({ "webhook": "https://hooks.example.com/h", "webhook_events": [] }),
            "webhook_events: name at least one",
        ),
    ];
    for (hook, detail) in refused {
        let mut body = json!({ "capture_id": cap, "preset": "preview" });
        for (k, v) in hook.as_object().unwrap() {
            body[k] = v.clone();
        }
        let r = c.post(s.url("/v1/jobs")).json(&body).send().await.unwrap();
        assert_eq!(r.status(), 422, "{hook}");
        assert_eq!(r.headers()["content-type"], "application/problem+json");
        let p: Value = r.json().await.unwrap();
        assert_eq!(p["type"], "/problems/invalid-request");
        assert!(p["detail"].as_str().unwrap().contains(detail), "{hook}: {p}");
    }
    // A name is resolved for each attempt: localhost's loopback address is refused then, and the
    // delivery fails without a retry.
    let id = job_with_hook(&c, &s, json!({ "webhook": "https://localhost:9/h" })).await;
    cancel(&c, &s, &id).await;
    let d = wait_for_status(&c, &s, &id, "failed").await;
    let attempts = d["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 1);
    assert!(attempts[0]["status_code"].is_null());
    let error = attempts[0]["error"].as_str().unwrap();
    assert!(
        error.contains("localhost is") && error.contains("a loopback address"),
        "{error}"
    );
}
