//! The dashboard's static files (templates/dashboard/, built into the binary) at `/` and `/dashboard/*`.
//! Each answer has a strong ETag (its sha256) for revalidation and a CSP allowing nothing from elsewhere.
//!
//! The files hold no tenant's data and need no key: the page asks for one and sends it with its own
//! calls to the documented /v1 API, which is all it talks to.

use std::sync::OnceLock;

use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use super::error::{ApiError, ApiResult};
use super::extract::ApiPath;

/// Scripts, styles, connections and images from this origin only; no plugins, no framing, no `<base>`.
/// No inline script or style is allowed: the page has none.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; object-src 'none'; base-uri 'none'; \
     frame-ancestors 'none'; form-action 'self'";

/// (name under /dashboard/, media type, bytes).
const FILES: &[(&str, &str, &[u8])] = &[
    (
        "index.html",
        "text/html; charset=utf-8",
        include_bytes!("../../templates/dashboard/index.html"),
    ),
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../templates/dashboard/app.js"),
    ),
    (
        "sse.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../templates/dashboard/sse.js"),
    ),
    (
        "viewer.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../templates/dashboard/viewer.js"),
    ),
    (
        "style.css",
        "text/css; charset=utf-8",
        include_bytes!("../../templates/dashboard/style.css"),
    ),
    (
        "favicon.svg",
        "image/svg+xml",
        include_bytes!("../../templates/dashboard/favicon.svg"),
    ),
    (
        "vendor/three.min.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../templates/dashboard/vendor/three.min.js"),
    ),
    (
        "vendor/LICENSE",
        "text/plain; charset=utf-8",
        include_bytes!("../../templates/dashboard/vendor/LICENSE"),
    ),
];

/// Each file's quoted sha256, in the order of `FILES`, computed once.
fn etags() -> &'static [String] {
    static ETAGS: OnceLock<Vec<String>> = OnceLock::new();
    ETAGS.get_or_init(|| {
        FILES
            .iter()
            .map(|(_, _, bytes)| {
                let hex: String = Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect();
                format!("\"{hex}\"")
            })
            .collect()
    })
}

/// `GET /`: the dashboard's page.
pub async fn index(headers: HeaderMap) -> Response {
    file(0, &headers)
}

/// `GET /dashboard/{name}`: one of the page's scripts, styles or vendored files.
pub async fn asset(headers: HeaderMap, ApiPath(name): ApiPath<String>) -> ApiResult<Response> {
    let i = FILES
        .iter()
        .position(|(n, _, _)| *n == name)
        .ok_or_else(|| ApiError::NotFound(format!("the dashboard has no file {name:?}")))?;
    Ok(file(i, &headers))
}

fn file(i: usize, headers: &HeaderMap) -> Response {
    let (_, media_type, bytes) = FILES[i];
    let etag = &etags()[i];
    let fresh = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag || t.trim() == "*"));
    let mut resp = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        let mut r = bytes.into_response();
        r.headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(media_type));
        r
    };
    let h = resp.headers_mut();
    if let Ok(v) = HeaderValue::from_str(etag) {
        h.insert(header::ETAG, v);
    }
    // The files change with the binary, not by URL: browsers keep them but ask again (a 304) each load.
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CONTENT_SECURITY_POLICY),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    resp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_is_embedded_with_its_own_etag() {
        let tags = etags();
        assert_eq!(tags.len(), FILES.len());
        for (i, (name, _, bytes)) in FILES.iter().enumerate() {
            assert!(!bytes.is_empty(), "{name}");
            assert_eq!(tags[i].len(), 66, "{name}");
        }
        let unique: std::collections::HashSet<_> = tags.iter().collect();
        assert_eq!(unique.len(), tags.len());
    }

    #[test]
    fn the_page_loads_only_what_is_served_and_nothing_inline() {
        let html = std::str::from_utf8(FILES[0].2).unwrap();
        let after = |attr: &'static str| html.split(attr).skip(1);
        for part in after("src=\"").chain(after("href=\"")) {
            let url = part.split('"').next().unwrap();
            if let Some(name) = url.strip_prefix("/dashboard/") {
                assert!(FILES.iter().any(|(n, _, _)| *n == name), "{url} is not served");
            } else {
                assert!(
                    url.starts_with('#'),
                    "{url} is neither a served file nor an anchor"
                );
            }
        }
        assert!(
            !html.contains("<script>") && !html.contains("style=\""),
            "inline code breaks the CSP"
        );
    }
}
