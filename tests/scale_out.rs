//! The service past one machine, on one machine: PostgreSQL, an S3 server (moto), one API process and two
//! worker processes (`--role worker`, one thread each). Twenty jobs; a worker killed with SIGKILL mid-job,
//! or the API process killed and restarted: every job succeeds once and every follower sees it end.

mod service_common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use futures_util::{StreamExt, TryStreamExt};
use object_store::ObjectStore;
use recmv::store::testing::{S3Server, TestDatabase};
use serde_json::json;
use service_common::*;
use sqlx::Row;

const JOBS: usize = 20;
/// The object store prefix of a run inside the test bucket.
const PREFIX: &str = "run";

/// The two runs share the machine's two cores: one at a time.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Fields drop in this order: the processes stop before their database and bucket go.
struct Cluster {
    api: Server,
    workers: Vec<Server>,
    s3: S3Server,
    db: TestDatabase,
    dir: tempfile::TempDir,
}

impl Cluster {
    async fn start() -> Cluster {
        let db = TestDatabase::postgres().await.expect("the test PostgreSQL");
        let s3 = S3Server::start().expect("the S3 server");
        let dir = tempfile::tempdir().unwrap();
        let mut c = Cluster {
            api: Server::launch(
                process(&db, &s3, &dir.path().join("api"), "api", 0),
                &dir.path().join("api"),
            ),
            workers: Vec::new(),
            db,
            s3,
            dir,
        };
        for w in ["w1", "w2"] {
            let data = c.dir.path().join(w);
            let cmd = process(&c.db, &c.s3, &data, "worker", 0);
            c.workers.push(Server::launch(cmd, &data));
        }
        c
    }

    /// Kills the API process and starts another on the same port, as a restarted host comes back.
    fn restart_api(&mut self) {
        let port: u16 = self.api.base.rsplit(':').next().unwrap().parse().unwrap();
        self.api.kill9();
        let data = self.dir.path().join("api");
        self.api = Server::launch(process(&self.db, &self.s3, &data, "api", port), &data);
    }

    async fn pool(&self) -> sqlx::PgPool {
        sqlx::PgPool::connect(&self.db.url).await.unwrap()
    }

    /// The bucket, for listing what is stored.
    fn bucket(&self) -> object_store::aws::AmazonS3 {
        let mut b = object_store::aws::AmazonS3Builder::new().with_bucket_name(&self.s3.bucket);
        for (k, v) in self.s3.env() {
            b = b.with_config(k.to_ascii_lowercase().parse().unwrap(), v);
        }
        b.build().unwrap()
    }
}

/// `recmv serve` in `role` on the shared database and bucket, with a lease short enough for a test.
fn process(db: &TestDatabase, s3: &S3Server, data: &Path, role: &str, port: u16) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_recmv"));
    cmd.args(["serve", "--role", role, "--bind", &format!("127.0.0.1:{port}")])
        .arg("--data-dir")
        .arg(data)
        .args(["--database-url", &db.url, "--object-store", &s3.url(PREFIX)])
        .args(["--workers", "1", "--total-threads", "1"])
        .args(["--heartbeat-ms", "300", "--lease-timeout-ms", "2500"])
        // A pause after each stage, so a kill lands inside a job rather than between two.
        .args(["--stage-delay-ms", "300"])
        .envs(s3.env())
        .env("RUST_LOG", "warn");
    cmd
}

/// What a follower saw of a job: its events, and when (ms since the epoch) the terminal one arrived.
type Seen = (Vec<SseEvent>, i64);

/// Follows a job's events like a browser's EventSource: on any break it reconnects after a moment with
/// Last-Event-ID, until the terminal event.
async fn follow_to_the_end(c: reqwest::Client, base: String, id: String) -> Seen {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(600);
    let mut events: Vec<SseEvent> = Vec::new();
    loop {
        assert!(
            tokio::time::Instant::now() < deadline,
            "job {id} did not end in time"
        );
        let mut req = c.get(format!("{base}/v1/jobs/{id}/events"));
        if let Some(last) = events.last() {
            req = req.header("last-event-id", last.id.to_string());
        }
        let Ok(resp) = req.send().await else {
            tokio::time::sleep(Duration::from_millis(200)).await;
            continue;
        };
        if !resp.status().is_success() {
            tokio::time::sleep(Duration::from_millis(200)).await;
            continue;
        }
        let mut stream = resp.bytes_stream();
        let mut buf = String::new();
        while let Some(Ok(chunk)) = stream.next().await {
            buf.push_str(&String::from_utf8_lossy(&chunk));
            while let Some(end) = buf.find("\n\n") {
                let block: String = buf.drain(..end + 2).collect();
                if let Some(e) = parse_block(&block) {
                    let terminal = e.kind == "terminal";
                    events.push(e);
                    if terminal {
                        return (events, recmv::store::now_ms());
                    }
                }
            }
        }
    }
}

