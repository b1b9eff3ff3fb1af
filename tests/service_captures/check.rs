//! The capture check over real HTTP: an upload that fits gets `body_agreement` in its summary and a
//! contact sheet at preview.png; implausible or disagreeing uploads get a 422 naming the field and the
//! likely cause, store nothing, and leave the server serving.

use super::service_common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fitting_uploads_are_measured_and_previewed_wrong_ones_refused() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();

    // The tiny capture's person is its own posed body: every frame agrees exactly.
    let (status, cap) = post_zip(&c, &s, zip_of(&bundle_files(&capture(3)))).await;
    assert_eq!(status, 201, "{cap}");
    let a = &cap["summary"]["body_agreement"];
    assert_eq!(a["frames"].as_array().unwrap().len(), 3, "{a}");
    for f in a["frames"].as_array().unwrap() {
        assert!(f["iou"].as_f64().unwrap() > 0.99, "{f}");
        assert!(f["offset_px"].as_f64().unwrap() < 0.5, "{f}");
    }
    assert_eq!(a["disagreeing_frames"], serde_json::json!([]));
    assert!(a["diagnosis"].is_null());
    let id = cap["id"].as_str().unwrap();

    // The preview: 3 tiles of 64x48 in one row, 4 px gaps.
    let r = c
        .get(s.url(&format!("/v1/captures/{id}/preview.png")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "image/png");
    let png = image::load_from_memory(&r.bytes().await.unwrap())
        .unwrap()
        .to_rgb8();
    assert_eq!(png.dimensions(), (4 + 3 * 68, 4 + 52));
    assert!(
        png.pixels().any(|p| p.0 == [255, 255, 255]),
        "the outline is drawn"
    );
    let r = c
        .get(s.url("/v1/captures/nocap/preview.png"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);

    // OpenGL extrinsics: every body behind the camera; the diagnosis names the convention.
    let mut flipped = capture(3);
    flipped.camera.rotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    let (status, p) = post_zip(&c, &s, zip_of(&bundle_files(&flipped))).await;
    assert_eq!(status, 422, "{p}");
    assert_eq!(p["type"], "/problems/capture-implausible");
    assert_eq!(p["problems"][0]["file"], "capture.json");
    assert_eq!(p["problems"][0]["field"], "camera.world_to_camera");
    assert_eq!(p["diagnosis"]["kind"], "flipped_camera_convention");
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("flipped camera convention"),
        "{p}"
    );
    assert_eq!(
        p["body_agreement"]["disagreeing_frames"],
        serde_json::json!([0, 1, 2])
    );

    // Absurd numbers, each named.
    let mut betas = capture(3);
    betas.body.betas[3] = 1e9;
    let (status, p) = post_zip(&c, &s, zip_of(&bundle_files(&betas))).await;
    assert_eq!(
        (status, p["problems"][0]["field"].as_str()),
        (422, Some("body.betas[3]")),
        "{p}"
    );
    let mut focal = capture(3);
    focal.camera.fx = 1e300;
    let (status, p) = post_zip(&c, &s, zip_of(&bundle_files(&focal))).await;
    assert_eq!(
        (status, p["problems"][0]["field"].as_str()),
        (422, Some("camera.fx")),
        "{p}"
    );
    let mut behind = capture(3);
    behind.frames[1].trans = [0.0, 0.0, -3.0];
    let (status, p) = post_zip(&c, &s, zip_of(&bundle_files(&behind))).await;
    assert_eq!(status, 422, "{p}");
    assert_eq!(p["problems"][0]["field"], "frames[1].trans");
    assert!(
        p["problems"][0]["message"]
            .as_str()
            .unwrap()
            .contains("behind the camera")
    );

    // Only the fitting capture was stored, and the server still answers.
    assert_eq!(count_rows(&s.data, "capture").await, 1);
    assert_eq!(c.get(s.url("/healthz")).send().await.unwrap().status(), 200);
    let r = c.get(s.url(&format!("/v1/captures/{id}"))).send().await.unwrap();
    assert_eq!(r.status(), 200);
}
