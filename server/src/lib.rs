//! AROS fleet service: the control plane and logbook.
//!
//! * [`config`]: flags and environment (`AROS_DB`, `AROS_LISTEN`, `AROS_ADMIN_TOKEN`).
//! * [`db`]: SQLite (embedded, WAL) or PostgreSQL through sqlx; migrations from `migrations/<backend>/`.
//! * [`replicas`]: several servers on one PostgreSQL: presence, relayed commands, live events (LISTEN/NOTIFY).
//! * [`auth`]: who is calling (API token or session cookie) and their role (viewer, operator, admin).
//! * [`accounts`]: named operators with Argon2id password hashes, and their sessions.
//! * [`audit`]: the log of who started, stopped, e-stopped and released what.
//! * [`error`]: every failure as a 4xx JSON body `{"error", "message"}`.
//! * [`api`]: the REST resources under `/api/v1`.
//! * [`lifecycle`]: the trial state machine.
//! * [`link`]: the agent link, one session per robot.
//! * [`sessions`]: the workers the link's sessions run on, apart from the API's.
//! * [`ingest`]: the link's writer, telemetry and statuses in group commits.
//! * [`outbox`]: a link session's one socket writer: control first, then replies and the acks of batches in flight, in order.
//! * [`wal`]: SQLite's WAL checkpoints, in the background instead of in the writer's commits.
//! * [`listener`]: the HTTP listener: header-read and idle timeouts, a connection cap.
//! * [`sim`]: simulations, the trial runner of `aros_agent` in-process.
//! * [`web`]: the browser dashboard's built files (`web/`), served at `/`.
//!
//! The functional core (controllers, plant, metrics) is `aros_agent`; this
//! crate is the imperative shell around it.

pub mod accounts;
pub mod api;
pub mod audit;
pub mod auth;
pub mod config;
pub mod csrf;
pub mod db;
pub mod demo;
pub mod error;
pub mod ingest;
pub mod lifecycle;
pub mod linger;
pub mod link;
pub mod listener;
pub mod live_event;
pub mod mcap_export;
pub mod outbox;
pub mod priority;
pub mod replicas;
pub mod safety;
pub mod sessions;
pub mod sim;
pub mod sim_queue;
pub mod state;
pub mod telemetry;
pub mod throttle;
pub mod wal;
pub mod web;

pub use config::Config;
pub use state::AppState;

/// What a first start created, to be printed once.
#[derive(Debug, Default)]
pub struct Created {
    /// The admin API token, unless `AROS_ADMIN_TOKEN` gave one.
    pub admin_token: Option<String>,
    /// The `admin` account's password, unless `AROS_ADMIN_PASSWORD` gave one.
    pub admin_password: Option<String>,
}

/// Builds the app on `config`, applying migrations; returns the router and
/// what was created now (the first admin token and password).
pub async fn build_app(config: &Config) -> Result<(axum::Router, Created, AppState), String> {
    let pool = db::connect(&config.db).await.map_err(|e| e.to_string())?;
    let admin_token = auth::ensure_admin(&pool, config.admin_token.as_deref()).await.map_err(|e| e.to_string())?;
    let admin_password = accounts::ensure_admin_account(&pool, config.admin_password.as_deref()).await.map_err(|e| format!("AROS_ADMIN_PASSWORD: {e}"))?;
    let replicas = replicas::Replicas::join(&config.db, &pool).await.map_err(|e| format!("cannot listen for the other replicas on `{}`: {e}", config.db))?;
    let state = AppState::new(pool, replicas).map_err(|e| format!("cannot start the agent sessions' workers: {e}"))?;
    sim::recover_interrupted(&state).await.map_err(|e| e.to_string())?;
    Ok((api::router(state.clone(), &config.web_dir), Created { admin_token, admin_password }, state))
}
