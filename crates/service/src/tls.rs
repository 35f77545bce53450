//! TLS of the server and of the clients: rustls with the ring crypto provider throughout.
//!
//! A server given a [`TlsConfig`] (`meshdeploy serve --tls-cert FILE --tls-key FILE`)
//! speaks TLS only, on both ports: the REST listener through [`TlsListener`] (tokio-rustls,
//! ALPN `http/1.1`), the gRPC listener through tonic's own TLS (ALPN `h2`). Clients of
//! `https://` URLs trust the system's root certificates, or with a [`CaCert`]
//! (`--ca-cert FILE`) that file's certificates only, which is how a self-signed server
//! certificate is trusted.

use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use rustls::pki_types::pem::{self, PemObject};
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tokio_rustls::TlsAcceptor;
use tokio_rustls::server::TlsStream;

/// Longest a client may take to complete the TLS handshake before its connection is
/// dropped.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// Handshakes completed but not yet taken by the HTTP server.
const ACCEPTED_BACKLOG: usize = 64;

/// Installs ring as the process's default rustls crypto provider, unless one is installed
/// already. The server and the clients call it; a program that builds its own
/// `reqwest::Client` for [`crate::client::RestClient::with_http`] calls it first, since
/// that client's TLS takes the process default.
pub fn install_crypto_provider() {
    if rustls::crypto::CryptoProvider::get_default().is_none() {
        // Another thread may have installed one in between; either is ring.
        let _ = provider().install_default();
    }
}

/// The one crypto provider of the server and the clients: ring, as tonic's `tls-ring`.
/// rustls marks it deprecated because it offers no post-quantum key exchange; its key
/// exchanges are X25519, P-256 and P-384, over TLS 1.3 and 1.2.
#[allow(deprecated, reason = "ring is the chosen provider; see above")]
fn provider() -> rustls::crypto::CryptoProvider {
    rustls::crypto::ring::default_provider()
}

/// The certificates of a PEM text: an error naming `path` when it cannot be parsed or
/// holds none.
fn certificates(pem_text: &[u8], path: &Path) -> Result<Vec<CertificateDer<'static>>, String> {
    let certs = CertificateDer::pem_slice_iter(pem_text)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("{}: not a PEM certificate file: {e}", path.display()))?;
    if certs.is_empty() {
        return Err(format!(
            "{}: holds no PEM certificate (-----BEGIN CERTIFICATE-----)",
            path.display()
        ));
    }
    Ok(certs)
}

/// The private key of a PEM text (PKCS#8, PKCS#1 or SEC1): an error naming `path` when
/// it holds none.
fn private_key(pem_text: &[u8], path: &Path) -> Result<PrivateKeyDer<'static>, String> {
    PrivateKeyDer::from_pem_slice(pem_text).map_err(|e| match e {
        pem::Error::NoItemsFound => format!(
            "{}: holds no PEM private key (-----BEGIN PRIVATE KEY-----)",
            path.display()
        ),
        e => format!("{}: not a PEM private key file: {e}", path.display()),
    })
}

fn read(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))
}

/// The server's certificate chain and private key (PEM), checked to belong together.
#[derive(Clone)]
pub struct TlsConfig {
    cert_path: PathBuf,
    key_path: PathBuf,
    cert_pem: Vec<u8>,
    key_pem: Vec<u8>,
}

impl fmt::Debug for TlsConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TlsConfig")
            .field("cert", &self.cert_path)
            .field("key", &self.key_path)
            .finish_non_exhaustive()
    }
}

impl TlsConfig {
    /// Reads the certificate chain (leaf first) and the private key from PEM files.
    /// The error names the file that cannot be read, holds no certificate or no key, or
    /// whose key does not match the certificate.
    pub fn from_files(cert: &Path, key: &Path) -> Result<Self, String> {
        Self::from_pem(cert, read(cert)?, key, read(key)?)
    }

    /// A configuration of PEM texts; `cert_path` and `key_path` name them in errors.
    pub fn from_pem(
        cert_path: &Path,
        cert_pem: Vec<u8>,
        key_path: &Path,
        key_pem: Vec<u8>,
    ) -> Result<Self, String> {
        let config = Self {
            cert_path: cert_path.to_path_buf(),
            key_path: key_path.to_path_buf(),
            cert_pem,
            key_pem,
        };
        config.rustls(Vec::new())?;
        Ok(config)
    }

    /// The certificate file.
    pub fn cert_path(&self) -> &Path {
        &self.cert_path
    }

    /// The private key file.
    pub fn key_path(&self) -> &Path {
        &self.key_path
    }

    /// A rustls server configuration offering `alpn` (most preferred first).
    fn rustls(&self, alpn: Vec<Vec<u8>>) -> Result<rustls::ServerConfig, String> {
        let certs = certificates(&self.cert_pem, &self.cert_path)?;
        let key = private_key(&self.key_pem, &self.key_path)?;
        let mut config = rustls::ServerConfig::builder_with_provider(Arc::new(provider()))
            .with_safe_default_protocol_versions()
            .map_err(|e| format!("TLS: {e}"))?
            .with_no_client_auth()
            .with_single_cert(certs, key)
            .map_err(|e| {
                format!(
                    "{} with {}: {e}",
                    self.key_path.display(),
                    self.cert_path.display()
                )
            })?;
        config.alpn_protocols = alpn;
        Ok(config)
    }

