//! Cross-instance wake-ups on PostgreSQL: LISTEN on the channels that migration 0002's
//! trigger notifies, and turn them into this process's own signals — a job became queued
//! (wake an idle worker now instead of at its next poll) or a job changed (wake the event
//! streams following it, so that a client connected to this instance sees a job computed
//! by another one promptly). Polling stays as the fallback: a lost notification or a
//! dropped listener connection only delays, never loses, anything.

use std::sync::Arc;
use std::time::Duration;

use sqlx::PgPool;
use sqlx::postgres::PgListener;

use super::Service;

/// Listens until the service stops; reconnects after errors.
pub(super) async fn listen(svc: Arc<Service>, pool: PgPool) {
    let mut stop = svc.stopping.subscribe();
    // The channel tag of this schema, as migration 0002's trigger computes it.
    let tag: String = loop {
        match sqlx::query_scalar("SELECT left(md5(current_schema()), 16)")
            .fetch_one(&pool)
            .await
        {
            Ok(s) => break s,
            Err(e) => {
                tracing::warn!(error = %e, "job notifications: cannot read the schema; retrying");
                tokio::select! {
                    _ = stop.changed() => return,
                    () = tokio::time::sleep(Duration::from_secs(1)) => {}
                }
            }
        }
    };
    let work = format!("meshdeploy_work_{tag}");
    let changes = format!("meshdeploy_changes_{tag}");
    loop {
        if *stop.borrow() {
            return;
        }
        let listener = async {
            let mut l = PgListener::connect_with(&pool).await?;
            l.listen_all([work.as_str(), changes.as_str()]).await?;
            Ok::<_, sqlx::Error>(l)
        };
        let mut listener = match listener.await {
            Ok(l) => l,
            Err(e) => {
                tracing::warn!(error = %e, "job notifications: cannot listen; retrying");
                tokio::select! {
                    _ = stop.changed() => return,
                    () = tokio::time::sleep(Duration::from_secs(1)) => {}
                }
                continue;
            }
        };
        tracing::debug!(%work, %changes, "listening for job notifications");
        loop {
            tokio::select! {
                _ = stop.changed() => return,
                n = listener.recv() => match n {
                    Ok(n) if n.channel() == work => svc.work.notify_one(),
                    Ok(n) => {
                        let _ = svc.changes.send(n.payload().to_string());
                    }
                    Err(e) => {
                        tracing::warn!(error = %e, "job notifications: listener failed; reconnecting");
                        break;
                    }
                },
            }
        }
    }
}