fn parse_block(block: &str) -> Option<SseEvent> {
    let (mut id, mut kind, mut data) = (None, None, String::new());
    for line in block.lines() {
        if let Some(v) = line.strip_prefix("id:") {
            id = v.trim().parse::<i64>().ok();
        } else if let Some(v) = line.strip_prefix("event:") {
            kind = Some(v.trim().to_string());
        } else if let Some(v) = line.strip_prefix("data:") {
            data.push_str(v.trim_start());
        }
    }
    Some(SseEvent {
        id: id?,
        kind: kind?,
        data: serde_json::from_str(&data).ok()?,
    })
}

/// Uploads a capture to the API, submits the jobs and follows each from the start.
async fn submit(cluster: &Cluster) -> Vec<(String, tokio::task::JoinHandle<Seen>)> {
    let c = client();
    let cap = upload(&c, &cluster.api, zip_of(&bundle_files(&capture(3)))).await;
    let mut jobs = Vec::new();
    for _ in 0..JOBS {
        let job = create_job(
            &c,
            &cluster.api,
            json!({ "capture_id": cap, "preset": "preview", "threads": 1 }),
        )
        .await;
        let id = job["id"].as_str().unwrap().to_string();
        let follower = tokio::spawn(follow_to_the_end(c.clone(), cluster.api.base.clone(), id.clone()));
        jobs.push((id, follower));
    }
    jobs
}

