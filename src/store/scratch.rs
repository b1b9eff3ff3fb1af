//! Local scratch files and folders the object store hands out where a caller needs a path (the capture
//! loader, the artifact writer, an upload being received); each is removed when its handle drops.

use std::path::{Path, PathBuf};

use tokio::io::AsyncWriteExt;

use super::{StoreError, StoreResult};

/// A scratch file, deleted on drop. Lives outside the stored objects, so a path to it is safe to hand out.
#[derive(Debug)]
pub struct ScratchFile {
    path: PathBuf,
}

impl ScratchFile {
    pub(super) fn new(path: PathBuf) -> ScratchFile {
        ScratchFile { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for ScratchFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// A scratch folder, deleted with its contents on drop.
#[derive(Debug)]
pub struct ScratchDir {
    path: PathBuf,
}

impl ScratchDir {
    pub(super) fn create(path: PathBuf) -> StoreResult<ScratchDir> {
        std::fs::create_dir_all(&path).map_err(StoreError::io(&path))?;
        Ok(ScratchDir { path })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// An upload being received into a scratch file, chunk by chunk; `finish` makes it durable and readable.
pub struct Staging {
    file: tokio::fs::File,
    target: ScratchFile,
}

impl Staging {
    pub(super) async fn create(target: ScratchFile) -> StoreResult<Staging> {
        let file = tokio::fs::File::create(target.path())
            .await
            .map_err(StoreError::io(target.path()))?;
        Ok(Staging { file, target })
    }

    pub async fn write(&mut self, chunk: &[u8]) -> StoreResult<()> {
        self.file
            .write_all(chunk)
            .await
            .map_err(StoreError::io(self.target.path()))
    }

    pub async fn finish(mut self) -> StoreResult<ScratchFile> {
        self.file
            .flush()
            .await
            .map_err(StoreError::io(self.target.path()))?;
        Ok(self.target)
    }
}
