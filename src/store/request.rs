//! A job's request as the queue keeps it: a versioned serde struct in `job.request`, holding the client's
//! choices and the capture it runs on, so a worker never reads keys back with defaults.

use serde::{Deserialize, Serialize};

use crate::garment::GarmentType;
use crate::recon::Preset;

/// The layout this code writes; older rows are read by [`JobRequest::decode`].
pub const REQUEST_VERSION: u32 = 2;

/// The client's options beyond garments and preset.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobOptions {
    /// Attempts before the job fails for good (1-10; the server's default when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_attempts: Option<u32>,
    /// result.glb also carries the posed body. Skipped when false, so requests (and Idempotency-Key
    /// fingerprints) made before it read and hash as they did.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub include_body: bool,
}

/// The stored bytes a job runs on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CaptureRef {
    pub sha256: String,
    /// "zip" or "tar.gz".
    pub format: String,
}

/// An event a job's webhook can be called for; each name is the kind of the event it carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WebhookEvent {
    Started,
    StageFinished,
    Progress,
    Artifact,
    Terminal,
}

impl WebhookEvent {
    pub const ALL: [WebhookEvent; 5] = [
        WebhookEvent::Started,
        WebhookEvent::StageFinished,
        WebhookEvent::Progress,
        WebhookEvent::Artifact,
        WebhookEvent::Terminal,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            WebhookEvent::Started => "started",
            WebhookEvent::StageFinished => "stage_finished",
            WebhookEvent::Progress => "progress",
            WebhookEvent::Artifact => "artifact",
            WebhookEvent::Terminal => "terminal",
        }
    }

    pub fn parse(s: &str) -> Option<WebhookEvent> {
        WebhookEvent::ALL.into_iter().find(|e| e.as_str() == s)
    }
}

/// Where a job's events are POSTed, and which of them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WebhookRequest {
    pub url: String,
    pub events: Vec<WebhookEvent>,
    /// Progress events are delivered at most this often: the server's setting when the job was created.
    pub progress_interval_ms: i64,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobRequest {
    pub version: u32,
    pub capture: CaptureRef,
    pub garments: Vec<GarmentType>,
    pub preset: Preset,
    #[serde(default)]
    pub options: JobOptions,
    /// Absent in rows written before webhooks, and in jobs without one: the layout stays version 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub webhook: Option<WebhookRequest>,
}

/// Version 1 (unversioned): the client's JSON with the capture's keys added beside it.
#[derive(Deserialize)]
struct RequestV1 {
    garments: Vec<GarmentType>,
    preset: Preset,
    #[serde(default)]
    options: JobOptions,
    capture_sha256: String,
    #[serde(default = "zip")]
    capture_format: String,
}

fn zip() -> String {
    "zip".into()
}

impl JobRequest {
    pub fn new(capture: CaptureRef, garments: Vec<GarmentType>, preset: Preset, options: JobOptions) -> Self {
        JobRequest {
            version: REQUEST_VERSION,
            capture,
            garments,
            preset,
            options,
            webhook: None,
        }
    }

    pub fn with_webhook(self, webhook: Option<WebhookRequest>) -> Self {
        JobRequest { webhook, ..self }
    }

    /// Reads any layout this code or an earlier one wrote.
    pub fn decode(json: &str) -> Result<JobRequest, String> {
        let value: serde_json::Value = serde_json::from_str(json).map_err(|e| e.to_string())?;
        match value.get("version").and_then(|v| v.as_u64()) {
            Some(v) if v == u64::from(REQUEST_VERSION) => {
                serde_json::from_value(value).map_err(|e| format!("version {v}: {e}"))
            }
            Some(v) => Err(format!(
                "written by version {v} of the request layout; this server reads up to {REQUEST_VERSION}"
            )),
            None => {
                let old: RequestV1 = serde_json::from_value(value).map_err(|e| format!("version 1: {e}"))?;
                Ok(JobRequest::new(
                    CaptureRef {
                        sha256: old.capture_sha256,
                        format: old.capture_format,
                    },
                    old.garments,
                    old.preset,
                    old.options,
                ))
            }
        }
    }

    pub fn encode(&self) -> String {
        // Plain data with string keys: serializing cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> JobRequest {
        JobRequest::new(
            CaptureRef {
                sha256: "ab".repeat(32),
                format: "tar.gz".into(),
            },
            vec![GarmentType::Skirt],
            Preset::Preview,
            JobOptions {
                max_attempts: Some(2),
                include_body: false,
            },
        )
    }

    #[test]
    fn round_trips() {
        let r = sample();
        assert_eq!(JobRequest::decode(&r.encode()), Ok(r.clone()));
        assert!(!r.encode().contains("include_body"), "false is not written");
        let mut bodied = r.clone();
        bodied.options.include_body = true;
        assert_eq!(JobRequest::decode(&bodied.encode()), Ok(bodied));
        assert!(
            !r.encode().contains("webhook"),
            "no webhook, no key: older servers read it as before"
        );
        let hooked = r.with_webhook(Some(WebhookRequest {
            url: "https://example.com/hook".into(),
            events: vec![WebhookEvent::StageFinished, WebhookEvent::Terminal],
            progress_interval_ms: 5000,
        }));
        let text = hooked.encode();
        assert!(
            text.contains(r#""events":["stage_finished","terminal"]"#),
            "{text}"
        );
        assert_eq!(JobRequest::decode(&text), Ok(hooked));
    }

    #[test]
    fn webhook_event_names_are_event_kinds() {
        for e in WebhookEvent::ALL {
            assert_eq!(WebhookEvent::parse(e.as_str()), Some(e));
            assert_eq!(serde_json::to_value(e).unwrap(), e.as_str());
        }
        assert_eq!(WebhookEvent::parse("queued"), None);
    }

    #[test]
    fn reads_the_unversioned_layout() {
        let old = r#"{"garments":["skirt"],"preset":"preview","options":{"max_attempts":2},
            "capture_sha256":"ABC","capture_format":"tar.gz"}"#;
        let r = JobRequest::decode(old).unwrap();
        assert_eq!(r.version, REQUEST_VERSION);
        assert_eq!(r.capture.sha256, "ABC");
        assert_eq!(r.capture.format, "tar.gz");
        assert_eq!(r.garments, vec![GarmentType::Skirt]);
        assert_eq!(r.options.max_attempts, Some(2));
    }

    #[test]
    fn refuses_a_newer_layout_and_a_missing_capture() {
        let newer = sample().encode().replace("\"version\":2", "\"version\":9");
        assert!(JobRequest::decode(&newer).unwrap_err().contains("version 9"));
        let no_capture = r#"{"garments":[],"preset":"standard"}"#;
        assert!(
            JobRequest::decode(no_capture)
                .unwrap_err()
                .contains("capture_sha256")
        );
    }
}