/// Every job succeeded exactly once, its follower saw every persisted event of it once and in order, the
/// objects under the job are its published attempt's alone, and its result downloads (whole and a range).
/// Answers how long after its terminal event was written each follower received it (ms), by job.
async fn check_all(cluster: &Cluster, jobs: Vec<(String, tokio::task::JoinHandle<Seen>)>) -> Vec<i64> {
    let pool = cluster.pool().await;
    let c = client();
    let bucket = cluster.bucket();
    let mut delays = Vec::new();
    for (id, follower) in jobs {
        let (seen, received_at) = follower.await.unwrap();
        let terminal = seen.last().unwrap();
        let written_at: i64 = sqlx::query("SELECT created_at FROM job_event WHERE event_id = $1")
            .bind(terminal.id)
            .fetch_one(&pool)
            .await
            .unwrap()
            .get("created_at");
        delays.push(received_at - written_at);
        assert_eq!(terminal.data["data"]["status"], "succeeded", "job {id}");
        let stored: Vec<(i64, String)> =
            sqlx::query("SELECT event_id, kind FROM job_event WHERE job_id = $1 ORDER BY event_id")
                .bind(&id)
                .fetch_all(&pool)
                .await
                .unwrap()
                .iter()
                .map(|r| (r.get("event_id"), r.get("kind")))
                .collect();
        let got: Vec<(i64, String)> = seen.iter().map(|e| (e.id, e.kind.clone())).collect();
        assert_eq!(got, stored, "job {id}: the follower's events against the table");
        assert_eq!(
            stored.iter().filter(|(_, k)| k == "terminal").count(),
            1,
            "job {id}"
        );

        let job = get_json(&c, &cluster.api.url(&format!("/v1/jobs/{id}"))).await;
        assert_eq!(job["status"], "succeeded");
        let attempt = job["attempt"].as_i64().unwrap();
        // The worker prunes the job's other objects (older attempts, checkpoints) just after the terminal
        // event commits, so the follower may be told before the pruning is done: give it a moment.
        let prefix = object_store::path::Path::from(format!("{PREFIX}/jobs/{id}"));
        let published = format!("{PREFIX}/jobs/{id}/attempt-{attempt}/");
        let deadline = tokio::time::Instant::now() + Duration::from_secs(15);
        loop {
            let keys: Vec<String> = bucket
                .list(Some(&prefix))
                .map_ok(|m| m.location.to_string())
                .try_collect()
                .await
                .unwrap();
            assert!(
                keys.iter().any(|k| k.ends_with("/result.glb")),
                "job {id}: {keys:?}"
            );
            if keys.iter().all(|k| k.starts_with(&published)) {
                break;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "job {id}: objects of another attempt are left: {keys:?}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }

        let url = cluster.api.url(&format!("/v1/jobs/{id}/result.glb"));
        let whole = c.get(&url).send().await.unwrap();
        assert_eq!(whole.status(), 200);
        let etag = whole.headers()["etag"].to_str().unwrap().to_string();
        let glb = whole.bytes().await.unwrap();
        assert_eq!(recmv::export::read_glb(&glb).unwrap().garments.len(), 2);
        let part = c.get(&url).header("range", "bytes=4-11").send().await.unwrap();
        assert_eq!(part.status(), 206);
        assert_eq!(part.bytes().await.unwrap(), glb[4..12]);
        let again = c.get(&url).header("if-none-match", &etag).send().await.unwrap();
        assert_eq!(again.status(), 304);
    }
    assert_eq!(
        count(&pool, "SELECT COUNT(*) AS n FROM job WHERE status <> 'succeeded'").await,
        0
    );
    delays
}

/// The `n` that `sql` counts.
async fn count(pool: &sqlx::PgPool, sql: &'static str) -> i64 {
    sqlx::query(sql).fetch_one(pool).await.unwrap().get("n")
}

/// Lease owners of the attempts that ran, by job: `(attempt, owner pid)`.
async fn runs(pool: &sqlx::PgPool) -> BTreeMap<String, Vec<(i64, u32)>> {
    let rows =
        sqlx::query("SELECT job_id, attempt, data FROM job_event WHERE kind = 'started' ORDER BY event_id")
            .fetch_all(pool)
            .await
            .unwrap();
    let mut out: BTreeMap<String, Vec<(i64, u32)>> = BTreeMap::new();
    for r in rows {
        let data: serde_json::Value = serde_json::from_str(&r.get::<String, _>("data")).unwrap();
        let pid = data["worker"]
            .as_str()
            .and_then(|o| o.split('-').next())
            .and_then(|p| p.parse().ok());
        out.entry(r.get("job_id"))
            .or_default()
            .push((r.get("attempt"), pid.unwrap_or(0)));
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_killed_mid_job_loses_nothing() {
    let _one = ONE_AT_A_TIME.lock().await;
    let mut cluster = Cluster::start().await;
    let jobs = submit(&cluster).await;
    let pool = cluster.pool().await;
    let victim = cluster.workers[0].pid();
    // Mid-job: the first worker's attempt has finished a stage and is not done.
    let killed_job: String = loop {
        let row = sqlx::query(
            "SELECT job_id FROM job WHERE status = 'running' AND lease_owner LIKE $1 AND stage_seconds <> '{}'",
        )
        .bind(format!("{victim}-%"))
        .fetch_optional(&pool)
        .await
        .unwrap();
        if let Some(row) = row {
            break row.get("job_id");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    cluster.workers[0].kill9();
    let delays = check_all(&cluster, jobs).await;
    // Live, not found by the followers' 5 s fallback poll of the table: the worker host's NOTIFY reached
    // the API host's streams at once (polling alone would average 2.5 s).
    assert!(
        delays.iter().all(|&d| d < 1500),
        "terminal events reached their streams after {delays:?} ms"
    );

    let runs = runs(&pool).await;
    let survivor = cluster.workers[1].pid();
    assert_eq!(
        runs[&killed_job],
        [(1, victim), (2, survivor)],
        "the killed attempt ran again elsewhere"
    );
    let retry = sqlx::query("SELECT data FROM job_event WHERE job_id = $1 AND kind = 'retry'")
        .bind(&killed_job)
        .fetch_one(&pool)
        .await
        .unwrap();
    let retry: serde_json::Value = serde_json::from_str(&retry.get::<String, _>("data")).unwrap();
    assert_eq!(retry["error"]["code"], "worker-lost");
    // Both workers ran jobs, and every other job ran once.
    let owners: BTreeSet<u32> = runs.values().flatten().map(|r| r.1).collect();
    assert_eq!(owners, BTreeSet::from([victim, survivor]));
    assert_eq!(runs.values().map(Vec::len).sum::<usize>(), JOBS + 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_api_restarted_mid_way_loses_no_event() {
    let _one = ONE_AT_A_TIME.lock().await;
    let mut cluster = Cluster::start().await;
    let jobs = submit(&cluster).await;
    let pool = cluster.pool().await;
    // Mid-way: some jobs have ended, others not begun.
    loop {
        if count(&pool, "SELECT COUNT(*) AS n FROM job WHERE status = 'succeeded'").await >= 4 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    cluster.restart_api();
    check_all(&cluster, jobs).await;
    let runs = runs(&pool).await;
    assert!(runs.values().all(|r| r.len() == 1), "no job ran twice: {runs:?}");
}
