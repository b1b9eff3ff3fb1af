//! What a dashboard sees of a real job's progress: every value over SSE and every value polled from
//! `GET /v1/jobs/{id}` is at least the one before, and the terminal event of a success carries 1.0.

mod service_common;

use std::time::Duration;

use recmv::body::BodyModel;
use recmv::garment::GarmentType;
use recmv::synth::{Motion, SynthOptions, generate};
use serde_json::json;
use service_common::*;

/// Six walk frames at 160x160 of a skirt and a top: a job whose curve stage really fits.
fn synthetic_zip() -> Vec<u8> {
    let body = BodyModel::embedded().unwrap();
    let synth = generate(
        &body,
        &SynthOptions {
            garments: vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
            motion: Motion::Walk,
            frames: 6,
            size: 160,
            seed: 11,
            noise: 1,
        },
    )
    .unwrap();
    zip_of(&bundle_files(&synth.capture))
}

fn assert_never_decreasing(what: &str, values: &[f64]) {
    assert!(!values.is_empty(), "no {what} values");
    for w in values.windows(2) {
        assert!(
            w[1] >= w[0],
            "{what} went back from {} to {}: {values:?}",
            w[0],
            w[1]
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn progress_never_goes_backwards_over_sse_or_polling() {
    let dir = tempfile::tempdir().unwrap();
    // A short pause after each stage gives the poller time to see every stage boundary.
    let s = Server::start(dir.path(), &["--stage-delay-ms", "150"]);
    let c = client();
    let capture = upload(&c, &s, synthetic_zip()).await;
    let job = create_job(
        &c,
        &s,
        json!({ "capture_id": capture, "preset": "preview", "threads": 1 }),
    )
    .await;
    let job_url = s.url(&format!("/v1/jobs/{}", job["id"].as_str().unwrap()));

    let poller = {
        let (c, url) = (c.clone(), job_url.clone());
        tokio::spawn(async move {
            let mut seen = Vec::new();
            loop {
                let j: serde_json::Value = c.get(&url).send().await.unwrap().json().await.unwrap();
                seen.push(j["progress"].as_f64().unwrap());
                if ["succeeded", "failed", "cancelled"].contains(&j["status"].as_str().unwrap()) {
                    assert_eq!(j["status"], "succeeded", "{j}");
                    return seen;
                }
                tokio::time::sleep(Duration::from_millis(25)).await;
            }
        })
    };
    let events = follow(
        &c,
        &format!("{job_url}/events"),
        None,
        Duration::from_secs(300),
        |_| false,
    )
    .await;
    let polled = poller.await.unwrap();

    let sse: Vec<f64> = events
        .iter()
        .filter_map(|e| e.data["data"]["progress"].as_f64())
        .collect();
    assert_never_decreasing("SSE progress", &sse);
    assert_never_decreasing("polled progress", &polled);
    let last = events.last().unwrap();
    assert_eq!(
        (last.kind.as_str(), &last.data["data"]["status"]),
        ("terminal", &json!("succeeded"))
    );
    assert_eq!(
        last.data["data"]["progress"], 1.0,
        "the terminal event follows 1.0"
    );
    assert_eq!(polled.last(), Some(&1.0));
    // Before publication nothing claims to be done.
    assert!(sse[..sse.len() - 1].iter().all(|&p| p < 1.0), "{sse:?}");
    // Progress moved through the run, not in one jump at the end.
    let inner = sse.iter().filter(|&&p| p > 0.05 && p < 0.95).count();
    assert!(inner >= 5, "{sse:?}");
    let stages: Vec<&str> = events
        .iter()
        .filter(|e| e.kind == "stage_finished")
        .map(|e| e.data["data"]["stage"].as_str().unwrap())
        .collect();
    let preview = recmv::recon::ReconOptions {
        garments: Vec::new(),
        preset: recmv::recon::Preset::Preview,
        template_only: false,
        sizes: None,
        dynamics_sizes: None,
    };
    assert_eq!(stages, recmv::recon::stage_names(&preview));
}
