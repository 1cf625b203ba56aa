//! Configuration from flags, or from the environment.

use clap::Parser;

/// `aros-server` settings.
#[derive(Debug, Clone, Parser)]
#[command(name = "aros-server", version, about = "AROS fleet service")]
pub struct Config {
    /// SQLite database file.
    #[arg(long, env = "AROS_DB", default_value = "./aros.db")]
    pub db: String,
    /// Address to listen on.
    #[arg(long, env = "AROS_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// Admin operator token; if unset, one is generated and printed at first start.
    #[arg(long, env = "AROS_ADMIN_TOKEN", hide_env_values = true)]
    pub admin_token: Option<String>,
    /// Password of the `admin` account (set, and reset, at every start); if
    /// unset, a first start with no accounts generates one and prints it.
    #[arg(long, env = "AROS_ADMIN_PASSWORD", hide_env_values = true)]
    pub admin_password: Option<String>,
    /// Start a simulated fleet of agents with mock motors, connected over
    /// loopback (plain HTTP: not with --tls-cert).
    #[arg(long, conflicts_with = "tls_cert")]
    pub demo: bool,
    /// Number of simulated robots with --demo.
    #[arg(long, default_value_t = 3)]
    pub demo_robots: usize,
    /// Simulated seconds per wall second for the demo agents (25: a 1538 s trial in ~1 min).
    #[arg(long, default_value_t = 25.0)]
    pub time_scale: f64,
    /// Connections served at once; one more is answered 503 and closed.
    #[arg(long, env = "AROS_MAX_CONNECTIONS", default_value_t = 512)]
    pub max_connections: usize,
    /// Serve the dashboard from this directory (`npm --prefix web run
    /// build` writes `web/dist`) instead of the one built into a release
    /// binary; a development build without it serves the tree's `web/dist`.
    #[arg(long, env = "AROS_WEB_DIR", value_name = "DIR")]
    pub web_dir: Option<std::path::PathBuf>,
    /// Serve HTTPS and WSS with this PEM certificate chain (with --tls-key).
    /// Re-read on SIGHUP and when the file changes.
    #[arg(long, env = "AROS_TLS_CERT", value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<std::path::PathBuf>,
    /// The PEM private key of --tls-cert.
    #[arg(long, env = "AROS_TLS_KEY", value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<std::path::PathBuf>,
    /// Also serve `/metrics` (Prometheus, no authentication) on this
    /// address, e.g. 127.0.0.1:9464; on the main listener it needs an admin token.
    #[arg(long, env = "AROS_METRICS_LISTEN", value_name = "ADDR")]
    pub metrics_listen: Option<String>,
    /// How log events are written to standard error: text or json (one
    /// object per line); levels from `RUST_LOG` (default info).
    #[arg(long, env = "AROS_LOG_FORMAT", value_enum, default_value = "text")]
    pub log_format: aros_agent::logging::LogFormat,
}

impl Config {
    /// The TLS files, when both are given (clap requires the pair).
    pub fn tls_files(&self) -> Option<crate::http::tls::TlsFiles> {
        match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => Some(crate::http::tls::TlsFiles { cert: cert.clone(), key: key.clone() }),
            _ => None,
        }
    }
}