    /// The TLS of the gRPC listener (tonic; ALPN `h2`).
    pub(crate) fn grpc(&self) -> tonic::transport::ServerTlsConfig {
        tonic::transport::ServerTlsConfig::new()
            .identity(tonic::transport::Identity::from_pem(
                &self.cert_pem,
                &self.key_pem,
            ))
            .timeout(HANDSHAKE_TIMEOUT)
    }

    /// The TLS of the REST listener (ALPN `http/1.1`), for [`TlsListener::new`].
    pub(crate) fn rest(&self) -> Result<TlsAcceptor, String> {
        let config = self.rustls(vec![b"http/1.1".to_vec()])?;
        Ok(TlsAcceptor::from(Arc::new(config)))
    }
}

/// A listener of TLS connections for `axum::serve`: a task accepts TCP connections and
/// completes each handshake on a task of its own (within [`HANDSHAKE_TIMEOUT`]), so that
/// a slow or failed handshake holds up no other connection; connections whose handshake
/// fails are dropped. Dropping the listener stops accepting and drops the handshakes in
/// progress.
pub struct TlsListener {
    local_addr: SocketAddr,
    accepted: mpsc::Receiver<(TlsStream<TcpStream>, SocketAddr)>,
    acceptor: tokio::task::JoinHandle<()>,
}

impl TlsListener {
    /// Accepts TLS connections on `tcp` (a task on the current runtime).
    pub(crate) fn new(tcp: TcpListener, tls: TlsAcceptor) -> std::io::Result<Self> {
        let local_addr = tcp.local_addr()?;
        let (tx, accepted) = mpsc::channel(ACCEPTED_BACKLOG);
        let acceptor = tokio::spawn(accept_loop(tcp, tls, tx));
        Ok(Self {
            local_addr,
            accepted,
            acceptor,
        })
    }
}

impl Drop for TlsListener {
    fn drop(&mut self) {
        self.acceptor.abort();
    }
}

async fn accept_loop(
    tcp: TcpListener,
    tls: TlsAcceptor,
    tx: mpsc::Sender<(TlsStream<TcpStream>, SocketAddr)>,
) {
    let mut handshakes = JoinSet::new();
    loop {
        let (stream, peer) = tokio::select! {
            accepted = tcp.accept() => match accepted {
                Ok(connection) => connection,
                Err(e) => {
                    accept_error(e).await;
                    continue;
                }
            },
            Some(_) = handshakes.join_next() => continue,
            _ = tx.closed() => return,
        };
        let tls = tls.clone();
        let tx = tx.clone();
        handshakes.spawn(async move {
            match tokio::time::timeout(HANDSHAKE_TIMEOUT, tls.accept(stream)).await {
                Ok(Ok(stream)) => {
                    let _ = tx.send((stream, peer)).await;
                }
                Ok(Err(e)) => tracing::debug!(%peer, error = %e, "TLS handshake failed"),
                Err(_) => tracing::debug!(%peer, "TLS handshake timed out"),
            }
        });
    }
}

/// After a failed accept: connection errors concern that connection only; others (out
/// of file descriptors) call for a pause before the next accept.
async fn accept_error(e: std::io::Error) {
    use std::io::ErrorKind::{ConnectionAborted, ConnectionRefused, ConnectionReset};
    if matches!(
        e.kind(),
        ConnectionRefused | ConnectionAborted | ConnectionReset
    ) {
        return;
    }
    tracing::error!(error = %e, "accepting a connection (HTTP)");
    tokio::time::sleep(Duration::from_secs(1)).await;
}

impl axum::serve::Listener for TlsListener {
    type Io = TlsStream<TcpStream>;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        match self.accepted.recv().await {
            Some(connection) => connection,
            // The accept task holds the sender until the listener is dropped, so this
            // does not end; it waits for ever like an idle listener.
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        Ok(self.local_addr)
    }
}

/// Certificates a client trusts for `https://` servers in place of the system's roots:
/// a self-signed server certificate, or the CA that signed it (PEM).
#[derive(Clone)]
pub struct CaCert {
    path: PathBuf,
    pem: Vec<u8>,
}

impl fmt::Debug for CaCert {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CaCert").field("path", &self.path).finish()
    }
}

impl CaCert {
    /// Reads a PEM file of one or more certificates; the error names the file when it
    /// cannot be read or holds no certificate.
    pub fn read(path: &Path) -> Result<Self, String> {
        Self::from_pem(path, read(path)?)
    }

    /// Certificates of a PEM text; `path` names it in errors.
    pub fn from_pem(path: &Path, pem: Vec<u8>) -> Result<Self, String> {
        certificates(&pem, path)?;
        Ok(Self {
            path: path.to_path_buf(),
            pem,
        })
    }

    /// The file the certificates came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The certificates, PEM.
    pub fn pem(&self) -> &[u8] {
        &self.pem
    }
}
