//! The router and openapi/openapi.yaml describe the same routes, in both directions, and the live server
//! answers every route of the spec (none falls through to "no such route").

mod service_common;

use std::collections::BTreeSet;

use service_common::*;

/// (method, path) of every operation in the spec. The spec's layout is fixed: paths at two spaces,
/// methods at four.
fn spec_routes(text: &str) -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    let mut in_paths = false;
    let mut path: Option<String> = None;
    for line in text.lines() {
        if !line.starts_with(' ') && !line.is_empty() {
            in_paths = line == "paths:";
            continue;
        }
        if !in_paths {
            continue;
        }
        if let Some(p) = line.strip_prefix("  /") {
            path = Some(format!("/{}", p.trim_end_matches(':')));
        } else if let Some(m) = line.strip_prefix("    ")
            && let Some(m) = m.strip_suffix(':')
            && ["get", "post", "put", "patch", "delete", "head", "options"].contains(&m)
            && let Some(p) = &path
        {
            out.insert((m.to_string(), p.clone()));
        }
    }
    out
}

#[test]
fn router_and_spec_agree() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.yaml")).unwrap();
    let spec = spec_routes(&text);
    let router: BTreeSet<(String, String)> = recmv::service::routes().into_iter().collect();
    let missing_in_spec: Vec<_> = router.difference(&spec).collect();
    let missing_in_router: Vec<_> = spec.difference(&router).collect();
    assert!(
        missing_in_spec.is_empty(),
        "routes the spec does not describe: {missing_in_spec:?}"
    );
    assert!(
        missing_in_router.is_empty(),
        "spec operations the router lacks: {missing_in_router:?}"
    );
    assert!(router.len() >= 14);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_server_serves_every_spec_route() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.yaml")).unwrap();
    assert_eq!(
        c.get(s.url("/openapi.yaml"))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
        text
    );
    for (method, path) in spec_routes(&text) {
        let concrete = path
            .replace("{job_id}", "nojob")
            .replace("{capture_id}", "nocap")
            .replace("{name}", "x");
        let m = reqwest::Method::from_bytes(method.to_ascii_uppercase().as_bytes()).unwrap();
        let r = c.request(m, s.url(&concrete)).send().await.unwrap();
        let status = r.status().as_u16();
        let body = r.text().await.unwrap();
        assert_ne!(status, 405, "{method} {path}");
        assert!(
            !body.contains("/problems/route-not-found"),
            "{method} {path}: {body}"
        );
        assert!(status < 500, "{method} {path}: {status} {body}");
    }
}
