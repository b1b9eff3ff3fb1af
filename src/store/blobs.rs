//! Captures, job artifacts and stage checkpoints as objects of an `object_store` store (a local folder or
//! S3), handed out as streams; a local scratch copy only where a caller needs a path.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use bytes::Bytes;
use futures_util::stream::BoxStream;
use futures_util::{StreamExt, TryStreamExt};
use object_store::aws::{AmazonS3Builder, AmazonS3ConfigKey};
use object_store::buffered::BufWriter;
use object_store::local::LocalFileSystem;
use object_store::path::Path as Key;
use object_store::prefix::PrefixStore;
use object_store::{GetOptions, GetRange, ObjectStore, ObjectStoreExt, PutPayload};
use sha2::{Digest, Sha256};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use super::scratch::{ScratchDir, ScratchFile, Staging};
use super::{StoreError, StoreResult};
use crate::recon::CheckpointStore;

/// Objects are written in parts of this size, so no file is ever held whole in memory.
const PART: usize = 8 << 20;

/// Layout: `captures/<sha256>.<zip|tar.gz>`, `jobs/<id>/attempt-<n>/<name>`,
/// `jobs/<id>/checkpoints/<stage>.ckpt`. An attempt writes only under its own prefix, so a stale attempt
/// never touches a newer one's objects; the job row says which attempt is published.
pub struct Blobs {
    store: Arc<dyn ObjectStore>,
    scratch: PathBuf,
    capture_lock: tokio::sync::Mutex<()>,
}

/// What one uploaded file became.
#[derive(Debug, Clone, PartialEq)]
pub struct Stored {
    pub bytes: u64,
    pub sha256: String,
}

/// A byte stream of one object (or a range of it).
pub type ObjectStream = BoxStream<'static, StoreResult<Bytes>>;

impl Blobs {
    /// The store at `url` (`file:///abs/dir`, or `s3://bucket/prefix` configured by the `aws_*` settings in
    /// `settings`, as the AWS environment variables name them: endpoint, region, keys, allow-http), with
    /// scratch files under `scratch`, which is emptied: nothing references a scratch file across a restart.
    pub fn open(url: &url::Url, scratch: &Path, settings: &[(String, String)]) -> StoreResult<Blobs> {
        let store: Arc<dyn ObjectStore> = match url.scheme() {
            "file" => {
                let dir = url.to_file_path().map_err(|_| StoreError::Url(url.to_string()))?;
                std::fs::create_dir_all(&dir).map_err(StoreError::io(&dir))?;
                // An existing folder may still be unwritable: find out now rather than at the first upload.
                let probe = dir.join(format!(".probe-{}", uuid::Uuid::new_v4().simple()));
                std::fs::write(&probe, b"").map_err(StoreError::io(&probe))?;
                std::fs::remove_file(&probe).map_err(StoreError::io(&probe))?;
                // Automatic cleanup removes folders a deletion left empty, so a pruned job keeps only its
                // published attempt's folder.
                Arc::new(LocalFileSystem::new_with_prefix(&dir)?.with_automatic_cleanup(true))
            }
            "s3" => {
                // reqwest's rustls comes without a crypto provider; https endpoints need one (ring, as
                // `jobs::webhook::send::install_tls_provider` explains). An error says one is installed.
                #[allow(deprecated)]
                let _ = rustls::crypto::ring::default_provider().install_default();
                let mut builder = AmazonS3Builder::new().with_url(url.as_str());
                for (key, value) in settings {
                    // Other variables (AWS_PROFILE, say) are not the client's to read; skip them as
                    // `AmazonS3Builder::from_env` does.
                    if let Ok(key) = key.to_ascii_lowercase().parse::<AmazonS3ConfigKey>() {
                        builder = builder.with_config(key, value);
                    }
                }
                let prefix = Key::from_url_path(url.path()).map_err(object_store::Error::from)?;
                Arc::new(PrefixStore::new(builder.build()?, prefix))
            }
            _ => return Err(StoreError::Url(url.to_string())),
        };
        let _ = std::fs::remove_dir_all(scratch);
        std::fs::create_dir_all(scratch).map_err(StoreError::io(scratch))?;
        Ok(Blobs {
            store,
            scratch: scratch.to_path_buf(),
            capture_lock: tokio::sync::Mutex::new(()),
        })
    }

