//! kill -9 of the real server while a job runs, then a restart: the reaper takes the job back when its
//! heartbeat stops, the next attempt resumes after the last checkpointed stage, and the job ends once.

mod service_common;

use std::time::Duration;

use serde_json::json;
use service_common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_mid_job_then_restart_finishes_once() {
    let dir = tempfile::tempdir().unwrap();
    // Each stage is followed by a 2 s pause (the documented testing delay), so the kill lands between
    // the checkpointed templates stage and the pose stage; the lease lapses 1.5 s after the last beat.
    let flags = [
        "--workers",
        "1",
        "--stage-delay-ms",
        "2000",
        "--heartbeat-ms",
        "200",
        "--lease-timeout-ms",
        "1500",
    ];
    let mut first = Server::start(dir.path(), &flags);
    let c = client();
    let cap = upload(&c, &first, zip_of(&bundle_files(&capture(3)))).await;
    let job = create_job(
        &c,
        &first,
        json!({ "capture_id": cap, "preset": "preview", "threads": 1 }),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    let events_url = |s: &Server| s.url(&format!("/v1/jobs/{id}/events"));
    let before = follow(&c, &events_url(&first), None, Duration::from_secs(60), |e| {
        e.kind == "stage_finished" && e.data["data"]["stage"] == "templates"
    })
    .await;
    assert!(
        before
            .iter()
            .any(|e| e.kind == "progress" && e.data["data"]["stage"] == "templates")
    );
    assert!(
        dir.path()
            .join(format!("jobs/{id}/checkpoints/templates.ckpt"))
            .exists()
    );
    first.kill9();

    let second = Server::start(
        dir.path(),
        &[
            "--workers",
            "1",
            "--heartbeat-ms",
            "200",
            "--lease-timeout-ms",
            "1500",
        ],
    );
    let all = follow(&c, &events_url(&second), None, Duration::from_secs(120), |_| {
        false
    })
    .await;
    // Nothing from before the kill was lost: the first events are exactly the ones seen then.
    let ids: Vec<i64> = all.iter().map(|e| e.id).collect();
    assert_eq!(
        &ids[..before.len()],
        &before.iter().map(|e| e.id).collect::<Vec<_>>()[..]
    );
    let terminals: Vec<&SseEvent> = all.iter().filter(|e| e.kind == "terminal").collect();
    assert_eq!(terminals.len(), 1);
    assert_eq!(terminals[0].data["data"]["status"], "succeeded");
    assert_eq!(terminals[0].data["attempt"], 2);
    let retry = all.iter().find(|e| e.kind == "retry").expect("a retry event");
    assert_eq!(retry.data["attempt"], 1);
    assert_eq!(retry.data["data"]["error"]["type"], "/problems/worker-lost");
    let started: Vec<i64> = all
        .iter()
        .filter(|e| e.kind == "started")
        .map(|e| e.data["attempt"].as_i64().unwrap())
        .collect();
    assert_eq!(started, [1, 2]);
    // The second attempt restored the templates from their checkpoint: it reported no work on them.
    let second_attempt: Vec<&SseEvent> = all.iter().filter(|e| e.data["attempt"] == 2).collect();
    assert!(
        !second_attempt
            .iter()
            .any(|e| e.kind == "progress" && e.data["data"]["stage"] == "templates")
    );
    let finished: Vec<&str> = second_attempt
        .iter()
        .filter(|e| e.kind == "stage_finished")
        .map(|e| e.data["data"]["stage"].as_str().unwrap())
        .collect();
    assert_eq!(finished, ["templates", "curves2d", "curves", "pose", "report"]);

    let job: serde_json::Value = c
        .get(second.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(job["status"], "succeeded");
    assert_eq!(job["attempt"], 2);
    let glb = c
        .get(second.url(&format!("/v1/jobs/{id}/result.glb")))
        .send()
        .await
        .unwrap();
    assert_eq!(glb.status(), 200);
    let decoded = recmv::export::read_glb(&glb.bytes().await.unwrap()).unwrap();
    assert_eq!(decoded.garments.len(), 2);
    // The dead attempt's folder and the checkpoints are gone; only the published attempt remains.
    let entries: Vec<String> = std::fs::read_dir(dir.path().join(format!("jobs/{id}")))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(entries, ["attempt-2"]);

    // Once: nothing runs it again.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let later: serde_json::Value = c
        .get(second.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(later["attempt"], 2);
    assert_eq!(later["status"], "succeeded");
    assert_eq!(count_rows(&second.data, "job_event").await, all.len() as i64);
}
