//! The service end to end against the real binary: upload, job, events to the end, result.glb parsed;
//! idempotency, pagination, cancel and delete, auth and tenants, CORS, and every bad input refused cleanly.

mod service_common;

use std::time::{Duration, Instant};

use serde_json::json;
use service_common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_job_events_and_result() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--cors-origins", "http://dash.example"]);
    let c = client();

    let files = bundle_files(&capture(3));
    let zip = zip_of(&files);
    let r = c
        .post(s.url("/v1/captures"))
        .header("content-type", "application/zip")
        .body(zip.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    assert!(r.headers().contains_key("x-request-id"));
    let cap: serde_json::Value = r.json().await.unwrap();
    let id = cap["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/v1/captures/{id}"));
    assert_eq!(cap["summary"]["frames"], 3);
    assert_eq!(cap["summary"]["image_size"], json!([64, 48]));
    assert_eq!(cap["format"], "zip");
    assert_eq!(cap["bytes"], zip.len());
    let labels: Vec<&str> = cap["summary"]["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert!(
        labels.contains(&"upper-clothes") && labels.contains(&"pants"),
        "{labels:?}"
    );
    assert!(cap["summary"]["suggested_garments"].is_array());

    // The same bytes give the same capture; the same content as tar.gz is another upload.
    let again = c
        .post(s.url("/v1/captures"))
        .header("content-type", "application/zip")
        .body(zip)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 200);
    assert_eq!(
        again.json::<serde_json::Value>().await.unwrap()["id"],
        id.as_str()
    );
    let tgz = c
        .post(s.url("/v1/captures"))
        .header("content-type", "application/gzip")
        .body(tar_gz_of(&files))
        .send()
        .await
        .unwrap();
    assert_eq!(tgz.status(), 201);
    let tgz: serde_json::Value = tgz.json().await.unwrap();
    assert_eq!(tgz["format"], "tar.gz");
    assert_ne!(tgz["id"], id.as_str());
    let got: serde_json::Value = c
        .get(s.url(&location))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(got["sha256"], cap["sha256"]);

    let r = c
        .post(s.url("/v1/jobs"))
        .json(&json!({ "capture_id": id, "preset": "preview", "threads": 1 }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let job_url = r.headers()["location"].to_str().unwrap().to_string();
    let job: serde_json::Value = r.json().await.unwrap();
    let job_id = job["id"].as_str().unwrap().to_string();
    assert_eq!(job_url, format!("/v1/jobs/{job_id}"));
    assert!(["queued", "running"].contains(&job["status"].as_str().unwrap()));

    let events = follow(
        &c,
        &s.url(&format!("{job_url}/events")),
        None,
        Duration::from_secs(120),
        |_| false,
    )
    .await;
    let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds.first(), Some(&"queued"));
    assert_eq!(kinds.last(), Some(&"terminal"), "{kinds:?}");
    assert_eq!(events.last().unwrap().data["data"]["status"], "succeeded");
    assert!(events.windows(2).all(|w| w[0].id < w[1].id), "ids increase");
    let finished: Vec<&str> = events
        .iter()
        .filter(|e| e.kind == "stage_finished")
        .map(|e| e.data["data"]["stage"].as_str().unwrap())
        .collect();
    assert_eq!(finished, ["templates", "curves2d", "curves", "pose", "report"]);
    let progress: Vec<&SseEvent> = events.iter().filter(|e| e.kind == "progress").collect();
    assert!(!progress.is_empty());
    assert!(progress.iter().all(|e| e.data["data"]["losses"].is_object()));
    let artifacts: Vec<&str> = events
        .iter()
        .filter(|e| e.kind == "artifact")
        .map(|e| e.data["data"]["name"].as_str().unwrap())
        .collect();
    for n in [
        "result.glb",
        "long_pants.glb",
        "canonical/long_sleeve_upper.obj",
        "meshes.zip",
        "report.json",
    ] {
        assert!(artifacts.contains(&n), "{n} not in {artifacts:?}");
    }

    // A reconnect with Last-Event-ID replays exactly what came after it.
    let middle = events[events.len() / 2].id;
    let replay = follow(
        &c,
        &s.url(&format!("{job_url}/events")),
        Some(middle),
        Duration::from_secs(10),
        |_| false,
    )
    .await;
    let expected: Vec<i64> = events.iter().map(|e| e.id).filter(|&i| i > middle).collect();
    assert_eq!(replay.iter().map(|e| e.id).collect::<Vec<_>>(), expected);

    let job: serde_json::Value = c.get(s.url(&job_url)).send().await.unwrap().json().await.unwrap();
    assert_eq!(job["status"], "succeeded");
    assert_eq!(job["progress"], 1.0);
    assert_eq!(job["attempt"], 1);
    assert_eq!(job["queue_position"], serde_json::Value::Null);
    assert_eq!(job["error"], serde_json::Value::Null);
    let stages: Vec<&str> = job["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["stage"].as_str().unwrap())
        .collect();
    assert_eq!(stages, ["templates", "curves2d", "curves", "pose", "report"]);
    assert_eq!(job["links"]["result"], format!("{job_url}/result.glb"));

    let r = c
        .get(s.url(&format!("{job_url}/result.glb")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "model/gltf-binary");
    assert_eq!(r.headers()["accept-ranges"], "bytes");
    let etag = r.headers()["etag"].to_str().unwrap().to_string();
    let glb = r.bytes().await.unwrap();
    let decoded = recmv::export::read_glb(&glb).unwrap();
    assert_eq!(decoded.garments.len(), 2);
    assert!(decoded.garments.iter().all(|g| g.frames.len() == 3));
    let listed = job["artifacts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["name"] == "result.glb")
        .unwrap()
        .clone();
    assert_eq!(listed["bytes"], glb.len());
    assert_eq!(etag, format!("\"{}\"", listed["sha256"].as_str().unwrap()));

    let r = c
        .get(s.url(&format!("{job_url}/result.glb")))
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);
    let r = c
        .get(s.url(&format!("{job_url}/result.glb")))
        .header("range", "bytes=0-3")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 206);
    assert_eq!(
        r.headers()["content-range"],
        format!("bytes 0-3/{}", glb.len()).as_str()
    );
    assert_eq!(&r.bytes().await.unwrap()[..], b"glTF");
    let r = c
        .get(s.url(&format!("{job_url}/result.glb")))
        .header("range", format!("bytes={}-", glb.len() + 10))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 416);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let r = c
        .get(s.url(&format!("{job_url}/artifacts/canonical/long_pants.obj")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "model/obj");
    assert!(r.text().await.unwrap().contains("\nf "));
    let r = c
        .get(s.url(&format!("{job_url}/artifacts/report.json")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["content-type"], "application/json");
    assert_eq!(r.json::<serde_json::Value>().await.unwrap()["frames"], 3);
    let r = c
        .get(s.url(&format!("{job_url}/artifacts/..%2Frecmv.db")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);

    let list: serde_json::Value = c
        .get(s.url("/v1/jobs?status=succeeded"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"][0]["id"], job_id.as_str());
    let list: serde_json::Value = c
        .get(s.url("/v1/jobs?status=queued"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"], json!([]));

    let metrics = c
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        metrics.contains("recmv_jobs{status=\"succeeded\"} 1"),
        "{metrics}"
    );
    assert!(metrics.contains("recmv_queue_depth 0"));
    assert!(metrics.contains("recmv_stage_duration_seconds_count{stage=\"pose\"} 1"));
    assert!(metrics.contains(
        "recmv_http_request_duration_seconds_bucket{method=\"GET\",route=\"/v1/jobs/{job_id}\",status=\"200\""
    ));

    // A dashboard on another origin may poll and follow events.
    let r = c
        .request(reqwest::Method::OPTIONS, s.url("/v1/jobs"))
        .header("origin", "http://dash.example")
        .header("access-control-request-method", "GET")
        .header("access-control-request-headers", "authorization,last-event-id")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["access-control-allow-origin"], "http://dash.example");
    let r = c
        .get(s.url("/v1/jobs"))
        .header("origin", "http://evil.example")
        .send()
        .await
        .unwrap();
    assert!(!r.headers().contains_key("access-control-allow-origin"));
    let spec = c
        .get(s.url("/openapi.yaml"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(spec.starts_with("openapi: 3.1"));
    assert_eq!(c.get(s.url("/readyz")).send().await.unwrap().status(), 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idempotency_pagination_cancel_and_delete() {
    let dir = tempfile::tempdir().unwrap();
    // Stages sleep 3 s, so a job is still running when it is cancelled.
    let s = Server::start(dir.path(), &["--stage-delay-ms", "3000", "--workers", "1"]);
    let c = client();
    let cap = upload(&c, &s, zip_of(&bundle_files(&capture(3)))).await;

    let body = json!({ "capture_id": cap, "preset": "preview", "garments": ["skirt"] });
    let send = |key: &'static str, body: serde_json::Value| {
        let c = c.clone();
        let url = s.url("/v1/jobs");
        async move {
            c.post(url)
                .header("idempotency-key", key)
                .json(&body)
                .send()
                .await
                .unwrap()
        }
    };
    let first = send("key-1", body.clone()).await;
    assert_eq!(first.status(), 202);
    let first: serde_json::Value = first.json().await.unwrap();
    let replay = send("key-1", body.clone()).await;
    assert_eq!(replay.status(), 202);
    assert_eq!(replay.headers()["idempotent-replayed"], "true");
    assert_eq!(
        replay.json::<serde_json::Value>().await.unwrap()["id"],
        first["id"]
    );
    let other = send(
        "key-1",
        json!({ "capture_id": cap, "preset": "high", "garments": ["skirt"] }),
    )
    .await;
    assert_eq!(other.status(), 422);
    let p: serde_json::Value = other.json().await.unwrap();
    assert_eq!(p["type"], "/problems/idempotency-key-reused");

    // Two more jobs queue behind the first: the queue position says so.
    let second = create_job(&c, &s, body.clone()).await;
    let third = create_job(&c, &s, body.clone()).await;
    let t: serde_json::Value = c
        .get(s.url(&format!("/v1/jobs/{}", third["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(t["status"], "queued");
    assert_eq!(t["queue_position"], 2);

    let page1: serde_json::Value = c
        .get(s.url("/v1/jobs?limit=2"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let ids1: Vec<&str> = page1["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(
        ids1,
        [third["id"].as_str().unwrap(), second["id"].as_str().unwrap()]
    );
    let cursor = page1["next_cursor"].as_str().unwrap();
    let page2: serde_json::Value = c
        .get(s.url(&format!("/v1/jobs?limit=2&cursor={cursor}")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let ids2: Vec<&str> = page2["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids2, [first["id"].as_str().unwrap()]);
    assert_eq!(page2["next_cursor"], serde_json::Value::Null);
    let bad = c.get(s.url("/v1/jobs?limit=0")).send().await.unwrap();
    assert_eq!(bad.status(), 400);
    let bad = c.get(s.url("/v1/jobs?status=done")).send().await.unwrap();
    assert_eq!(bad.status(), 400);

    // Cancel a queued job: at once.
    let r = c
        .post(s.url(&format!("/v1/jobs/{}/cancel", third["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(
        r.json::<serde_json::Value>().await.unwrap()["status"],
        "cancelled"
    );

    // Cancel the running one while it sleeps after its first stage: it stops within a second.
    let first_url = format!("/v1/jobs/{}", first["id"].as_str().unwrap());
    let seen = follow(
        &c,
        &s.url(&format!("{first_url}/events")),
        None,
        Duration::from_secs(60),
        |e| e.kind == "stage_finished",
    )
    .await;
    let last = seen.last().unwrap().id;
    let t0 = Instant::now();
    let r = c
        .post(s.url(&format!("{first_url}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let rest = follow(
        &c,
        &s.url(&format!("{first_url}/events")),
        Some(last),
        Duration::from_secs(10),
        |_| false,
    )
    .await;
    let elapsed = t0.elapsed();
    let terminal = rest.last().unwrap();
    assert_eq!(terminal.kind, "terminal");
    assert_eq!(terminal.data["data"]["status"], "cancelled");
    assert!(elapsed < Duration::from_secs(1), "cancel took {elapsed:?}");
    let again = c
        .post(s.url(&format!("{first_url}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 409);
    assert_eq!(
        again.json::<serde_json::Value>().await.unwrap()["type"],
        "/problems/job-finished"
    );

    // Delete removes the job, its events and its files.
    let job_dir = s.data.join("jobs").join(first["id"].as_str().unwrap());
    assert!(job_dir.exists());
    let r = c.delete(s.url(&first_url)).send().await.unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(c.get(s.url(&first_url)).send().await.unwrap().status(), 404);
    assert_eq!(c.delete(s.url(&first_url)).send().await.unwrap().status(), 404);
    assert!(!job_dir.exists());
    // The second job runs next; delete it while it runs.
    let second_url = format!("/v1/jobs/{}", second["id"].as_str().unwrap());
    follow(
        &c,
        &s.url(&format!("{second_url}/events")),
        None,
        Duration::from_secs(60),
        |e| e.kind == "started",
    )
    .await;
    assert_eq!(c.delete(s.url(&second_url)).send().await.unwrap().status(), 204);
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(!s.data.join("jobs").join(second["id"].as_str().unwrap()).exists());
    assert_eq!(count_rows(&s.data, "job").await, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_inputs_get_problems_and_leave_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(
        dir.path(),
        &["--max-upload-bytes", "2000000", "--max-capture-bytes", "8000000"],
    );
    let c = client();
    let good = bundle_files(&capture(3));

    let post = |ct: &'static str, body: Vec<u8>| {
        let c = c.clone();
        let url = s.url("/v1/captures");
        async move {
            let r = c
                .post(url)
                .header("content-type", ct)
                .body(body)
                .send()
                .await
                .unwrap();
            let status = r.status().as_u16();
            assert_eq!(r.headers()["content-type"], "application/problem+json");
            let p: serde_json::Value = r.json().await.unwrap();
            assert_eq!(p["status"], status);
            assert!(!p["detail"].as_str().unwrap().is_empty());
            (status, p)
        }
    };

    let mut corrupt = b"PK\x03\x04".to_vec();
    corrupt.extend(std::iter::repeat_n(7u8, 500));
    let (st, p) = post("application/zip", corrupt).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/capture-unreadable-archive")
    );

    let mut evil = good.clone();
    evil.push(("../evil.txt".into(), b"x".to_vec()));
    let (st, p) = post("application/zip", zip_of(&evil)).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/capture-unsafe-entry")
    );
    assert!(p["entry"].as_str().unwrap().contains(".."));

    let mut bomb = good.clone();
    bomb.push(("frames/zeros.bin".into(), vec![0u8; 32 << 20]));
    let bomb = zip_of(&bomb);
    assert!(bomb.len() < 2_000_000);
    let (st, p) = post("application/zip", bomb).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (413, "/problems/capture-too-large")
    );

    let no_json: Vec<(String, Vec<u8>)> = good
        .iter()
        .filter(|(n, _)| n != "capture.json")
        .cloned()
        .collect();
    let (st, p) = post("application/zip", zip_of(&no_json)).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/capture-invalid")
    );
    assert!(
        p["problems"][0]["file"]
            .as_str()
            .unwrap()
            .contains("capture.json")
    );

    // capture.json lists 3 frames, the archive has 2 images.
    let short: Vec<(String, Vec<u8>)> = good
        .iter()
        .filter(|(n, _)| n != "frames/000002.png")
        .cloned()
        .collect();
    let (st, p) = post("application/zip", zip_of(&short)).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/capture-invalid")
    );
    assert!(p.to_string().contains("frames/000002.png"), "{p}");

    // A pose number that is not a finite 32-bit float (JSON cannot spell NaN; 1e39 overflows f32).
    let nan: Vec<(String, Vec<u8>)> = good
        .iter()
        .map(|(n, b)| {
            if n == "capture.json" {
                let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
                v["frames"][1]["pose"][5] = json!(1e39);
                (n.clone(), serde_json::to_vec(&v).unwrap())
            } else {
                (n.clone(), b.clone())
            }
        })
        .collect();
    let (st, p) = post("application/zip", zip_of(&nan)).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/capture-invalid")
    );
    assert!(p["problems"].to_string().contains("frames[1].pose"), "{p}");
    let literal_nan: Vec<(String, Vec<u8>)> = good
        .iter()
        .map(|(n, b)| {
            if n == "capture.json" {
                let text = String::from_utf8(b.clone())
                    .unwrap()
                    .replacen("\"fps\": 25.0", "\"fps\": NaN", 1);
                (n.clone(), text.into_bytes())
            } else {
                (n.clone(), b.clone())
            }
        })
        .collect();
    let (st, p) = post("application/zip", zip_of(&literal_nan)).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/capture-invalid")
    );

    let (st, p) = post("text/plain", zip_of(&good)).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (415, "/problems/unsupported-media-type")
    );

    let big: Vec<u8> = (0..3_000_000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
        .collect();
    let (st, p) = post("application/zip", big).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (413, "/problems/payload-too-large")
    );
    assert_eq!(p["limit"], 2_000_000);

    // Nothing of the refused uploads remains.
    assert_eq!(count_rows(&s.data, "capture").await, 0);
    // The object store makes folders as objects arrive: no capture object, no captures folder.
    assert!(!s.data.join("captures").exists());
    let scratch = recmv::store::scratch_for(&s.data);
    assert!(std::fs::read_dir(scratch).unwrap().next().is_none());

    let cap = upload(&c, &s, zip_of(&good)).await;
    assert_eq!(std::fs::read_dir(s.data.join("captures")).unwrap().count(), 1);
    let job = |body: serde_json::Value| {
        let c = c.clone();
        let url = s.url("/v1/jobs");
        async move {
            let r = c.post(url).json(&body).send().await.unwrap();
            let status = r.status().as_u16();
            assert_eq!(r.headers()["content-type"], "application/problem+json");
            (status, r.json::<serde_json::Value>().await.unwrap())
        }
    };
    let (st, p) = job(json!({ "capture_id": cap, "garments": ["hat"] })).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/invalid-request")
    );
    assert!(p["detail"].as_str().unwrap().contains("hat"), "{p}");
    let (st, p) = job(json!({ "capture_id": "cap_nope", "preset": "preview" })).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/unknown-capture")
    );
    let (st, p) = job(json!({ "capture_id": cap, "threads": 99 })).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/invalid-request")
    );
    assert!(p["detail"].as_str().unwrap().contains("threads"));
    let (st, p) = job(json!({ "capture_id": cap, "preset": "fastest" })).await;
    assert_eq!(
        (st, p["type"].as_str().unwrap()),
        (422, "/problems/invalid-request")
    );
    let (st, _) = job(json!({ "capture_id": cap, "colour": "red" })).await;
    assert_eq!(st, 422);
    let r = c
        .post(s.url("/v1/jobs"))
        .header("content-type", "application/json")
        .body("{not json")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    assert_eq!(
        r.json::<serde_json::Value>().await.unwrap()["type"],
        "/problems/malformed-json"
    );
    let r = c
        .post(s.url("/v1/jobs"))
        .header("content-type", "text/plain")
        .body("{}")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 415);
    let huge = format!("{{\"capture_id\": \"{}\"}}", "x".repeat(100_000));
    let r = c
        .post(s.url("/v1/jobs"))
        .header("content-type", "application/json")
        .body(huge)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 413);
    assert_eq!(
        r.json::<serde_json::Value>().await.unwrap()["type"],
        "/problems/payload-too-large"
    );
    assert_eq!(count_rows(&s.data, "job").await, 0);

    let r = c.get(s.url("/v1/jobs/nope")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert_eq!(
        r.json::<serde_json::Value>().await.unwrap()["type"],
        "/problems/not-found"
    );
    let r = c.get(s.url("/v2/else")).send().await.unwrap();
    assert_eq!(
        r.json::<serde_json::Value>().await.unwrap()["type"],
        "/problems/route-not-found"
    );
    let r = c.put(s.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(r.status(), 405);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn api_keys_and_tenants() {
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    std::fs::write(&keys, "# key tenant\nkey-alice alice\nkey-bob bob\n").unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir_all(&data).unwrap();
    let s = Server::start(&data, &["--api-keys", keys.to_str().unwrap()]);
    let c = client();

    for auth in [None, Some("Bearer nope"), Some("Basic a2V5LWFsaWNl")] {
        let mut r = c.get(s.url("/v1/jobs"));
        if let Some(a) = auth {
            r = r.header("authorization", a);
        }
        let r = r.send().await.unwrap();
        assert_eq!(r.status(), 401, "{auth:?}");
        assert!(
            r.headers()["www-authenticate"]
                .to_str()
                .unwrap()
                .starts_with("Bearer")
        );
        assert_eq!(
            r.json::<serde_json::Value>().await.unwrap()["type"],
            "/problems/unauthorized"
        );
    }
    assert_eq!(c.get(s.url("/healthz")).send().await.unwrap().status(), 200);

    let alice = |r: reqwest::RequestBuilder| r.header("authorization", "Bearer key-alice");
    let bob = |r: reqwest::RequestBuilder| r.header("authorization", "Bearer key-bob");
    let r = alice(c.post(s.url("/v1/captures")))
        .header("content-type", "application/zip")
        .body(zip_of(&bundle_files(&capture(3))))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let cap: serde_json::Value = r.json().await.unwrap();
    let cap_id = cap["id"].as_str().unwrap();
    let r = bob(c.get(s.url(&format!("/v1/captures/{cap_id}"))))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    let r = bob(c.post(s.url("/v1/jobs")))
        .json(&json!({ "capture_id": cap_id }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let r = alice(c.post(s.url("/v1/jobs")))
        .json(&json!({ "capture_id": cap_id, "preset": "preview" }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let job: serde_json::Value = r.json().await.unwrap();
    let job_url = format!("/v1/jobs/{}", job["id"].as_str().unwrap());
    for path in [
        job_url.clone(),
        format!("{job_url}/events"),
        format!("{job_url}/result.glb"),
    ] {
        assert_eq!(
            bob(c.get(s.url(&path))).send().await.unwrap().status(),
            404,
            "{path}"
        );
    }
    assert_eq!(
        bob(c.post(s.url(&format!("{job_url}/cancel"))))
            .send()
            .await
            .unwrap()
            .status(),
        404
    );
    assert_eq!(bob(c.delete(s.url(&job_url))).send().await.unwrap().status(), 404);
    let list: serde_json::Value = bob(c.get(s.url("/v1/jobs")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"], json!([]));
    let list: serde_json::Value = alice(c.get(s.url("/v1/jobs")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"][0]["id"], job["id"]);
    assert_eq!(alice(c.get(s.url(&job_url))).send().await.unwrap().status(), 200);

    // Without keys, anything but loopback is refused.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_recmv"))
        .args(["serve", "--bind", "0.0.0.0:0", "--data-dir"])
        .arg(dir.path().join("other"))
        .arg("--database-url")
        .arg(format!("sqlite://{}", dir.path().join("other.db").display()))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("refusing to listen on 0.0.0.0:0 without API keys")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn thread_budget_holds_a_job_back_until_threads_free_up() {
    let dir = tempfile::tempdir().unwrap();
    // Two workers but a budget of two threads: a 2-thread job leaves no room for a 1-thread one.
    let s = Server::start(dir.path(), &["--workers", "2", "--stage-delay-ms", "1500"]);
    let c = client();
    let cap = upload(&c, &s, zip_of(&bundle_files(&capture(3)))).await;
    let big = create_job(
        &c,
        &s,
        json!({ "capture_id": cap, "preset": "preview", "threads": 2 }),
    )
    .await;
    let big_url = format!("/v1/jobs/{}", big["id"].as_str().unwrap());
    follow(
        &c,
        &s.url(&format!("{big_url}/events")),
        None,
        Duration::from_secs(60),
        |e| e.kind == "started",
    )
    .await;
    let small = create_job(
        &c,
        &s,
        json!({ "capture_id": cap, "preset": "preview", "threads": 1 }),
    )
    .await;
    let small_url = format!("/v1/jobs/{}", small["id"].as_str().unwrap());
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let get = |url: String| {
        let c = c.clone();
        let u = s.url(&url);
        async move {
            c.get(u)
                .send()
                .await
                .unwrap()
                .json::<serde_json::Value>()
                .await
                .unwrap()
        }
    };
    let (b, sm) = (get(big_url.clone()).await, get(small_url.clone()).await);
    assert_eq!(b["status"], "running");
    assert_eq!(sm["status"], "queued", "{sm}");
    assert_eq!(sm["queue_position"], 1);
    let metrics = c
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(metrics.contains("recmv_free_threads 0"), "{metrics}");
    let events = follow(
        &c,
        &s.url(&format!("{small_url}/events")),
        None,
        Duration::from_secs(120),
        |_| false,
    )
    .await;
    assert_eq!(events.last().unwrap().data["data"]["status"], "succeeded");
    // The small job started only after the big one had finished.
    let big_done = get(big_url).await;
    let small_done = get(small_url).await;
    assert!(big_done["finished_at"].as_str().unwrap() <= small_done["started_at"].as_str().unwrap());
}
