//! AROS fleet service: the control plane and logbook.
//!
//! The crate is in rooms, each importing only the ones below it:
//!
//! * [`api`]: the REST resources under `/api/v1`, their extractors (who is
//!   calling, with which role) and the agent link's upgrade.
//! * [`link`]: the agent link, one session per robot, and its outbox (the
//!   one socket writer).
//! * [`simulation`]: simulations against the mock motors, and the demo
//!   fleet of simulated robots.
//! * [`state`]: what every handler and session shares ([`AppState`]).
//! * [`http`]: the HTTP listener (timeouts, a connection cap, a lingering
//!   close), CSRF checks, the dashboard's built files at `/`, the runtime
//!   agent connections are served on.
//! * [`store`]: SQLite or PostgreSQL through sqlx, replicas over
//!   LISTEN/NOTIFY, SQLite's WAL checkpoints, the telemetry writer, rows
//!   and blocks, the MCAP export.
//! * [`trials`]: the trial state machine, the server's trial settings, the
//!   simulation queue.
//! * [`safety`]: the e-stop's latch store; [`accounts`], [`auth`],
//!   [`throttle`], [`audit`]: operators, credentials, sign-in throttling
//!   and the audit log; [`live_event`]: what dashboards are told;
//!   [`error`]: every failure as a 4xx JSON body; [`config`], [`priority`].
//!
//! The functional core (controllers, plant, metrics) is `aros_agent`; this
//! crate is the imperative shell around it.

pub mod accounts;
pub mod api;
pub mod audit;
pub mod auth;
pub mod config;
pub mod error;
pub mod http;
pub mod link;
pub mod live_event;
pub mod monitoring;
pub mod priority;
pub mod safety;
pub mod simulation;
pub mod state;
pub mod store;
pub mod throttle;
pub mod trials;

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

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("{0}")]
    Open(store::db::OpenError),
    #[error("{0}")]
    Database(sqlx::Error),
    #[error("AROS_ADMIN_PASSWORD: {0}")]
    AdminPassword(accounts::AccountError),
    #[error("cannot listen for the other replicas on `{db}`: {source}")]
    Replicas { db: String, source: sqlx::Error },
    #[error("cannot start the agent sessions' workers: {0}")]
    Workers(std::io::Error),
}

/// Builds the app on `config`, applying migrations; returns the router and
/// what was created now (the first admin token and password).
pub async fn build_app(config: &Config) -> Result<(axum::Router, Created, AppState), StartError> {
    monitoring::handle();
    let pool = store::db::connect(&config.db).await.map_err(StartError::Open)?;
    let admin_token = auth::ensure_admin(&pool, config.admin_token.as_deref()).await.map_err(StartError::Database)?;
    let admin_password = accounts::ensure_admin_account(&pool, config.admin_password.as_deref()).await.map_err(StartError::AdminPassword)?;
    let replicas = store::replicas::Replicas::join(&config.db, &pool).await.map_err(|source| StartError::Replicas { db: config.db.clone(), source })?;
    let state = AppState::new(pool, replicas).map_err(StartError::Workers)?;
    simulation::recover_interrupted(&state).await.map_err(StartError::Database)?;
    Ok((api::router(state.clone(), &http::web::Dashboard::choose(config.web_dir.as_deref())), Created { admin_token, admin_password }, state))
}
