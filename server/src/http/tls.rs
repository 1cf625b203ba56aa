//! TLS on the listener, with rustls: HTTPS for the API and the dashboard,
//! WSS for the agents' link and the dashboards' live socket, on the same
//! port and under the same connection cap and timeouts as cleartext.
//!
//! The certificate chain and its key come from two PEM files
//! ([`TlsFiles`]). [`load`] checks that they parse and that the key is the
//! certificate's, naming the file at fault, so a bad pair is refused at
//! start. [`Certificates`] holds the pair the listener presents; it is
//! swapped whole when the files are re-read ([`watch`]: on `SIGHUP`, and
//! when either file's modification time or size changes), so a renewal
//! needs no restart: connections already open keep the session they
//! negotiated, new ones get the new certificate. A pair that fails to load
//! then (a renewal half written, say) is logged and the old one kept.

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use rustls::server::{ClientHello, ResolvesServerCert};
use rustls::sign::CertifiedKey;
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::{Duration, SystemTime};

/// A request extension: the request came over this listener's TLS.
#[derive(Debug, Clone, Copy)]
pub struct OverTls;

/// The PEM files of the server's certificate chain and its private key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// The certificate, then its intermediates.
    pub cert: PathBuf,
    /// The private key (PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
}

/// Why a certificate pair cannot be used; each names its file.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("TLS certificate {0}: cannot read it: {1}")]
    ReadCert(PathBuf, String),
    #[error("TLS key {0}: cannot read it: {1}")]
    ReadKey(PathBuf, String),
    #[error("TLS certificate {0}: no PEM certificate in it (expected `-----BEGIN CERTIFICATE-----`)")]
    NoCert(PathBuf),
    #[error("TLS key {0}: no PEM private key in it (expected `-----BEGIN PRIVATE KEY-----` or an RSA/EC key)")]
    NoKey(PathBuf),
    #[error("TLS key {0}: unsupported key: {1}")]
    Key(PathBuf, String),
    #[error("TLS key {key} is not the key of the certificate in {cert}")]
    Mismatch { cert: PathBuf, key: PathBuf },
}

/// The crypto provider: the agent's (ring), one choice for both ends.
pub use aros_agent::agent::tls::provider;

/// Reads and checks the pair.
pub fn load(files: &TlsFiles) -> Result<Arc<CertifiedKey>, TlsError> {
    let pem = std::fs::read(&files.cert).map_err(|e| TlsError::ReadCert(files.cert.clone(), e.to_string()))?;
    let certs = aros_agent::agent::tls::pem_certificates(&pem);
    if certs.is_empty() {
        return Err(TlsError::NoCert(files.cert.clone()));
    }
    let pem = std::fs::read(&files.key).map_err(|e| TlsError::ReadKey(files.key.clone(), e.to_string()))?;
    let key = PrivateKeyDer::from_pem_slice(&pem).map_err(|_| TlsError::NoKey(files.key.clone()))?;
    let signer = provider().key_provider.load_private_key(key).map_err(|e| TlsError::Key(files.key.clone(), e.to_string()))?;
    let pair = CertifiedKey::new(certs, signer);
    pair.keys_match().map_err(|_| TlsError::Mismatch { cert: files.cert.clone(), key: files.key.clone() })?;
    Ok(Arc::new(pair))
}

/// The pair the listener presents, replaced whole on a reload.
#[derive(Debug)]
pub struct Certificates {
    files: TlsFiles,
    current: RwLock<Arc<CertifiedKey>>,
}

impl Certificates {
    /// Loads the pair; an error names the file at fault.
    pub fn open(files: TlsFiles) -> Result<Arc<Self>, TlsError> {
        let current = RwLock::new(load(&files)?);
        Ok(Arc::new(Self { files, current }))
    }

    /// Re-reads the files; on an error the pair in use stays.
    pub fn reload(&self) -> Result<(), TlsError> {
        let pair = load(&self.files)?;
        *self.current.write().expect("certificate lock") = pair;
        Ok(())
    }

