//! How the link is secured: WSS with rustls, the server checked against the
//! system's roots or a lab's own CA, an optional client certificate for
//! mutual TLS, and no robot token in cleartext off the machine.
//!
//! * [`LinkSecurity`] is what the operator chose (`--ca`, `--client-cert`,
//!   `--client-key`, `--allow-insecure`).
//! * [`LinkSecurity::client_config`] builds the rustls configuration once,
//!   at start; a file that cannot be used is an error naming it.
//! * [`cleartext`] decides whether a server URL may carry the token:
//!   `https://` always; `http://` only to a loopback host, or to any host
//!   with `--allow-insecure` (the agent then warns at every connect).
//!
//! A certificate that does not verify fails the connection with the host
//! and rustls' reason ([`crate::agent::runtime::LinkError::Certificate`]);
//! the link retries it with its backoff and never skips the check.

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use std::path::PathBuf;
use std::sync::Arc;

/// The operator's TLS choices for the link. The default: the system's
/// roots, no client certificate, cleartext only to loopback.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkSecurity {
    /// Trust only this CA (PEM), instead of the system's roots.
    pub ca: Option<PathBuf>,
    /// A client certificate chain (PEM) for mutual TLS, with `client_key`.
    pub client_cert: Option<PathBuf>,
    pub client_key: Option<PathBuf>,
    /// Send the token over `http://` to a host that is not loopback.
    pub allow_insecure: bool,
}

/// Why the TLS configuration cannot be built; each names its file or flag.
#[derive(Debug, thiserror::Error)]
pub enum TlsSetupError {
    #[error("{flag} {file}: cannot read it: {reason}")]
    Read { flag: &'static str, file: PathBuf, reason: String },
    #[error("--ca {0}: no PEM certificate in it")]
    NoCa(PathBuf),
    #[error("--ca {file}: not a usable CA certificate: {reason}")]
    BadCa { file: PathBuf, reason: String },
    #[error("--client-cert {0}: no PEM certificate in it")]
    NoClientCert(PathBuf),
    #[error("--client-key {0}: no PEM private key in it")]
    NoClientKey(PathBuf),
    #[error("--client-cert and --client-key go together")]
    HalfPair,
    #[error("--client-key {file}: {reason}")]
    ClientPair { file: PathBuf, reason: String },
    #[error("no trusted roots: the system has none that load ({0}); give --ca FILE")]
    NoRoots(String),
}

/// The crypto provider of both ends of the link: ring. (rustls marks
/// ring's provider deprecated for its lack of post-quantum key exchange;
/// aws-lc-rs would need cmake and more build time on every robot.)
#[allow(deprecated)]
pub fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// The certificates of a PEM file's text, in order (other blocks skipped).
pub fn pem_certificates(pem: &[u8]) -> Vec<CertificateDer<'static>> {
    CertificateDer::pem_slice_iter(pem).filter_map(Result::ok).collect()
}

fn read(flag: &'static str, file: &PathBuf) -> Result<Vec<u8>, TlsSetupError> {
    std::fs::read(file).map_err(|e| TlsSetupError::Read { flag, file: file.clone(), reason: e.to_string() })
}

impl LinkSecurity {
    /// The rustls client configuration for `wss://` servers.
    pub fn client_config(&self) -> Result<Arc<rustls::ClientConfig>, TlsSetupError> {
        let mut roots = rustls::RootCertStore::empty();
        match &self.ca {
            Some(file) => {
                let pem = read("--ca", file)?;
                let certs = pem_certificates(&pem);
                if certs.is_empty() {
                    return Err(TlsSetupError::NoCa(file.clone()));
                }
                for c in certs {
                    roots.add(c).map_err(|e| TlsSetupError::BadCa { file: file.clone(), reason: e.to_string() })?;
                }
            }
            None => {
                let found = rustls_native_certs::load_native_certs();
                let (added, _) = roots.add_parsable_certificates(found.certs);
                if added == 0 {
                    let why = found.errors.first().map_or_else(|| "none found".to_string(), |e| e.to_string());
                    return Err(TlsSetupError::NoRoots(why));
                }
            }
        }
        let builder = rustls::ClientConfig::builder_with_provider(provider())
            .with_safe_default_protocol_versions()
            .expect("ring supports the default protocol versions")
            .with_root_certificates(roots);
        let config = match (&self.client_cert, &self.client_key) {
            (None, None) => builder.with_no_client_auth(),
            (Some(cert), Some(key)) => {
                let pem = read("--client-cert", cert)?;
                let chain = pem_certificates(&pem);
                if chain.is_empty() {
                    return Err(TlsSetupError::NoClientCert(cert.clone()));
                }
                let pem = read("--client-key", key)?;
                let k = PrivateKeyDer::from_pem_slice(&pem).map_err(|_| TlsSetupError::NoClientKey(key.clone()))?;
                builder.with_client_auth_cert(chain, k).map_err(|e| TlsSetupError::ClientPair { file: key.clone(), reason: e.to_string() })?
            }
            _ => return Err(TlsSetupError::HalfPair),
        };
        Ok(Arc::new(config))
    }
}

