//! Captures over their life: tenants uploading the same bytes get captures neither can see across,
//! a capture in use by a queued or running job is not deleted, deleting frees the stored bytes once no
//! tenant's capture shares them, and an unused capture expires under the retention setting.

mod service_common;
// The capture check over HTTP, in this binary to save CI a link.
#[path = "service_captures/check.rs"]
mod check;

use std::time::Duration;

use serde_json::json;
use service_common::*;

type Auth = fn(reqwest::RequestBuilder) -> reqwest::RequestBuilder;

fn alice(r: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
    r.header("authorization", "Bearer key-alice")
}

fn bob(r: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
    r.header("authorization", "Bearer key-bob")
}

async fn upload_as(c: &reqwest::Client, s: &Server, who: Auth, zip: &[u8]) -> serde_json::Value {
    let r = who(c.post(s.url("/v1/captures")))
        .header("content-type", "application/zip")
        .body(zip.to_vec())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    r.json().await.unwrap()
}

async fn status(c: &reqwest::Client, who: Auth, method: reqwest::Method, url: String) -> u16 {
    who(c.request(method, url))
        .send()
        .await
        .unwrap()
        .status()
        .as_u16()
}

/// Creates a preview job on a capture and answers its URL.
async fn job_as(c: &reqwest::Client, s: &Server, who: Auth, capture_id: &serde_json::Value) -> String {
    let r = who(c.post(s.url("/v1/jobs")))
        .json(&json!({ "capture_id": capture_id, "preset": "preview" }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let job: serde_json::Value = r.json().await.unwrap();
    s.url(&format!("/v1/jobs/{}", job["id"].as_str().unwrap()))
}

/// Polls a job until it has finished, and answers its final view.
async fn finished(c: &reqwest::Client, who: Auth, url: String) -> serde_json::Value {
    for _ in 0..600 {
        let job: serde_json::Value = who(c.get(&url)).send().await.unwrap().json().await.unwrap();
        if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap_or("")) {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("{url} did not finish");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn same_bytes_two_tenants_delete_frees_the_file_last() {
    let dir = tempfile::tempdir().unwrap();
    let keys = two_tenant_keys(dir.path());
    let data = dir.path().join("data");
    // Stages sleep a second, so a job is still running when its capture's delete is tried.
    let s = Server::start(
        &data,
        &["--api-keys", keys.to_str().unwrap(), "--stage-delay-ms", "1000"],
    );
    let c = client();
    let zip = zip_of(&bundle_files(&capture(3)));
    let a = upload_as(&c, &s, alice, &zip).await;
    let b = upload_as(&c, &s, bob, &zip).await;
    assert_eq!(a["sha256"], b["sha256"]);
    assert_ne!(a["id"], b["id"]);
    let file = data
        .join("captures")
        .join(format!("{}.zip", a["sha256"].as_str().unwrap()));
    assert!(file.is_file());
    let (a_url, b_url) = (
        s.url(&format!("/v1/captures/{}", a["id"].as_str().unwrap())),
        s.url(&format!("/v1/captures/{}", b["id"].as_str().unwrap())),
    );
    use reqwest::Method;
    assert_eq!(status(&c, alice, Method::GET, b_url.clone()).await, 404);
    assert_eq!(status(&c, bob, Method::GET, a_url.clone()).await, 404);
    assert_eq!(status(&c, alice, Method::DELETE, b_url.clone()).await, 404);
    assert_eq!(status(&c, bob, Method::DELETE, a_url.clone()).await, 404);
    let unknown = s.url("/v1/captures/cap_nope");
    assert_eq!(status(&c, alice, Method::DELETE, unknown).await, 404);

    // Alice's running job holds her capture.
    let job_url = job_as(&c, &s, alice, &a["id"]).await;
    let r = alice(c.delete(&a_url)).send().await.unwrap();
    assert_eq!(r.status(), 409);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: serde_json::Value = r.json().await.unwrap();
    assert_eq!(p["type"], "/problems/capture-in-use");
    assert_eq!(status(&c, alice, Method::GET, a_url.clone()).await, 200);

    // Once finished the job no longer blocks: it is deleted with the capture. Bob's copy keeps the file.
    assert_eq!(
        status(&c, alice, Method::POST, format!("{job_url}/cancel")).await,
        202
    );
    assert_eq!(finished(&c, alice, job_url.clone()).await["status"], "cancelled");
    let job_dir = data.join("jobs").join(job_url.rsplit('/').next().unwrap());
    assert_eq!(status(&c, alice, Method::DELETE, a_url.clone()).await, 204);
    assert_eq!(status(&c, alice, Method::GET, a_url.clone()).await, 404);
    assert_eq!(status(&c, alice, Method::GET, job_url.clone()).await, 404);
    assert_eq!(status(&c, alice, Method::DELETE, a_url.clone()).await, 404);
    assert!(!job_dir.exists(), "the deleted job's files stayed");
    assert!(file.is_file(), "bob's capture lost its bytes");

    // Bob's capture is whole: a job on it runs to the end.
    assert_eq!(status(&c, bob, Method::GET, b_url.clone()).await, 200);
    let job_url = job_as(&c, &s, bob, &b["id"]).await;
    assert_eq!(finished(&c, bob, job_url.clone()).await["status"], "succeeded");
    assert_eq!(
        status(&c, bob, Method::GET, format!("{job_url}/result.glb")).await,
        200
    );

    // The last capture of those bytes takes the file with it.
    assert_eq!(status(&c, bob, Method::DELETE, b_url.clone()).await, 204);
    assert!(!file.exists(), "the capture file outlived every capture");
    assert_eq!(status(&c, bob, Method::GET, job_url).await, 404);
    // The same bytes can be uploaded again afterwards.
    let again = upload_as(&c, &s, bob, &zip).await;
    assert_eq!(again["id"], b["id"]);
    assert!(file.is_file());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unused_capture_expires_with_the_retention_setting() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--artifact-retention-secs", "1"]);
    let c = client();
    let id = upload(&c, &s, zip_of(&bundle_files(&capture(2)))).await;
    let url = s.url(&format!("/v1/captures/{id}"));
    let sha = c
        .get(&url)
        .send()
        .await
        .unwrap()
        .json::<serde_json::Value>()
        .await
        .unwrap()["sha256"]
        .as_str()
        .unwrap()
        .to_string();
    let file = dir.path().join("captures").join(format!("{sha}.zip"));
    assert!(file.is_file());
    let mut gone = false;
    for _ in 0..100 {
        if c.get(&url).send().await.unwrap().status() == 404 {
            gone = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(gone, "the capture did not expire");
    // The sweeper removes the row first and the bytes after it: under load the file may lag the 404.
    for _ in 0..50 {
        if !file.exists() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(!file.exists(), "the expired capture's file stayed");
}
