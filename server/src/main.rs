//! `aros-server`: the AROS fleet service.

use aros_server::simulation::demo;
use aros_server::{build_app, Config};
use clap::Parser;
use std::process::ExitCode;

#[tokio::main]
async fn main() -> ExitCode {
    let config = Config::parse();
    aros_agent::logging::init(config.log_format);
    let (app, created, state) = match build_app(&config).await {
        Ok(x) => x,
        Err(e) => {
            tracing::error!(error = %e, "cannot start");
            return ExitCode::FAILURE;
        }
    };
    let listener = match tokio::net::TcpListener::bind(&config.listen).await {
        Ok(l) => l,
        Err(e) => {
            tracing::error!(listen = %config.listen, error = %e, "cannot listen");
            return ExitCode::FAILURE;
        }
    };
    let tls = match config.tls_files().map(aros_server::http::tls::Certificates::open).transpose() {
        Ok(t) => t,
        Err(e) => {
            tracing::error!(error = %e, "cannot start");
            return ExitCode::FAILURE;
        }
    };
    let scheme = if tls.is_some() { "https" } else { "http" };
    let addr = listener.local_addr().map(|a| a.to_string()).unwrap_or_else(|_| config.listen.clone());
    tracing::info!(%addr, backend = ?aros_server::store::db::Backend::of(&config.db), tls = tls.is_some(), "listening");
    println!("aros-server listening on {scheme}://{addr} (database {})", config.db);
    println!("dashboard: {scheme}://{addr}/");
    if let Some(p) = &created.admin_password {
        println!("dashboard account `admin`, password (shown once; change it under Operators): {p}");
    }
    if let Some(t) = &created.admin_token {
        println!("admin API token for scripts (shown once; store it): {t}");
    }
    if let Some(addr) = &config.metrics_listen {
        match tokio::net::TcpListener::bind(addr).await {
            Ok(l) => {
                println!("metrics: http://{}/metrics", l.local_addr().map(|a| a.to_string()).unwrap_or_else(|_| addr.clone()));
                let router = aros_server::monitoring::router(state.clone());
                tokio::spawn(aros_server::http::listener::serve(l, router, Default::default(), None, std::future::pending()));
            }
            Err(e) => {
                tracing::error!(listen = %addr, error = %e, "cannot listen for metrics");
                return ExitCode::FAILURE;
            }
        }
    }
    let limits = aros_server::http::listener::Limits { max_connections: config.max_connections, ..Default::default() };
    let agents = Some(state.link_runtime.clone());
    let shutdown = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let server = match tls {
        None => tokio::spawn(aros_server::http::listener::serve(listener, app, limits, agents, shutdown)),
        Some(certs) => {
            tokio::spawn(aros_server::http::tls::watch(certs.clone()));
            tokio::spawn(aros_server::http::listener::serve_tls(listener, app, limits, agents, certs.server_config(), shutdown))
        }
    };
    // Under systemd (Type=notify): up once listening.
    if let Some(n) = aros_agent::agent::watchdog::Notifier::from_env() {
        n.ready();
    }
    if config.demo {
        let spool = demo_spool(&config.db);
        match demo::start(&state, &format!("http://{addr}"), config.demo_robots, config.time_scale, spool).await {
            Ok(_) => println!("demo fleet: {} simulated robots with mock motors at {}× real time", config.demo_robots, config.time_scale),
            Err(e) => {
                tracing::error!(error = %e, "cannot start the demo fleet");
                return ExitCode::FAILURE;
            }
        }
    }
    match server.await {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            tracing::error!(error = %e, "the listener failed");
            ExitCode::FAILURE
        }
        Err(e) => {
            tracing::error!(error = %e, "the listener's task failed");
            ExitCode::FAILURE
        }
    }
}

/// Where the demo fleet's agents keep their spools: beside the SQLite
/// file, or, for a PostgreSQL URL (which is not a path), in the system's
/// temp directory under a name made from the URL without its password.
fn demo_spool(db: &str) -> std::path::PathBuf {
    match aros_server::store::db::Backend::of(db) {
        aros_server::store::db::Backend::Sqlite => std::path::PathBuf::from(format!("{db}-spool")),
        aros_server::store::db::Backend::Postgres => {
            let public = match url::Url::parse(db) {
                Ok(mut u) => {
                    let _ = u.set_password(None);
                    u.to_string()
                }
                Err(_) => db.to_string(),
            };
            let name: String = public.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect();
            std::env::temp_dir().join(format!("aros-demo-spool-{name}"))
        }
    }
}
