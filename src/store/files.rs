//! Capture files and job artifacts as plain files under the data folder, one folder per job attempt.
//! Uploads land in tmp/ on the same file system, so accepting one is a rename.

use std::path::{Path, PathBuf};

use super::{ArtifactStore, StoreError, StoreResult};

/// Layout: `captures/<sha256>.<zip|tar.gz>`, `jobs/<id>/attempt-<n>/...`, `jobs/<id>/checkpoints/`, `tmp/`.
pub struct FsArtifacts {
    root: PathBuf,
    capture_lock: tokio::sync::Mutex<()>,
}

impl FsArtifacts {
    pub fn open(root: &Path) -> StoreResult<FsArtifacts> {
        for sub in ["captures", "jobs", "tmp"] {
            let d = root.join(sub);
            std::fs::create_dir_all(&d).map_err(StoreError::io(&d))?;
        }
        let store = FsArtifacts {
            root: root.to_path_buf(),
            capture_lock: tokio::sync::Mutex::new(()),
        };
        // An existing folder may still be unwritable: find out now rather than at the first upload.
        let probe = store.upload_path();
        std::fs::write(&probe, b"").map_err(StoreError::io(&probe))?;
        std::fs::remove_file(&probe).map_err(StoreError::io(&probe))?;
        // Uploads cut off by a crash are garbage: nothing references a file in tmp/.
        let tmp = root.join("tmp");
        if let Ok(entries) = std::fs::read_dir(&tmp) {
            for e in entries.flatten() {
                let _ = std::fs::remove_file(e.path());
            }
        }
        Ok(store)
    }

    fn job_dir(&self, job_id: &str) -> PathBuf {
        self.root.join("jobs").join(job_id)
    }
}

impl ArtifactStore for FsArtifacts {
    fn upload_path(&self) -> PathBuf {
        self.root
            .join("tmp")
            .join(format!("upload-{}", uuid::Uuid::new_v4().simple()))
    }

    fn capture_path(&self, sha256: &str, format: &str) -> PathBuf {
        self.root.join("captures").join(format!("{sha256}.{format}"))
    }

    fn adopt_capture(&self, upload: &Path, sha256: &str, format: &str) -> StoreResult<bool> {
        let dest = self.capture_path(sha256, format);
        if dest.exists() {
            std::fs::remove_file(upload).map_err(StoreError::io(upload))?;
            return Ok(false);
        }
        std::fs::rename(upload, &dest).map_err(StoreError::io(&dest))?;
        Ok(true)
    }

    fn remove_capture(&self, sha256: &str, format: &str) -> StoreResult<()> {
        let path = self.capture_path(sha256, format);
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(StoreError::io(&path)(e)),
            _ => Ok(()),
        }
    }

    fn capture_lock(&self) -> &tokio::sync::Mutex<()> {
        &self.capture_lock
    }

    fn attempt_dir(&self, job_id: &str, attempt: i64) -> PathBuf {
        self.job_dir(job_id).join(format!("attempt-{attempt}"))
    }

    fn checkpoint_dir(&self, job_id: &str) -> PathBuf {
        self.job_dir(job_id).join("checkpoints")
    }

    fn prune_job(&self, job_id: &str, keep: i64) -> StoreResult<()> {
        let dir = self.job_dir(job_id);
        let keep = format!("attempt-{keep}");
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return Ok(());
        };
        for e in entries.flatten() {
            if e.file_name().to_string_lossy() != keep {
                let p = e.path();
                std::fs::remove_dir_all(&p).map_err(StoreError::io(&p))?;
            }
        }
        Ok(())
    }

    fn remove_job(&self, job_id: &str) -> StoreResult<()> {
        let dir = self.job_dir(job_id);
        match std::fs::remove_dir_all(&dir) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(StoreError::io(&dir)(e)),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attempts_are_separate_and_pruned() {
        let dir = tempfile::tempdir().unwrap();
        let store = FsArtifacts::open(dir.path()).unwrap();
        for a in [1, 2] {
            let d = store.attempt_dir("j", a);
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("result.glb"), [a as u8]).unwrap();
        }
        std::fs::create_dir_all(store.checkpoint_dir("j")).unwrap();
        store.prune_job("j", 2).unwrap();
        assert!(!store.attempt_dir("j", 1).exists());
        assert!(!store.checkpoint_dir("j").exists());
        assert_eq!(
            std::fs::read(store.attempt_dir("j", 2).join("result.glb")).unwrap(),
            [2]
        );
        store.remove_job("j").unwrap();
        assert!(!dir.path().join("jobs/j").exists());
        store.remove_job("j").unwrap();
    }

    #[test]
    fn same_content_is_adopted_once() {
        let dir = tempfile::tempdir().unwrap();
        let store = FsArtifacts::open(dir.path()).unwrap();
        let up = store.upload_path();
        std::fs::write(&up, b"x").unwrap();
        assert!(store.adopt_capture(&up, "abc", "zip").unwrap());
        let up2 = store.upload_path();
        std::fs::write(&up2, b"x").unwrap();
        assert!(!store.adopt_capture(&up2, "abc", "zip").unwrap());
        assert!(!up.exists() && !up2.exists());
        assert!(store.capture_path("abc", "zip").exists());
        store.remove_capture("abc", "zip").unwrap();
        assert!(!store.capture_path("abc", "zip").exists());
        store.remove_capture("abc", "zip").unwrap();
    }

    #[test]
    fn an_unusable_folder_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain-file");
        std::fs::write(&file, b"x").unwrap();
        let err = FsArtifacts::open(&file.join("data")).err().unwrap().to_string();
        assert!(err.contains("plain-file"), "{err}");
    }
}
