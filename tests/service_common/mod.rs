//! Shared by the service tests: the real `recmv serve` binary on an ephemeral port with a temporary data
//! folder, tiny captures built in code, archives of them, and an SSE reader.

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use futures_util::StreamExt;
use image::{GrayImage, Luma, RgbImage};
use recmv::body::{BodyModel, POSE_LEN, joint_index};
use recmv::camera::Camera;
use recmv::capture::{self, BodyModelId, BodySpec, Capture, CaptureFormat, Frame, LabelScheme};
use recmv::garment::GarmentType;
use recmv::render::{RasterOptions, rasterize};

pub struct Server {
    child: Child,
    pub base: String,
    pub data: PathBuf,
    /// (tenant, secret) of the webhook secrets this start generated and showed.
    pub new_webhook_secrets: Vec<(String, String)>,
}

impl Server {
    /// Starts `recmv serve` on 127.0.0.1:0 with its data and database under `data`.
    pub fn start(data: &Path, extra: &[&str]) -> Server {
        let db = format!("sqlite://{}", data.join("recmv.db").display());
        let mut cmd = serve_command(data);
        cmd.args(["--database-url", &db]).args(extra);
        Server::launch(cmd, data)
    }

    /// Spawns `cmd` (a `serve_command`) and waits for the line saying where it listens.
    pub fn launch(mut cmd: Command, data: &Path) -> Server {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn recmv serve");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        // The secrets are shown before the server listens.
        let mut new_webhook_secrets = Vec::new();
        let base = loop {
            let line = rx
                .recv_timeout(Duration::from_secs(60))
                .expect("the server did not start");
            if let Some(url) = line.strip_prefix("recmv listening on ") {
                break url.to_string();
            }
            if let Some(rest) = line.strip_prefix("recmv webhook secret for tenant ")
                && let Some((tenant, tail)) = rest.split_once(": ")
            {
                let secret = tail.split_whitespace().next().unwrap_or_default();
                new_webhook_secrets.push((tenant.to_string(), secret.to_string()));
            }
        };
        Server {
            child,
            base,
            data: data.to_path_buf(),
            new_webhook_secrets,
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    /// The server's process id, which its lease owner name starts with.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// kill -9: no shutdown code runs.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A key file of two tenants, `alice` (key `key-alice`) and `bob` (key `key-bob`), in `dir`.
pub fn two_tenant_keys(dir: &Path) -> PathBuf {
    let keys = dir.join("keys");
    std::fs::write(&keys, "key-alice alice\nkey-bob bob\n").unwrap();
    keys
}

/// `recmv serve` on 127.0.0.1:0 with its data under `data`, two threads, and quiet logs.
pub fn serve_command(data: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_recmv"));
    cmd.args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
        .arg(data)
        .args(["--total-threads", "2"])
        .env("RUST_LOG", "warn");
    cmd
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill9();
        // The store's scratch lives in the system's temp folder, beside and not inside the data folder.
        let _ = std::fs::remove_dir_all(recmv::store::scratch_for(&self.data));
    }
}

/// A tiny capture: `frames` frames of 64x48 whose person is the posed body itself (upper clothes above
/// the pelvis, pants below), so it passes the capture check the way a well-fitted capture does.
pub fn capture(frames: usize) -> Capture {
    let (w, h) = (64, 48);
    let camera = Camera::identity(60.0, 60.0, 32.0, 24.0);
    let body = BodyModel::embedded().unwrap();
    let shaped = body.shaped(&[0.0; 10]).unwrap();
    let frames = (0..frames)
        .map(|i| {
            let mut pose = [0.0f32; POSE_LEN];
            pose[0] = std::f32::consts::PI;
            pose[joint_index("left_shoulder").unwrap() * 3 + 2] = -0.1 * i as f32;
            let trans = [0.0, 0.0, 3.0];
            let posed = body.pose(&shaped, &pose, trans);
            let screen: Vec<[f32; 3]> = posed.vertices.iter().map(|&p| camera.screen(p)).collect();
            let raster = rasterize(
                &screen,
                &body.faces,
                w as usize,
                h as usize,
                &RasterOptions::default(),
            )
            .unwrap();
            let pelvis_row = camera.project(posed.joints[0].map(|x| x as f32)).unwrap()[1];
            let parsing = GrayImage::from_fn(w, h, |x, y| {
                Luma([match raster.is_covered(x as i64, y as i64) {
                    false => 0,
                    true if (y as f32) < pelvis_row => 4,
                    true => 6,
                }])
            });
            Frame {
                index: i,
                image: RgbImage::from_pixel(w, h, image::Rgb([90, 90, 90])),
                parsing,
                mask: None,
                pose,
                trans,
                curve_labels: vec![],
            }
        })
        .collect();
    Capture {
        fps: 25.0,
        image_size: [w, h],
        camera,
        body: BodySpec {
            model: BodyModelId::OpenBodyV1,
            betas: [0.0; 10],
        },
        scheme: LabelScheme::Atr,
        garments: vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
        frames,
        format: CaptureFormat::Bundle,
    }
}

/// Every file under `dir`, as (relative name, bytes), sorted.
pub fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().replace('\\', "/");
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

pub fn bundle_files(cap: &Capture) -> Vec<(String, Vec<u8>)> {
    let dir = tempfile::tempdir().unwrap();
    capture::write_bundle(cap, dir.path()).unwrap();
    files_of(dir.path())
}

pub fn zip_of(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in files {
        w.start_file(name.as_str(), opts).unwrap();
        w.write_all(bytes).unwrap();
    }
    w.finish().unwrap().into_inner()
}

pub fn tar_gz_of(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    let mut t = tar::Builder::new(gz);
    for (name, bytes) in files {
        let mut h = tar::Header::new_gnu();
        h.set_size(bytes.len() as u64);
        h.set_mode(0o644);
        h.set_cksum();
        t.append_data(&mut h, name, bytes.as_slice()).unwrap();
    }
    t.into_inner().unwrap().finish().unwrap()
}

pub fn client() -> reqwest::Client {
    client_with(reqwest::header::HeaderMap::new())
}

/// A client that sends `headers` with every request. reqwest comes with rustls but no crypto provider
/// (the server's webhook sender picks one), so the process's provider is installed first.
pub fn client_with(headers: reqwest::header::HeaderMap) -> reqwest::Client {
    recmv::jobs::webhook::send::install_tls_provider();
    reqwest::Client::builder()
        .default_headers(headers)
        .build()
        .unwrap()
}

/// Posts a zip as a capture upload and answers the status and the JSON body (capture or problem).
pub async fn post_zip(c: &reqwest::Client, s: &Server, zip: Vec<u8>) -> (u16, serde_json::Value) {
    let r = c
        .post(s.url("/v1/captures"))
        .header("content-type", "application/zip")
        .body(zip)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap())
}

/// Uploads a zip and answers the capture id.
pub async fn upload(c: &reqwest::Client, s: &Server, zip: Vec<u8>) -> String {
    let (status, v) = post_zip(c, s, zip).await;
    assert!((200..300).contains(&status), "upload: {status} {v}");
    v["id"].as_str().unwrap().to_string()
}

/// GETs `url` and answers its JSON body, whatever the status.
pub async fn get_json(c: &reqwest::Client, url: &str) -> serde_json::Value {
    c.get(url).send().await.unwrap().json().await.unwrap()
}

pub async fn create_job(c: &reqwest::Client, s: &Server, body: serde_json::Value) -> serde_json::Value {
    let r = c.post(s.url("/v1/jobs")).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 202);
    r.json().await.unwrap()
}

