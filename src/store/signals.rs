//! Cross-host announcements on PostgreSQL: the transactions that write events, queue jobs or delete them
//! NOTIFY at commit, and every host LISTENs, turning the notifications into [`Signal`]s for its queue and SSE.

use std::time::Duration;

use sqlx::postgres::PgListener;
use tokio::sync::mpsc;

use super::StoreResult;
use super::sql::Dialect;

/// A job was queued, new or again; the payload is its id.
pub const QUEUE: &str = "recmv_queue";
/// A job has new events; the payload is its id.
pub const EVENTS: &str = "recmv_events";
/// A job was deleted; the payload is its id.
pub const DELETED: &str = "recmv_deleted";

/// What another host (or this one) did. Like the in-process notices, a signal says "look again", never
/// what happened: the tables stay the one ordered source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Signal {
    Queued {
        job_id: String,
    },
    Events {
        job_id: String,
    },
    Deleted {
        job_id: String,
    },
    /// The listener lost its connection and has it back: what was announced meanwhile is gone, so
    /// everything is to be looked at again.
    Reconnected,
}

/// Queues a notification in the current transaction (sent at its commit) or, on a pool, at once.
pub(crate) async fn notify<'e, E>(executor: E, channel: &str, payload: &str) -> StoreResult<()>
where
    E: sqlx::Executor<'e, Database = sqlx::Any>,
{
    // `pg_notify` returns void, which `Any` cannot read back; its text (empty) it can.
    sqlx::query(Dialect::Postgres.sql("SELECT pg_notify(?, ?)::text"))
        .bind(channel.to_string())
        .bind(payload.to_string())
        .execute(executor)
        .await?;
    Ok(())
}

/// Listens on the store's channels from a connection of its own, for as long as the receiver is kept.
pub(crate) async fn listen(url: &str) -> StoreResult<mpsc::Receiver<Signal>> {
    let mut listener = PgListener::connect(url).await?;
    listener.listen_all([QUEUE, EVENTS, DELETED]).await?;
    let (tx, rx) = mpsc::channel(1024);
    tokio::spawn(async move {
        loop {
            let signal = match listener.try_recv().await {
                Ok(Some(n)) => match n.channel() {
                    QUEUE => Signal::Queued {
                        job_id: n.payload().to_string(),
                    },
                    EVENTS => Signal::Events {
                        job_id: n.payload().to_string(),
                    },
                    DELETED => Signal::Deleted {
                        job_id: n.payload().to_string(),
                    },
                    _ => continue,
                },
                // `try_recv` reconnected (eagerly) and listens again on the same channels.
                Ok(None) => Signal::Reconnected,
                Err(e) => {
                    tracing::warn!(error = %e, "listening for other hosts' notifications failed; retrying");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    Signal::Reconnected
                }
            };
            if tx.send(signal).await.is_err() {
                return;
            }
        }
    });
    Ok(rx)
}