    /// The end-entity certificate in use (DER), for tests and logs.
    pub fn leaf(&self) -> CertificateDer<'static> {
        self.current.read().expect("certificate lock").cert[0].clone()
    }

    /// The server's TLS configuration over this store: TLS 1.2 and 1.3,
    /// ALPN `h2` then `http/1.1` (browsers open WebSockets on an HTTP/1.1
    /// connection of their own).
    pub fn server_config(self: &Arc<Self>) -> Arc<rustls::ServerConfig> {
        let mut config = rustls::ServerConfig::builder_with_provider(provider())
            .with_safe_default_protocol_versions()
            .expect("ring supports the default protocol versions")
            .with_no_client_auth()
            .with_cert_resolver(self.clone());
        config.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
        Arc::new(config)
    }
}

impl ResolvesServerCert for Certificates {
    fn resolve(&self, _hello: ClientHello<'_>) -> Option<Arc<CertifiedKey>> {
        Some(self.current.read().expect("certificate lock").clone())
    }
}

/// How often [`watch`] looks at the files.
pub const POLL: Duration = Duration::from_secs(2);

/// What a file looks like to the watcher: its modification time and size.
fn stamp(path: &Path) -> Option<(SystemTime, u64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len()))
}

/// Re-reads the pair on `SIGHUP` and when either file changes, until the
/// task is dropped. Runs on the current runtime.
pub async fn watch(certs: Arc<Certificates>) {
    let mut hangup = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup()).ok();
    let stamps = |c: &Certificates| (stamp(&c.files.cert), stamp(&c.files.key));
    let mut seen = stamps(&certs);
    let mut tick = tokio::time::interval(POLL);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        let cause = tokio::select! {
            _ = async { match hangup.as_mut() { Some(h) => { h.recv().await; } None => std::future::pending().await } } => "SIGHUP",
            _ = tick.tick() => {
                let now = stamps(&certs);
                if now == seen {
                    continue;
                }
                seen = now;
                "the files changed"
            }
        };
        match certs.reload() {
            Ok(()) => tracing::info!(cert = %certs.files.cert.display(), cause, "TLS certificate reloaded"),
            Err(e) => tracing::error!(error = %e, cause, "TLS certificate not reloaded; the one in use stays"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(dir: &Path, name: &str) -> TlsFiles {
        let key = rcgen::KeyPair::generate().unwrap();
        let cert = rcgen::CertificateParams::new(vec!["localhost".into()]).unwrap().self_signed(&key).unwrap();
        let files = TlsFiles { cert: dir.join(format!("{name}.crt")), key: dir.join(format!("{name}.key")) };
        std::fs::write(&files.cert, cert.pem()).unwrap();
        std::fs::write(&files.key, key.serialize_pem()).unwrap();
        files
    }

    /// A bad pair is refused with the file at fault named; a good one loads.
    #[test]
    fn a_bad_pair_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let a = pair(dir.path(), "a");
        let b = pair(dir.path(), "b");
        assert!(load(&a).is_ok());
        let crossed = TlsFiles { cert: a.cert.clone(), key: b.key.clone() };
        let e = load(&crossed).unwrap_err().to_string();
        assert!(e.contains("b.key") && e.contains("a.crt") && e.contains("not the key"), "{e}");
        let swapped = TlsFiles { cert: a.key.clone(), key: a.cert.clone() };
        let e = load(&swapped).unwrap_err().to_string();
        assert!(e.contains("a.key") && e.contains("no PEM certificate"), "{e}");
        let missing = TlsFiles { cert: dir.path().join("none.crt"), key: a.key.clone() };
        let e = load(&missing).unwrap_err().to_string();
        assert!(e.contains("none.crt") && e.contains("cannot read"), "{e}");
        let keyless = TlsFiles { cert: a.cert.clone(), key: a.cert.clone() };
        let e = load(&keyless).unwrap_err().to_string();
        assert!(e.contains("a.crt") && e.contains("no PEM private key"), "{e}");
    }

    /// A reload swaps the certificate; a failed one keeps the old.
    #[test]
    fn a_reload_swaps_the_pair_and_a_bad_one_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let a = pair(dir.path(), "a");
        let certs = Certificates::open(a.clone()).unwrap();
        let first = certs.leaf();
        let b = pair(dir.path(), "b");
        std::fs::copy(&b.cert, &a.cert).unwrap();
        assert!(certs.reload().is_err(), "b's certificate with a's key");
        assert_eq!(certs.leaf(), first);
        std::fs::copy(&b.key, &a.key).unwrap();
        certs.reload().unwrap();
        assert_ne!(certs.leaf(), first);
    }
}
