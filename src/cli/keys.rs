//! `meshdeploy keys`: the API keys of a server's store (`--database`, as `serve` takes it).
//! `create` prints the new key's token once (the store keeps only its SHA-256); `list`
//! shows every key without its token; `revoke` ends a key.

use clap::{Args, Subcommand};

use meshdeploy_service::auth::{self, ApiKey};
use meshdeploy_service::service::now_ms;
use meshdeploy_service::store;

use super::CliError;

#[derive(Debug, Clone, Args)]
pub struct KeysArgs {
    /// The server's database: `sqlite:PATH`, a file path, or `postgres://...`.
    #[arg(
        long,
        env = "MESHDEPLOY_DATABASE",
        default_value = "sqlite:meshdeploy.db",
        global = true
    )]
    pub database: String,
    #[command(subcommand)]
    pub command: KeysCommand,
}

#[derive(Debug, Clone, Subcommand)]
pub enum KeysCommand {
    /// Create a key and print its token (shown this once).
    Create {
        /// The tenant whose jobs the key reaches: letters, digits, '-', '_', '.'.
        #[arg(long)]
        tenant: String,
        /// What the key may do, comma-separated: submit, read, admin.
        #[arg(long, default_value = "submit,read")]
        scope: String,
        /// The key's own request rate [requests/s] [default: the server's --key-rate].
        #[arg(long)]
        rate: Option<f64>,
        /// The key's own limit of queued plus running jobs [default: the server's
        /// --key-queue].
        #[arg(long)]
        queue: Option<i64>,
    },
    /// List the keys (id, tenant, scopes, created, revoked, own rate and queue quotas; `-`
    /// for none), never their tokens.
    List,
    /// Revoke a key by its id.
    Revoke {
        /// The key's id (the part after `mdk_` in its token).
        id: String,
    },
}

fn time(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let days = secs.div_euclid(86_400);
    let (h, m, s) = (
        secs.rem_euclid(86_400) / 3600,
        secs.rem_euclid(3600) / 60,
        secs.rem_euclid(60),
    );
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{h:02}:{m:02}:{s:02}Z")
}

fn row(key: &ApiKey) -> String {
    format!(
        "{}\t{}\t{}\t{}\t{}\t{}\t{}",
        key.id,
        key.tenant,
        key.scopes_text(),
        time(key.created_at),
        key.revoked_at.map_or_else(|| "-".to_string(), time),
        key.rate_limit
            .map_or_else(|| "-".to_string(), |r| r.to_string()),
        key.queue_limit
            .map_or_else(|| "-".to_string(), |q| q.to_string())
    )
}

async fn keys(args: &KeysArgs) -> Result<(), CliError> {
    let open = |e: store::StoreError| CliError::Failure(format!("opening {}: {e}", args.database));
    let store = store::connect(&args.database).await.map_err(open)?;
    let failed = |e: store::StoreError| CliError::Failure(e.to_string());
    match &args.command {
        KeysCommand::Create {
            tenant,
            scope,
            rate,
            queue,
        } => {
            let scopes = auth::parse_scopes(scope).map_err(|e| CliError::Input(e.to_string()))?;
            let own = auth::Quotas {
                rate: *rate,
                queue: *queue,
            };
            let (key, token, hash) = auth::generate(tenant, scopes, own, now_ms())
                .map_err(|e| CliError::Input(format!("--{e}")))?;
            store.insert_key(&key, &hash).await.map_err(failed)?;
            eprintln!(
                "key {} for tenant {} ({}); its token, shown this once:",
                key.id,
                key.tenant,
                key.scopes_text()
            );
            println!("{token}");
        }
        KeysCommand::List => {
            println!("id\ttenant\tscopes\tcreated\trevoked\trate\tqueue");
            for key in store.list_keys().await.map_err(failed)? {
                println!("{}", row(&key));
            }
        }
        KeysCommand::Revoke { id } => {
            if !store.revoke_key(id, now_ms()).await.map_err(failed)? {
                return Err(CliError::Input(format!(
                    "id: no key {id:?} that is not revoked already (see `meshdeploy keys list`)"
                )));
            }
            eprintln!("key {id} revoked");
        }
    }
    Ok(())
}

/// Runs a `keys` command.
pub fn run(args: &KeysArgs) -> Result<(), CliError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Failure(format!("cannot start the async runtime: {e}")))?;
    rt.block_on(keys(args))
}

#[cfg(test)]
mod tests {
    #[test]
    fn times_are_utc_dates() {
        assert_eq!(super::time(0), "1970-01-01T00:00:00Z");
        assert_eq!(super::time(951_782_400_000), "2000-02-29T00:00:00Z");
        assert_eq!(super::time(1_797_560_722_821), "2026-12-18T02:25:22Z");
    }
}
