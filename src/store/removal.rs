//! Deleting captures with their stored bytes: the rows in one transaction, then the files nothing refers to,
//! under the capture lock. The API's delete and the retention sweep both come through here.

use std::sync::Arc;

use super::{ArtifactStore, CaptureDeletion, JobStore, StoreResult};

/// Deletes a tenant's capture unless a queued or running job uses it (`idle_only`: unless any job refers
/// to it). Its finished jobs go with it, files and all; its file goes when no other capture shares it.
pub async fn delete_capture(
    store: &dyn JobStore,
    files: &Arc<dyn ArtifactStore>,
    tenant: &str,
    id: &str,
    idle_only: bool,
) -> StoreResult<CaptureDeletion> {
    let _held = files.capture_lock().lock().await;
    let outcome = store.delete_capture(tenant, id, idle_only).await?;
    if let CaptureDeletion::Deleted {
        capture,
        jobs,
        file_unreferenced,
    } = &outcome
    {
        let (files, capture, jobs, unreferenced) =
            (files.clone(), capture.clone(), jobs.clone(), *file_unreferenced);
        let removed = tokio::task::spawn_blocking(move || {
            for job in &jobs {
                files.remove_job(job)?;
            }
            if unreferenced {
                files.remove_capture(&capture.sha256, &capture.format)?;
            }
            Ok::<_, super::StoreError>(())
        })
        .await;
        // The rows are gone either way; a file left behind is garbage that no request can reach.
        match removed {
            Ok(Err(e)) => {
                tracing::warn!(capture = id, error = %e, "removing a deleted capture's files failed")
            }
            Err(e) => tracing::warn!(capture = id, error = %e, "removing a deleted capture's files failed"),
            Ok(Ok(())) => {}
        }
    }
    Ok(outcome)
}

/// Deletes the captures uploaded before `before` that no job refers to (retention; the sweep deletes
/// their jobs first), a batch at a time, and logs what it did.
pub async fn expire_captures(store: &dyn JobStore, files: &Arc<dyn ArtifactStore>, before: i64) {
    let idle = match store.idle_captures_before(before, 100).await {
        Ok(idle) => idle,
        Err(e) => {
            tracing::error!(error = %e, "capture retention sweep failed");
            return;
        }
    };
    for (id, tenant) in idle {
        match delete_capture(store, files, &tenant, &id, true).await {
            Ok(CaptureDeletion::Deleted { .. }) => tracing::info!(capture = %id, "deleted by retention"),
            Ok(_) => {}
            Err(e) => tracing::warn!(capture = %id, error = %e, "capture retention delete failed"),
        }
    }
}
