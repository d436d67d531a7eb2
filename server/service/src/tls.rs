//! Optional TLS (rustls with ring): the acceptor each HTTP connection's task handshakes
//! with (`server.rs`, within the header-read timeout, off the accept loop). gRPC uses
//! tonic's own rustls support with the same certificate and key.

use std::path::Path;
use std::sync::Arc;

use tokio_rustls::rustls;
use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};

use crate::error::{Result, ServiceError};

/// A PEM certificate chain and private key, read and checked at start.
#[derive(Debug, Clone)]
pub struct TlsFiles {
    /// Certificate chain, PEM.
    pub cert_pem: Vec<u8>,
    /// Private key, PEM.
    pub key_pem: Vec<u8>,
    config: Arc<rustls::ServerConfig>,
}

impl TlsFiles {
    /// Reads and validates the pair.
    ///
    /// # Errors
    /// [`ServiceError::Config`] naming the file that is unreadable or not PEM.
    pub fn load(cert: &Path, key: &Path) -> Result<TlsFiles> {
        let read = |p: &Path, what: &str| {
            std::fs::read(p).map_err(|e| {
                ServiceError::Config(format!("cannot read the TLS {what} {}: {e}", p.display()))
            })
        };
        let cert_pem = read(cert, "certificate")?;
        let key_pem = read(key, "key")?;
        let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_slice_iter(&cert_pem)
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| {
                ServiceError::Config(format!("TLS certificate {}: {e}", cert.display()))
            })?;
        if certs.is_empty() {
            return Err(ServiceError::Config(format!(
                "TLS certificate {} holds no PEM certificate",
                cert.display()
            )));
        }
        let pkey = PrivateKeyDer::from_pem_slice(&key_pem)
            .map_err(|e| ServiceError::Config(format!("TLS key {}: {e}", key.display())))?;
        // ring, as tonic's `tls-ring`: aws-lc-rs would need a CMake C build on every
        // machine. rustls 0.23.48 deprecates ring's provider for lacking post-quantum key
        // exchange; the classical suites it offers are still rustls' safe defaults.
        #[allow(deprecated)]
        let provider = rustls::crypto::ring::default_provider();
        let mut config = rustls::ServerConfig::builder_with_provider(Arc::new(provider))
            .with_safe_default_protocol_versions()
            .map_err(|e| ServiceError::Config(format!("TLS: {e}")))?
            .with_no_client_auth()
            .with_single_cert(certs, pkey)
            .map_err(|e| {
                ServiceError::Config(format!("TLS certificate and key do not match: {e}"))
            })?;
        config.alpn_protocols = vec![b"http/1.1".to_vec()];
        Ok(TlsFiles {
            cert_pem,
            key_pem,
            config: Arc::new(config),
        })
    }

    /// The HTTP listener's acceptor.
    pub fn acceptor(&self) -> tokio_rustls::TlsAcceptor {
        tokio_rustls::TlsAcceptor::from(self.config.clone())
    }
}
