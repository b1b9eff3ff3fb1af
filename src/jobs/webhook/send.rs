//! One webhook POST: a client that follows no redirect, uses no proxy, resolves through the address guard
//! and times out; the answer's body is read only up to a small limit, then the connection is dropped.

use std::sync::Arc;
use std::time::{Duration, SystemTime};

use reqwest::header::{CONTENT_TYPE, HeaderMap, HeaderValue, RETRY_AFTER};

use super::target::{GuardedResolver, TargetError, TargetPolicy};

/// Bytes of an answer's body read at most: receivers are asked for a status, not content.
pub const BODY_LIMIT: usize = 4096;

/// What the receiver did with one attempt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Answered {
        status: u16,
        retry_after: Option<Duration>,
    },
    /// No answer: a network error or a timeout; worth another try.
    Failed(String),
    /// The address guard refused the host: trying again will not help.
    Refused(String),
}

/// Installs the process's rustls provider, which reqwest (built without one) needs before any client is
/// built; calling it again does nothing. ring, not aws-lc: rustls deprecates ring only for lacking
/// post-quantum key exchange, and aws-lc's C build would cost every clean build minutes on two cores.
pub fn install_tls_provider() {
    // An error only says that a provider is installed already.
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
}

/// The shared client. Errors only when TLS cannot be set up.
pub fn client(policy: Arc<TargetPolicy>, timeout: Duration) -> Result<reqwest::Client, reqwest::Error> {
    install_tls_provider();
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .no_proxy()
        .timeout(timeout)
        .connect_timeout(timeout)
        .dns_resolver(Arc::new(GuardedResolver(policy)))
        .user_agent(concat!("recmv-webhooks/", env!("CARGO_PKG_VERSION")))
        .build()
}

/// The Standard Webhooks headers of one attempt.
pub struct Signed<'a> {
    pub id: &'a str,
    pub timestamp: i64,
    pub signature: String,
}

fn headers(signed: &Signed<'_>) -> HeaderMap {
    let mut h = HeaderMap::new();
    h.insert(CONTENT_TYPE, HeaderValue::from_static("application/json"));
    for (name, value) in [
        ("webhook-id", signed.id.to_string()),
        ("webhook-timestamp", signed.timestamp.to_string()),
        ("webhook-signature", signed.signature.clone()),
    ] {
        // Ids are `msg_` + hex and signatures base64: always valid header values.
        if let Ok(v) = HeaderValue::from_str(&value) {
            h.insert(name, v);
        }
    }
    h
}

/// The guard's refusal somewhere in the error's causes.
fn refusal(e: &reqwest::Error) -> Option<String> {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cause {
        if let Some(t) = c.downcast_ref::<TargetError>() {
            return Some(t.to_string());
        }
        cause = c.source();
    }
    None
}

fn describe(e: &reqwest::Error) -> String {
    let mut text = e.to_string();
    let mut cause = std::error::Error::source(e);
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

pub async fn post(client: &reqwest::Client, url: &str, signed: &Signed<'_>, body: Vec<u8>) -> Outcome {
    let sent = client.post(url).headers(headers(signed)).body(body).send().await;
    let mut resp = match sent {
        Ok(r) => r,
        Err(e) => {
            return match refusal(&e) {
                Some(why) => Outcome::Refused(why),
                None => Outcome::Failed(describe(&e)),
            };
        }
    };
    let status = resp.status().as_u16();
    let retry_after = resp
        .headers()
        .get(RETRY_AFTER)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| super::retry::retry_after(v, SystemTime::now()));
    let mut read = 0;
    // A body that errors or times out after the status line changes nothing: the status is the answer.
    while read < BODY_LIMIT {
        match resp.chunk().await {
            Ok(Some(c)) => read += c.len(),
            _ => break,
        }
    }
    Outcome::Answered { status, retry_after }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpListener;

    /// A loopback server that answers every connection with `answer`, then keeps writing `tail` bytes
    /// until the client goes; answers how many connections it saw and the bytes it wrote in all.
    async fn raw_server(
        answer: &'static str,
        tail: usize,
    ) -> (String, tokio::task::JoinHandle<(usize, usize)>) {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let task = tokio::spawn(async move {
            let (mut conns, mut written) = (0, 0);
            while let Ok(Ok((mut s, _))) =
                tokio::time::timeout(Duration::from_millis(1500), listener.accept()).await
            {
                conns += 1;
                let mut buf = [0u8; 4096];
                let _ = s.read(&mut buf).await;
                if s.write_all(answer.as_bytes()).await.is_ok() {
                    written += answer.len();
                }
                let chunk = vec![b'x'; 16 * 1024];
                while written < tail {
                    if s.write_all(&chunk).await.is_err() {
                        break;
                    }
                    written += chunk.len();
                }
            }
            (conns, written)
        });
        (format!("http://{addr}/hook"), task)
    }

    fn loopback_client(timeout: Duration) -> reqwest::Client {
        let policy = TargetPolicy {
            allow: vec!["127.0.0.0/8".parse().unwrap()],
            allow_http: true,
        };
        client(Arc::new(policy), timeout).unwrap()
    }

    fn signed() -> Signed<'static> {
        Signed {
            id: "msg_1",
            timestamp: 1,
            signature: "v1,x".into(),
        }
    }

    #[tokio::test]
    async fn redirects_are_answers_not_followed() {
        let (url, server) = raw_server(
            "HTTP/1.1 302 Found\r\nLocation: /elsewhere\r\nContent-Length: 0\r\n\r\n",
            0,
        )
        .await;
        let c = loopback_client(Duration::from_secs(5));
        let out = post(&c, &url, &signed(), b"{}".to_vec()).await;
        assert_eq!(
            out,
            Outcome::Answered {
                status: 302,
                retry_after: None
            }
        );
        drop(c);
        assert_eq!(server.await.unwrap().0, 1, "the Location was not requested");
    }

    #[tokio::test]
    async fn a_huge_answer_is_read_only_up_to_the_limit() {
        let tail = 64 << 20;
        let (url, server) = raw_server(
            "HTTP/1.1 503 Busy\r\nRetry-After: 7\r\nContent-Length: 67108864\r\n\r\n",
            tail,
        )
        .await;
        let c = loopback_client(Duration::from_secs(20));
        let out = post(&c, &url, &signed(), b"{}".to_vec()).await;
        assert_eq!(
            out,
            Outcome::Answered {
                status: 503,
                retry_after: Some(Duration::from_secs(7))
            }
        );
        drop(c);
        let (_, written) = server.await.unwrap();
        assert!(written < tail / 4, "the server could write {written} bytes");
    }

    #[tokio::test]
    async fn a_silent_receiver_times_out_and_a_private_one_is_refused() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("http://{}/hook", listener.local_addr().unwrap());
        let c = loopback_client(Duration::from_millis(300));
        let out = post(&c, &url, &signed(), b"{}".to_vec()).await;
        assert!(
            matches!(&out, Outcome::Failed(e) if e.contains("timed out")),
            "{out:?}"
        );
        drop(listener);
        let strict = client(Arc::new(TargetPolicy::default()), Duration::from_secs(5)).unwrap();
        let out = post(&strict, "https://localhost:9/hook", &signed(), b"{}".to_vec()).await;
        assert!(
            matches!(&out, Outcome::Refused(e) if e.contains("loopback")),
            "{out:?}"
        );
    }
}
