//! Assembly of a running server: the store, the service with its workers, the HTTP
//! listener (REST) and the gRPC listener, both TLS-only when configured with a
//! [`TlsConfig`], and their orderly shutdown. `meshdeploy serve` and the integration tests
//! both start servers through [`start`].

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::auth::{AuthMode, Authenticator, Quotas};
use crate::service::{Engine, Service, ServiceConfig};
use crate::tls::{TlsConfig, TlsListener};

/// What to start.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// HTTP (REST) listen address; port 0 picks a free port.
    pub http: SocketAddr,
    /// gRPC listen address; port 0 picks a free port.
    pub grpc: SocketAddr,
    /// `postgres://...`, `sqlite:PATH` or a file path.
    pub database: String,
    /// Request body limit (HTTP) and message size limit (gRPC) [bytes].
    pub body_limit: usize,
    pub service: ServiceConfig,
    /// Whether requests need API keys.
    pub auth: AuthMode,
    /// Each key's request rate and queue quota, unless the key has its own.
    pub quotas: Quotas,
    /// The certificate and key both listeners speak TLS with; `None` for plain HTTP and
    /// gRPC.
    pub tls: Option<TlsConfig>,
}

/// A started server.
pub struct RunningServer {
    pub http_addr: SocketAddr,
    pub grpc_addr: SocketAddr,
    pub service: Arc<Service>,
    /// Both listeners speak TLS.
    pub tls: bool,
    stop: watch::Sender<bool>,
    http_task: JoinHandle<std::io::Result<()>>,
    grpc_task: JoinHandle<Result<(), tonic::transport::Error>>,
    health: tonic_health::server::HealthReporter,
}

/// Opens the store (migrating it), starts the workers and both listeners.
pub async fn start<E: Engine>(
    config: ServerConfig,
    engine: Arc<E>,
) -> Result<RunningServer, String> {
    let mut grpc_server = tonic::transport::Server::builder();
    let rest_tls = match &config.tls {
        Some(tls) => {
            crate::tls::install_crypto_provider();
            grpc_server = grpc_server
                .tls_config(tls.grpc())
                .map_err(|e| format!("TLS of the gRPC listener: {e}"))?;
            Some(tls.rest()?)
        }
        None => None,
    };
    let store = crate::store::connect(&config.database)
        .await
        .map_err(|e| format!("opening the database {}: {e}", config.database))?;
    let service = Service::start(store, engine, config.service.clone())
        .await
        .map_err(|e| e.to_string())?;
    let http = TcpListener::bind(config.http)
        .await
        .map_err(|e| format!("listening on {} (HTTP): {e}", config.http))?;
    let grpc = TcpListener::bind(config.grpc)
        .await
        .map_err(|e| format!("listening on {} (gRPC): {e}", config.grpc))?;
    let http_addr = http.local_addr().map_err(|e| e.to_string())?;
    let grpc_addr = grpc.local_addr().map_err(|e| e.to_string())?;
    let (stop, _) = watch::channel(false);

    let auth = Arc::new(Authenticator::new(
        config.auth,
        Arc::clone(service.store()),
        config.quotas,
    ));
    let router =
        crate::api::rest::router(Arc::clone(&service), config.body_limit, Arc::clone(&auth));
    let mut rx = stop.subscribe();
    let stopped = async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let http_task = match rest_tls {
        Some(tls) => {
            let listener = TlsListener::new(http, tls).map_err(|e| e.to_string())?;
            tokio::spawn(async move {
                axum::serve(listener, router)
                    .with_graceful_shutdown(stopped)
                    .await
            })
        }
        None => tokio::spawn(async move {
            axum::serve(http, router)
                .with_graceful_shutdown(stopped)
                .await
        }),
    };

    let (routes, health) =
        crate::api::grpc::routes(Arc::clone(&service), config.body_limit).await?;
    let mut rx = stop.subscribe();
    let grpc_task = tokio::spawn(async move {
        grpc_server
            .layer(crate::api::grpc::AuthLayer(auth))
            .add_routes(routes)
            .serve_with_incoming_shutdown(
                tokio_stream::wrappers::TcpListenerStream::new(grpc),
                async move {
                    let _ = rx.wait_for(|s| *s).await;
                },
            )
            .await
    });
    tracing::info!(%http_addr, %grpc_addr, database = %config.database,
        workers = config.service.workers, auth = ?config.auth, tls = config.tls.is_some(),
        "meshdeploy serving");
    Ok(RunningServer {
        http_addr,
        grpc_addr,
        service,
        tls: config.tls.is_some(),
        stop,
        http_task,
        grpc_task,
        health,
    })
}

impl RunningServer {
    fn scheme(&self) -> &'static str {
        if self.tls { "https" } else { "http" }
    }

    /// Base URL of the REST API, `http://ADDR` (`https://ADDR` with TLS).
    pub fn http_url(&self) -> String {
        format!("{}://{}", self.scheme(), self.http_addr)
    }

    /// Base URL of the gRPC API, `http://ADDR` (`https://ADDR` with TLS).
    pub fn grpc_url(&self) -> String {
        format!("{}://{}", self.scheme(), self.grpc_addr)
    }

    /// Graceful shutdown: readiness and health go to "not serving", submissions are
    /// refused, running jobs are checkpointed back to the queue, workers stop, then the
    /// listeners close (open streams end; in-flight requests get up to 10 s).
    pub async fn shutdown(self) {
        self.health
            .set_not_serving::<crate::api::grpc::pb::meshdeploy_server::MeshdeployServer<crate::api::grpc::GrpcApi>>()
            .await;
        self.service.shutdown().await;
        self.stop.send_replace(true);
        // A server whose connections outlast the grace period is aborted: its listener
        // and connections close with it, so a stopped server never accepts again.
        let grace = Duration::from_secs(10);
        close("HTTP", self.http_task, grace).await;
        close("gRPC", self.grpc_task, grace).await;
        tracing::info!("meshdeploy stopped");
    }
}

/// Waits up to `grace` for a listener's task to end, then aborts it.
async fn close<T>(name: &str, mut task: JoinHandle<T>, grace: Duration) {
    if tokio::time::timeout(grace, &mut task).await.is_err() {
        tracing::warn!("{name} connections still open after the grace period: closed");
        task.abort();
        let _ = task.await;
    }
}