    /// Held while a capture object is stored or removed along with its rows, so that removing the last
    /// row of some bytes never takes the object an upload of the same bytes is being accepted with.
    pub fn capture_lock(&self) -> &tokio::sync::Mutex<()> {
        &self.capture_lock
    }

    /// The store kept in a local data folder, with its scratch area outside it.
    pub fn in_dir(data_dir: &Path) -> StoreResult<Blobs> {
        std::fs::create_dir_all(data_dir).map_err(StoreError::io(data_dir))?;
        let dir = std::fs::canonicalize(data_dir).map_err(StoreError::io(data_dir))?;
        let url =
            url::Url::from_directory_path(&dir).map_err(|_| StoreError::Url(dir.display().to_string()))?;
        Blobs::open(&url, &scratch_for(&dir), &[])
    }

    fn scratch_path(&self, what: &str) -> PathBuf {
        self.scratch
            .join(format!("{what}-{}", uuid::Uuid::new_v4().simple()))
    }

    /// A scratch file to receive an upload into.
    pub async fn stage(&self) -> StoreResult<Staging> {
        Staging::create(ScratchFile::new(self.scratch_path("upload"))).await
    }

    /// A scratch folder for a pipeline to write its artifacts into.
    pub fn scratch_dir(&self) -> StoreResult<ScratchDir> {
        ScratchDir::create(self.scratch_path("out"))
    }