#[derive(Debug, Clone)]
pub struct SseEvent {
    pub id: i64,
    pub kind: String,
    pub data: serde_json::Value,
}

/// Reads a job's event stream until the server ends it (or `stop` says so), within `timeout`.
pub async fn follow(
    c: &reqwest::Client,
    url: &str,
    last_event_id: Option<i64>,
    timeout: Duration,
    stop: impl Fn(&SseEvent) -> bool,
) -> Vec<SseEvent> {
    let mut req = c.get(url);
    if let Some(id) = last_event_id {
        req = req.header("last-event-id", id.to_string());
    }
    let resp = req.send().await.unwrap();
    assert_eq!(resp.status(), 200);
    assert!(
        resp.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream"),
        "content type"
    );
    let mut stream = resp.bytes_stream();
    let mut buf = String::new();
    let mut out = Vec::new();
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let next = tokio::time::timeout_at(deadline, stream.next())
            .await
            .expect("the event stream did not end in time");
        let Some(chunk) = next else { return out };
        buf.push_str(std::str::from_utf8(&chunk.unwrap()).unwrap());
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let (mut id, mut kind, mut data) = (None, None, String::new());
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("id:") {
                    id = Some(v.trim().parse::<i64>().unwrap());
                } else if let Some(v) = line.strip_prefix("event:") {
                    kind = Some(v.trim().to_string());
                } else if let Some(v) = line.strip_prefix("data:") {
                    data.push_str(v.trim_start());
                }
            }
            if let (Some(id), Some(kind)) = (id, kind) {
                let e = SseEvent {
                    id,
                    kind,
                    data: serde_json::from_str(&data).unwrap(),
                };
                let done = stop(&e);
                out.push(e);
                if done {
                    return out;
                }
            }
        }
    }
}

/// Rows of a table in the server's database, read directly.
pub async fn count_rows(data: &Path, table: &str) -> i64 {
    use sqlx::Row;
    let url = format!("sqlite://{}", data.join("recmv.db").display());
    let pool = sqlx::SqlitePool::connect(&url).await.unwrap();
    let sql: &'static str = match table {
        "capture" => "SELECT COUNT(*) AS n FROM capture",
        "job" => "SELECT COUNT(*) AS n FROM job",
        "job_event" => "SELECT COUNT(*) AS n FROM job_event",
        "webhook_delivery" => "SELECT COUNT(*) AS n FROM webhook_delivery",
        _ => panic!("unknown table {table}"),
    };
    let n: i64 = sqlx::query(sql).fetch_one(&pool).await.unwrap().get("n");
    pool.close().await;
    n
}
