//! Deleting captures with their stored bytes: the rows in one transaction, then the objects nothing refers to,
//! under the capture lock. The API's delete and the retention sweep both come through here.

use std::sync::Arc;

use super::{Blobs, CaptureDeletion, JobStore, StoreResult};

/// Deletes a tenant's capture unless a queued or running job uses it (`idle_only`: unless any job refers
/// to it). Its finished jobs go with it, objects and all; its bytes go when no other capture shares them.
pub async fn delete_capture(
    store: &dyn JobStore,
    files: &Arc<Blobs>,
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
        let removed = remove_objects(files, capture, jobs, *file_unreferenced).await;
        // The rows are gone either way; an object left behind is garbage that no request can reach.
        if let Err(e) = removed {
            tracing::warn!(capture = id, error = %e, "removing a deleted capture's objects failed");
        }
    }
    Ok(outcome)
}

async fn remove_objects(
    files: &Blobs,
    capture: &super::CaptureRecord,
    jobs: &[String],
    unreferenced: bool,
) -> StoreResult<()> {
    for job in jobs {
        files.delete_job(job).await?;
    }
    if unreferenced {
        files.delete_capture(&capture.sha256, &capture.format).await?;
    }
    Ok(())
}

/// Deletes the captures uploaded before `before` that no job refers to (retention; the sweep deletes
/// their jobs first), a batch at a time, and logs what it did.
pub async fn expire_captures(store: &dyn JobStore, files: &Arc<Blobs>, before: i64) {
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
