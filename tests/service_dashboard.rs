//! The dashboard's static files as the server sends them: without a key even when keys are required,
//! with a strong ETag that revalidates to 304, a CSP allowing nothing from other origins, and every file
//! the page and its modules load actually served; a worker host serves none of them.

mod service_common;

use service_common::*;

/// Paths the page and its scripts load: `src="..."`/`href="..."` in the HTML and relative module
/// specifiers (`from './x.js'`, `import('./x.js')`) in the scripts, resolved against /dashboard/.
fn references(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for attr in ["src=\"", "href=\""] {
        for part in text.split(attr).skip(1) {
            let url = part.split('"').next().unwrap_or("");
            if url.starts_with('/') {
                out.push(url.to_string());
            }
        }
    }
    for quote in ["'./", "\"./"] {
        for part in text.split(quote).skip(1) {
            let end = quote.chars().next().unwrap();
            let name = part.split(end).next().unwrap_or("");
            if name.ends_with(".js") {
                out.push(format!("/dashboard/{name}"));
            }
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn static_files_need_no_key_revalidate_and_forbid_other_origins() {
    let dir = tempfile::tempdir().unwrap();
    let keys = two_tenant_keys(dir.path());
    let data = dir.path().join("data");
    let s = Server::start(&data, &["--api-keys", keys.to_str().unwrap()]);
    let c = client();

    let r = c.get(s.url("/")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let h = r.headers().clone();
    assert_eq!(h["content-type"], "text/html; charset=utf-8");
    let csp = h["content-security-policy"].to_str().unwrap();
    assert!(csp.starts_with("default-src 'self';"), "{csp}");
    assert!(!csp.contains("unsafe-inline") && !csp.contains("http"), "{csp}");
    assert_eq!(h["cache-control"], "no-cache");
    assert_eq!(h["x-content-type-options"], "nosniff");
    let etag = h["etag"].to_str().unwrap().to_string();
    assert!(etag.len() == 66 && etag.starts_with('"'), "{etag}");
    let html = r.text().await.unwrap();
    assert!(html.contains("<title>recmv dashboard</title>"));

    let r = c
        .get(s.url("/"))
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);
    assert_eq!(r.headers()["etag"].to_str().unwrap(), etag);
    assert!(r.bytes().await.unwrap().is_empty());
    let r = c
        .get(s.url("/"))
        .header("if-none-match", "\"stale\"")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);

    // The module graph: the page's files, the app's and the viewer's imports, three.js.
    let mut pending = references(&html);
    let mut seen = std::collections::BTreeSet::new();
    while let Some(path) = pending.pop() {
        if !seen.insert(path.clone()) {
            continue;
        }
        let r = c.get(s.url(&path)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
        assert!(r.headers().contains_key("etag") && r.headers().contains_key("content-security-policy"));
        let kind = r.headers()["content-type"].to_str().unwrap().to_string();
        if path.ends_with(".js") {
            assert_eq!(kind, "text/javascript; charset=utf-8", "{path}");
            pending.extend(references(&r.text().await.unwrap()));
        }
    }
    for want in [
        "/dashboard/app.js",
        "/dashboard/sse.js",
        "/dashboard/viewer.js",
        "/dashboard/style.css",
        "/dashboard/vendor/three.min.js",
    ] {
        assert!(seen.contains(want), "{want} is not loaded: {seen:?}");
    }
    let three = c
        .get(s.url("/dashboard/vendor/three.min.js"))
        .send()
        .await
        .unwrap();
    assert!(
        three
            .text()
            .await
            .unwrap()
            .starts_with("/* three.js 0.187.0 (MIT")
    );
    let licence = c.get(s.url("/dashboard/vendor/LICENSE")).send().await.unwrap();
    assert!(licence.text().await.unwrap().contains("The MIT License"));

    let r = c.get(s.url("/dashboard/../recmv.db")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    let r = c.get(s.url("/dashboard/nothing.js")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["type"], "/problems/not-found");
    // The API itself still needs the key.
    assert_eq!(c.get(s.url("/v1/jobs")).send().await.unwrap().status(), 401);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_host_serves_no_dashboard() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--role", "worker"]);
    let r = client().get(s.url("/")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["type"], "/problems/route-not-found");
    assert_eq!(
        client().get(s.url("/healthz")).send().await.unwrap().status(),
        200
    );
}