/// How a server URL carries the token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// `https://` (WSS).
    Tls,
    /// `http://` to this machine.
    Loopback,
    /// `http://` to another host, allowed by `--allow-insecure`.
    Insecure,
}

/// Why a server URL is refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CleartextError {
    #[error("--server {0}: the robot token would travel in cleartext to {1}; use https://, or --allow-insecure on a network you trust")]
    Refused(String, String),
    #[error("--server {0}: expected http://HOST[:PORT] or https://HOST[:PORT]")]
    Scheme(String),
}

/// Whether `host` (as in a URL's authority) is this machine.
pub fn is_loopback(host: &str) -> bool {
    let bare = host.trim_start_matches('[').trim_end_matches(']');
    bare.eq_ignore_ascii_case("localhost") || bare.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// The host of `http://HOST:PORT/…` (IPv6 in brackets).
fn host_of(rest: &str) -> &str {
    let authority = rest.split(['/', '?', '#']).next().unwrap_or_default();
    let authority = authority.rsplit('@').next().unwrap_or_default();
    if authority.starts_with('[') {
        return authority.split(']').next().map_or(authority, |h| &h[1..]);
    }
    authority.split(':').next().unwrap_or_default()
}

/// How `server` would carry the token, or why it may not.
pub fn cleartext(server: &str, allow_insecure: bool) -> Result<Transport, CleartextError> {
    let lower = server.to_ascii_lowercase();
    if lower.starts_with("https://") || lower.starts_with("wss://") {
        return Ok(Transport::Tls);
    }
    let rest = lower.strip_prefix("http://").or_else(|| lower.strip_prefix("ws://")).ok_or_else(|| CleartextError::Scheme(server.to_string()))?;
    let host = host_of(rest);
    if is_loopback(host) {
        Ok(Transport::Loopback)
    } else if allow_insecure {
        Ok(Transport::Insecure)
    } else {
        Err(CleartextError::Refused(server.to_string(), host.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_token_goes_in_cleartext_only_to_loopback_or_when_allowed() {
        for ok in ["http://127.0.0.1:8080", "http://localhost", "http://[::1]:80/x", "ws://127.3.2.1:1", "HTTP://LOCALHOST:9"] {
            assert_eq!(cleartext(ok, false), Ok(Transport::Loopback), "{ok}");
        }
        for tls in ["https://aros.example.org", "wss://10.0.0.1:443", "https://127.0.0.1:8443"] {
            assert_eq!(cleartext(tls, false), Ok(Transport::Tls), "{tls}");
        }
        for far in ["http://10.0.0.5:8080", "http://aros.example.org", "http://localhost.evil.org", "http://127.0.0.1@evil.org", "http://[fe80::1]:80"] {
            let e = cleartext(far, false).unwrap_err().to_string();
            assert!(e.contains("cleartext") && e.contains("--allow-insecure"), "{far}: {e}");
            assert_eq!(cleartext(far, true), Ok(Transport::Insecure), "{far}");
        }
        assert!(matches!(cleartext("ftp://x", true), Err(CleartextError::Scheme(_))));
    }

    #[test]
    fn bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.pem");
        std::fs::write(&junk, "not a certificate").unwrap();
        let e = LinkSecurity { ca: Some(junk.clone()), ..Default::default() }.client_config().unwrap_err().to_string();
        assert!(e.contains("--ca") && e.contains("junk.pem"), "{e}");
        let e = LinkSecurity { ca: Some(dir.path().join("none.pem")), ..Default::default() }.client_config().unwrap_err().to_string();
        assert!(e.contains("none.pem") && e.contains("cannot read"), "{e}");
        let e = LinkSecurity { client_cert: Some(junk.clone()), ..Default::default() }.client_config().unwrap_err().to_string();
        assert!(e.contains("go together"), "{e}");
        let key = rcgen::KeyPair::generate().unwrap();
        let cert = rcgen::CertificateParams::new(vec!["robot".into()]).unwrap().self_signed(&key).unwrap();
        let ca = dir.path().join("ca.pem");
        std::fs::write(&ca, cert.pem()).unwrap();
        let crt = dir.path().join("robot.crt");
        std::fs::write(&crt, cert.pem()).unwrap();
        let e = LinkSecurity { ca: Some(ca.clone()), client_cert: Some(crt.clone()), client_key: Some(junk), allow_insecure: false }
            .client_config()
            .unwrap_err()
            .to_string();
        assert!(e.contains("--client-key") && e.contains("junk.pem"), "{e}");
        let k = dir.path().join("robot.key");
        std::fs::write(&k, key.serialize_pem()).unwrap();
        assert!(LinkSecurity { ca: Some(ca), client_cert: Some(crt), client_key: Some(k), allow_insecure: false }.client_config().is_ok());
    }
}