    /// Stores a validated upload under its content hash; `false` when the same content was already there.
    pub async fn put_capture(&self, file: &ScratchFile, sha256: &str, format: &str) -> StoreResult<bool> {
        let key = capture_key(sha256, format);
        match self.store.head(&key).await {
            Ok(_) => return Ok(false),
            Err(object_store::Error::NotFound { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        self.put_file(&key, file.path()).await?;
        Ok(true)
    }

    pub async fn delete_capture(&self, sha256: &str, format: &str) -> StoreResult<()> {
        ignore_missing(self.store.delete(&capture_key(sha256, format)).await)
    }

    /// A scratch copy of a capture, for the loader that reads archives from a path.
    pub async fn capture_copy(&self, sha256: &str, format: &str) -> StoreResult<ScratchFile> {
        let target = ScratchFile::new(self.scratch_path(&format!("capture.{format}")));
        let mut out = tokio::fs::File::create(target.path())
            .await
            .map_err(StoreError::io(target.path()))?;
        let mut stream = self.read(capture_key(sha256, format), None).await?;
        while let Some(chunk) = stream.next().await {
            out.write_all(&chunk?)
                .await
                .map_err(StoreError::io(target.path()))?;
        }
        out.flush().await.map_err(StoreError::io(target.path()))?;
        Ok(target)
    }

    /// Uploads the files `names` (relative to `dir`) under the attempt's prefix.
    pub async fn put_attempt(
        &self,
        job_id: &str,
        attempt: i64,
        dir: &ScratchDir,
        names: &[String],
    ) -> StoreResult<Vec<Stored>> {
        let mut stored = Vec::with_capacity(names.len());
        for name in names {
            let key = attempt_key(job_id, attempt, name)?;
            stored.push(self.put_file(&key, &dir.path().join(name)).await?);
        }
        Ok(stored)
    }

    /// The size of one of an attempt's artifacts.
    pub async fn artifact_len(&self, job_id: &str, attempt: i64, name: &str) -> StoreResult<u64> {
        Ok(self.store.head(&attempt_key(job_id, attempt, name)?).await?.size)
    }

    /// One of an attempt's artifacts, whole or the byte range `range`.
    pub async fn open_artifact(
        &self,
        job_id: &str,
        attempt: i64,
        name: &str,
        range: Option<Range<u64>>,
    ) -> StoreResult<ObjectStream> {
        self.read(attempt_key(job_id, attempt, name)?, range).await
    }

    /// Removes one attempt's objects: a fenced-out attempt's are nobody's.
    pub async fn delete_attempt(&self, job_id: &str, attempt: i64) -> StoreResult<()> {
        self.delete_where(&job_prefix(job_id), |rest| {
            rest.first().is_some_and(|p| *p == attempt_folder(attempt))
        })
        .await
    }

    /// Removes every object of the job but the attempt `keep`'s, checkpoints included.
    pub async fn prune_job(&self, job_id: &str, keep: i64) -> StoreResult<()> {
        self.delete_where(&job_prefix(job_id), |rest| {
            rest.first().is_none_or(|p| *p != attempt_folder(keep))
        })
        .await
    }

    /// Removes all of a job's objects.
    pub async fn delete_job(&self, job_id: &str) -> StoreResult<()> {
        self.delete_where(&job_prefix(job_id), |_| true).await
    }

    /// Stage checkpoints of a job, shared by its attempts so a re-run resumes after the last finished stage.
    /// `runtime` is the handle the synchronous pipeline thread bridges into.
    pub fn checkpoints(self: &Arc<Self>, job_id: &str, runtime: tokio::runtime::Handle) -> ObjectCheckpoints {
        ObjectCheckpoints {
            blobs: self.clone(),
            job_id: job_id.to_string(),
            runtime,
        }
    }

    async fn read(&self, key: Key, range: Option<Range<u64>>) -> StoreResult<ObjectStream> {
        let options = GetOptions::new().with_range(range.map(GetRange::Bounded));
        let got = self.store.get_opts(&key, options).await?;
        Ok(got.into_stream().map_err(StoreError::from).boxed())
    }

    /// Streams a local file into the object `key` in parts, hashing it on the way.
    async fn put_file(&self, key: &Key, path: &Path) -> StoreResult<Stored> {
        let mut file = tokio::fs::File::open(path).await.map_err(StoreError::io(path))?;
        let mut writer = BufWriter::with_capacity(self.store.clone(), key.clone(), PART);
        let mut hasher = Sha256::new();
        let mut total = 0u64;
        loop {
            let mut buf = Vec::with_capacity(PART);
            let n = (&mut file)
                .take(PART as u64)
                .read_to_end(&mut buf)
                .await
                .map_err(StoreError::io(path))?;
            if n == 0 {
                break;
            }
            hasher.update(&buf);
            total += n as u64;
            if let Err(e) = writer.put(Bytes::from(buf)).await {
                let _ = writer.abort().await;
                return Err(e.into());
            }
        }
        // Up to one part this is a single put (an empty file too); past it, the multipart upload completes.
        writer.shutdown().await.map_err(StoreError::io(path))?;
        Ok(Stored {
            bytes: total,
            sha256: super::hex(&hasher.finalize()),
        })
    }

    /// Deletes the objects under `prefix` whose remaining key parts satisfy `pick`.
    async fn delete_where(&self, prefix: &Key, pick: impl Fn(&[&str]) -> bool) -> StoreResult<()> {
        let keys: Vec<Key> = self
            .store
            .list(Some(prefix))
            .try_filter_map(|meta| {
                let rest: Vec<String> = meta
                    .location
                    .prefix_match(prefix)
                    .map(|parts| parts.map(|p| p.as_ref().to_string()).collect())
                    .unwrap_or_default();
                let parts: Vec<&str> = rest.iter().map(String::as_str).collect();
                let keep = pick(&parts).then_some(meta.location);
                futures_util::future::ready(Ok(keep))
            })
            .try_collect()
            .await?;
        let mut gone = self
            .store
            .delete_stream(futures_util::stream::iter(keys.into_iter().map(Ok)).boxed());
        while let Some(r) = gone.next().await {
            ignore_missing(r.map(|_| ()))?;
        }
        Ok(())
    }
}

/// The scratch area of the store kept in `data_dir`: in the system's temp folder, one per data folder, so
/// a restart on the same folder empties what a crash left and two servers on two folders never share.
pub fn scratch_for(data_dir: &Path) -> PathBuf {
    let dir = std::fs::canonicalize(data_dir).unwrap_or_else(|_| data_dir.to_path_buf());
    let digest = Sha256::digest(dir.to_string_lossy().as_bytes());
    std::env::temp_dir().join(format!("recmv-scratch-{}", &super::hex(&digest)[..16]))
}

fn ignore_missing(r: Result<(), object_store::Error>) -> StoreResult<()> {
    match r {
        Err(object_store::Error::NotFound { .. }) | Ok(()) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

fn capture_key(sha256: &str, format: &str) -> Key {
    Key::from_iter(["captures".to_string(), format!("{sha256}.{format}")])
}

fn job_prefix(job_id: &str) -> Key {
    Key::from_iter(["jobs", job_id])
}

fn attempt_folder(attempt: i64) -> String {
    format!("attempt-{attempt}")
}

/// An artifact's key; its name may have folders (`canonical/skirt.obj`) but never leaves the attempt.
fn attempt_key(job_id: &str, attempt: i64, name: &str) -> StoreResult<Key> {
    if name.split('/').any(|p| p.is_empty() || p == "." || p == "..") {
        return Err(StoreError::Corrupt(format!("artifact name {name:?}")));
    }
    let mut parts = vec!["jobs".to_string(), job_id.to_string(), attempt_folder(attempt)];
    parts.extend(name.split('/').map(str::to_string));
    Ok(Key::from_iter(parts))
}

fn checkpoint_key(job_id: &str, stage: &str) -> Key {
    Key::from_iter([
        "jobs".to_string(),
        job_id.to_string(),
        "checkpoints".to_string(),
        format!("{stage}.ckpt"),
    ])
}

/// [`CheckpointStore`] over the object store. The pipeline calls it from its own std thread (never a
/// tokio worker), so blocking on the captured runtime handle there is sound and keeps the trait sync.
pub struct ObjectCheckpoints {
    blobs: Arc<Blobs>,
    job_id: String,
    runtime: tokio::runtime::Handle,
}

impl CheckpointStore for ObjectCheckpoints {
    fn load(&self, stage: &str) -> Option<Vec<u8>> {
        let key = checkpoint_key(&self.job_id, stage);
        self.runtime
            .block_on(async { self.blobs.store.get(&key).await?.bytes().await })
            .ok()
            .map(|b| b.to_vec())
    }

    fn save(&self, stage: &str, bytes: &[u8]) -> std::io::Result<()> {
        let key = checkpoint_key(&self.job_id, stage);
        let payload = PutPayload::from(bytes.to_vec());
        // A put is atomic: a crash mid-save leaves the previous checkpoint or none, never half of one.
        self.runtime
            .block_on(self.blobs.store.put(&key, payload))
            .map(|_| ())
            .map_err(std::io::Error::other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::testing::S3Server;

    async fn collect(mut s: ObjectStream) -> Vec<u8> {
        let mut out = Vec::new();
        while let Some(chunk) = s.next().await {
            out.extend_from_slice(&chunk.unwrap());
        }
        out
    }

    fn store(dir: &Path) -> Arc<Blobs> {
        let url = url::Url::from_directory_path(dir).unwrap();
        Arc::new(Blobs::open(&url, &dir.join("scratch-area"), &[]).unwrap())
    }

    /// The store under `prefix` of the test S3 server's bucket.
    fn s3_store(s3: &S3Server, prefix: &str, dir: &Path) -> Arc<Blobs> {
        let url = url::Url::parse(&s3.url(prefix)).unwrap();
        Arc::new(Blobs::open(&url, &dir.join("scratch-area"), &s3.env()).unwrap())
    }

    /// Attempts 1, 2 and 3 of job `j`, each with a one-byte `report.json` holding its number.
    async fn put_three_attempts(blobs: &Blobs) {
        for a in [1, 2, 3] {
            let out = blobs.scratch_dir().unwrap();
            std::fs::write(out.path().join("report.json"), [a as u8]).unwrap();
            blobs
                .put_attempt("j", a, &out, &["report.json".into()])
                .await
                .unwrap();
        }
    }

    /// Every key of the store, sorted.
    async fn keys(blobs: &Blobs) -> Vec<String> {
        let mut keys: Vec<String> = blobs
            .store
            .list(None)
            .map_ok(|m| m.location.to_string())
            .try_collect()
            .await
            .unwrap();
        keys.sort();
        keys
    }

    async fn staged(blobs: &Blobs, bytes: &[u8]) -> ScratchFile {
        let mut s = blobs.stage().await.unwrap();
        s.write(bytes).await.unwrap();
        s.finish().await.unwrap()
    }

    #[tokio::test]
    async fn captures_round_trip_once_and_delete() {
        let dir = tempfile::tempdir().unwrap();
        let blobs = store(dir.path());
        let up = staged(&blobs, b"PK\x03\x04 archive").await;
        assert!(blobs.put_capture(&up, "abc", "zip").await.unwrap());
        assert!(!blobs.put_capture(&up, "abc", "zip").await.unwrap());
        let on_disk = dir.path().join("captures/abc.zip");
        assert_eq!(std::fs::read(&on_disk).unwrap(), b"PK\x03\x04 archive");
        let copy = blobs.capture_copy("abc", "zip").await.unwrap();
        assert!(!copy.path().starts_with(dir.path().join("captures")));
        assert_eq!(std::fs::read(copy.path()).unwrap(), b"PK\x03\x04 archive");
        let (copy_path, up_path) = (copy.path().to_path_buf(), up.path().to_path_buf());
        drop((copy, up));
        assert!(!copy_path.exists() && !up_path.exists());
        blobs.delete_capture("abc", "zip").await.unwrap();
        blobs.delete_capture("abc", "zip").await.unwrap();
        assert!(!on_disk.exists());
    }

    #[tokio::test]
    async fn large_files_go_in_parts_with_their_hash_and_ranges_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let s3 = S3Server::start().unwrap();
        for blobs in [store(dir.path()), s3_store(&s3, "big", dir.path())] {
            large_files_case(&blobs).await;
        }
    }

    async fn large_files_case(blobs: &Arc<Blobs>) {
        let out = blobs.scratch_dir().unwrap();
        // Two and a half parts, so the multipart path is taken.
        let big: Vec<u8> = (0..(PART * 5 / 2) as u32).map(|i| (i % 251) as u8).collect();
        std::fs::create_dir_all(out.path().join("canonical")).unwrap();
        std::fs::write(out.path().join("result.glb"), &big).unwrap();
        std::fs::write(out.path().join("canonical/skirt.obj"), b"").unwrap();
        let names = vec!["result.glb".to_string(), "canonical/skirt.obj".to_string()];
        let stored = blobs.put_attempt("j", 1, &out, &names).await.unwrap();
        assert_eq!(stored[0].bytes, big.len() as u64);
        assert_eq!(stored[0].sha256, super::super::hex(&Sha256::digest(&big)));
        // The sha256 of nothing.
        assert_eq!(
            stored[1],
            Stored {
                bytes: 0,
                sha256: "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855".into()
            }
        );
        assert_eq!(
            blobs.artifact_len("j", 1, "result.glb").await.unwrap(),
            big.len() as u64
        );
        let whole = blobs.open_artifact("j", 1, "result.glb", None).await.unwrap();
        assert_eq!(collect(whole).await, big);
        let part = blobs
            .open_artifact("j", 1, "result.glb", Some(PART as u64 - 3..PART as u64 + 5))
            .await
            .unwrap();
        assert_eq!(collect(part).await, &big[PART - 3..PART + 5]);
        assert!(blobs.open_artifact("j", 1, "../x", None).await.is_err());
        assert!(blobs.artifact_len("j", 2, "result.glb").await.is_err());
    }

    #[tokio::test]
    async fn attempts_are_separate_pruned_and_deleted() {
        let dir = tempfile::tempdir().unwrap();
        let blobs = store(dir.path());
        put_three_attempts(&blobs).await;
        let ckpt = blobs.checkpoints("j", tokio::runtime::Handle::current());
        tokio::task::spawn_blocking(move || ckpt.save("templates", b"t").unwrap())
            .await
            .unwrap();
        let job = dir.path().join("jobs/j");
        blobs.delete_attempt("j", 3).await.unwrap();
        assert!(!job.join("attempt-3").exists() && job.join("attempt-1").exists());
        blobs.prune_job("j", 2).await.unwrap();
        let left: Vec<String> = std::fs::read_dir(&job)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(left, ["attempt-2"]);
        let kept = blobs.open_artifact("j", 2, "report.json", None).await.unwrap();
        assert_eq!(collect(kept).await, [2]);
        blobs.delete_job("j").await.unwrap();
        assert!(!job.exists());
        // Deleting what is not there is no error.
        blobs.delete_job("j").await.unwrap();
        blobs.prune_job("nothing", 1).await.unwrap();
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 1)]
    async fn checkpoints_round_trip_from_a_plain_thread() {
        let dir = tempfile::tempdir().unwrap();
        let blobs = store(dir.path());
        let ckpt = blobs.checkpoints("j", tokio::runtime::Handle::current());
        let loaded = std::thread::spawn(move || {
            assert_eq!(ckpt.load("curves"), None);
            ckpt.save("curves", b"one").unwrap();
            ckpt.save("curves", b"two").unwrap();
            ckpt.load("curves")
        })
        .join()
        .unwrap();
        assert_eq!(loaded.as_deref(), Some(&b"two"[..]));
        assert_eq!(
            std::fs::read(dir.path().join("jobs/j/checkpoints/curves.ckpt")).unwrap(),
            b"two"
        );
    }

    /// On S3 the keys sit under the URL's prefix; captures are stored once, attempts prune to the
    /// published one, checkpoints round-trip from the pipeline's thread, and a deleted job leaves nothing.
    #[tokio::test(flavor = "multi_thread", worker_threads = 1)]
    async fn s3_keeps_the_layout_under_its_prefix() {
        let dir = tempfile::tempdir().unwrap();
        let s3 = S3Server::start().unwrap();
        let blobs = s3_store(&s3, "tenant-a/recmv", dir.path());
        let root = s3_store(&s3, "", dir.path());
        let up = staged(&blobs, b"PK\x03\x04 archive").await;
        assert!(blobs.put_capture(&up, "abc", "zip").await.unwrap());
        assert!(!blobs.put_capture(&up, "abc", "zip").await.unwrap());
        let copy = blobs.capture_copy("abc", "zip").await.unwrap();
        assert_eq!(std::fs::read(copy.path()).unwrap(), b"PK\x03\x04 archive");
        put_three_attempts(&blobs).await;
        let ckpt = blobs.checkpoints("j", tokio::runtime::Handle::current());
        let loaded = std::thread::spawn(move || {
            ckpt.save("templates", b"t").unwrap();
            ckpt.load("templates")
        })
        .join()
        .unwrap();
        assert_eq!(loaded.as_deref(), Some(&b"t"[..]));
        assert_eq!(
            keys(&root).await,
            [
                "tenant-a/recmv/captures/abc.zip",
                "tenant-a/recmv/jobs/j/attempt-1/report.json",
                "tenant-a/recmv/jobs/j/attempt-2/report.json",
                "tenant-a/recmv/jobs/j/attempt-3/report.json",
                "tenant-a/recmv/jobs/j/checkpoints/templates.ckpt",
            ]
        );
        blobs.delete_attempt("j", 3).await.unwrap();
        blobs.prune_job("j", 2).await.unwrap();
        assert_eq!(
            keys(&blobs).await,
            ["captures/abc.zip", "jobs/j/attempt-2/report.json"]
        );
        let kept = blobs.open_artifact("j", 2, "report.json", None).await.unwrap();
        assert_eq!(collect(kept).await, [2]);
        blobs.delete_job("j").await.unwrap();
        blobs.delete_capture("abc", "zip").await.unwrap();
        assert!(keys(&root).await.is_empty());
    }

    #[test]
    fn an_unusable_folder_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain-file");
        std::fs::write(&file, b"x").unwrap();
        let err = Blobs::in_dir(&file.join("data")).err().unwrap().to_string();
        assert!(err.contains("plain-file"), "{err}");
    }

    #[test]
    fn scratch_is_outside_the_data_folder_and_emptied_on_open() {
        let dir = tempfile::tempdir().unwrap();
        let scratch = scratch_for(dir.path());
        assert!(!scratch.starts_with(dir.path()));
        std::fs::create_dir_all(&scratch).unwrap();
        std::fs::write(scratch.join("upload-left-by-a-crash"), b"x").unwrap();
        let _blobs = Blobs::in_dir(dir.path()).unwrap();
        assert!(std::fs::read_dir(&scratch).unwrap().next().is_none());
        let _ = std::fs::remove_dir_all(scratch);
    }
}
