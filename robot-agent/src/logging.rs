//! Logging for both binaries (`aros-agent`, `aros-server`): structured
//! events through `tracing`, written to standard error, as text (default)
//! or one JSON object per line (`--log-format json`), at the levels
//! `RUST_LOG` sets (default `info`; e.g. `RUST_LOG=aros_server=debug`).
//! Standard output stays for a command's own output.

use tracing_subscriber::EnvFilter;

/// How log events are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per event, its fields as members (for log shippers).
    Json,
}

/// Installs the subscriber once; a second call (a test that starts two
/// servers in one process) leaves the first in place.
pub fn init(format: LogFormat) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // Colours only on a terminal: a log file or journal gets plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi);
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().flatten_event(true).with_current_span(false).try_init(),
    };
}
