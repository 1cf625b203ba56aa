//! The service's metrics, in the Prometheus text format (`GET /metrics`,
//! admin token; or unauthenticated on `--metrics-listen`), through the
//! `metrics` facade and `metrics-exporter-prometheus`.
//!
//! Counters and histograms are recorded where things happen (the names
//! below); gauges of what the state holds now (robots online, links open,
//! queue depths) are read from [`AppState`] at each scrape. Durations are
//! in seconds, as Prometheus' naming rules ask, and every name starts with
//! `aros_`.

use crate::state::AppState;
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};
use std::sync::OnceLock;

/// Telemetry samples stored (counter).
pub const INGEST_SAMPLES: &str = "aros_ingest_samples_total";
/// Telemetry batches stored (counter).
pub const INGEST_BATCHES: &str = "aros_ingest_batches_total";
/// One writer round's commit (histogram, s).
pub const INGEST_COMMIT: &str = "aros_ingest_commit_seconds";
/// A batch's arrival to its answer, which the session's ack follows (histogram, s).
pub const INGEST_ACK: &str = "aros_ingest_ack_latency_seconds";
/// Jobs waiting for the telemetry writer (gauge).
pub const INGEST_QUEUE: &str = "aros_ingest_queue_depth";
/// Robots with an agent link on this replica (gauge).
pub const ROBOTS_ONLINE: &str = "aros_robots_online";
/// WebSockets open, by `kind` (`agent`, `live`) (gauge).
pub const LINKS_OPEN: &str = "aros_links_open";
/// Simulations waiting for a slot (gauge).
pub const SIM_QUEUE: &str = "aros_simulation_queue_depth";
/// E-stops pressed, by `scope` (`robot`, `fleet`) (counter).
pub const ESTOPS: &str = "aros_estops_total";
/// Releases, by `scope` (counter).
pub const RELEASES: &str = "aros_releases_total";
/// Trials a robot ended with a safety stop, by `kind` (counter).
pub const SAFETY_STOPS: &str = "aros_safety_stops_total";
/// Trials ended, by `status` (counter).
pub const TRIALS_ENDED: &str = "aros_trials_ended_total";
/// HTTP requests, by `method`, `route` (the matched pattern) and `status` (counter).
pub const HTTP_REQUESTS: &str = "aros_http_requests_total";
/// HTTP request handling time, by `method` and `route` (histogram, s).
pub const HTTP_DURATION: &str = "aros_http_request_duration_seconds";
/// Notifications between replicas sent, by `kind` (counter).
pub const REPLICA_NOTIFICATIONS: &str = "aros_replica_notifications_total";
/// E-stop latches waiting to be stored (gauge).
pub const LATCHES_PENDING: &str = "aros_estop_latches_pending";

/// Histogram buckets [s]: 0.5 ms to 10 s.
const BUCKETS: &[f64] = &[0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0];

/// The process's recorder, installed at the first call (every server in
/// a process shares it, as they share the process).
pub fn handle() -> &'static PrometheusHandle {
    static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();
    HANDLE.get_or_init(|| {
        let recorder =
            PrometheusBuilder::new().set_buckets_for_metric(Matcher::Suffix("_seconds".into()), BUCKETS).expect("buckets are not empty").build_recorder();
        let handle = recorder.handle();
        // Fails only if another recorder is installed; ours still renders its own.
        let _ = metrics::set_global_recorder(recorder);
        describe();
        handle
    })
}

fn describe() {
    use metrics::{describe_counter, describe_gauge, describe_histogram, Unit};
    describe_counter!(INGEST_SAMPLES, "Telemetry samples stored");
    describe_counter!(INGEST_BATCHES, "Telemetry batches stored");
    describe_histogram!(INGEST_COMMIT, Unit::Seconds, "One telemetry writer round's commit");
    describe_histogram!(INGEST_ACK, Unit::Seconds, "A telemetry batch's arrival to its answer (the ack follows)");
    describe_gauge!(INGEST_QUEUE, "Jobs waiting for the telemetry writer");
    describe_gauge!(ROBOTS_ONLINE, "Robots with an agent link on this replica");
    describe_gauge!(LINKS_OPEN, "WebSockets open, by kind");
    describe_gauge!(SIM_QUEUE, "Simulations waiting for a slot");
    describe_counter!(ESTOPS, "E-stops pressed, by scope");
    describe_counter!(RELEASES, "E-stop releases, by scope");
    describe_counter!(SAFETY_STOPS, "Trials a robot ended with a safety stop, by kind");
    describe_counter!(TRIALS_ENDED, "Trials ended, by status");
    describe_counter!(HTTP_REQUESTS, "HTTP requests, by method, route and status");
    describe_histogram!(HTTP_DURATION, Unit::Seconds, "HTTP request handling time, by method and route");
    describe_counter!(REPLICA_NOTIFICATIONS, "Notifications sent to other replicas, by kind");
    describe_gauge!(LATCHES_PENDING, "E-stop latches waiting to be stored");
}

/// The metrics now, as Prometheus' text exposition format.
pub fn render(st: &AppState) -> String {
    let handle = handle();
    let robots = st.agents.lock().expect("agents lock").len();
    metrics::gauge!(ROBOTS_ONLINE).set(robots as f64);
    metrics::gauge!(LINKS_OPEN, "kind" => "agent").set(robots as f64);
    metrics::gauge!(LINKS_OPEN, "kind" => "live").set(st.live.receiver_count() as f64);
    metrics::gauge!(INGEST_QUEUE).set(st.ingest.queued() as f64);
    metrics::gauge!(SIM_QUEUE).set(st.sims.waiting() as f64);
    metrics::gauge!(LATCHES_PENDING).set(st.latches.backlog().0 as f64);
    handle.run_upkeep();
    handle.render()
}

/// Counts and times every HTTP request by its route's pattern (never the
/// raw path, whose ids would make a series each), method and status.
pub async fn http_layer(req: axum::extract::Request, next: axum::middleware::Next) -> axum::response::Response {
    let route = req.extensions().get::<axum::extract::MatchedPath>().map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let method = req.method().as_str().to_string();
    let began = std::time::Instant::now();
    let res = next.run(req).await;
    let status = res.status().as_u16().to_string();
    metrics::counter!(HTTP_REQUESTS, "method" => method.clone(), "route" => route.clone(), "status" => status).increment(1);
    metrics::histogram!(HTTP_DURATION, "method" => method, "route" => route).record(began.elapsed().as_secs_f64());
    res
}

/// `GET /metrics`: admin only (a scraper uses an admin API token). It is
/// Prometheus' format, not the REST API's JSON, so the OpenAPI document
/// leaves it out.
pub async fn endpoint(_admin: crate::api::extract::Admin, axum::extract::State(st): axum::extract::State<AppState>) -> axum::response::Response {
    exposition(&st)
}

/// The exposition as a response.
pub fn exposition(st: &AppState) -> axum::response::Response {
    use axum::response::IntoResponse;
    ([(axum::http::header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], render(st)).into_response()
}

/// The router of `--metrics-listen`: `/metrics` without authentication,
/// for a Prometheus on a private address.
pub fn router(st: AppState) -> axum::Router {
    axum::Router::new()
        .route("/metrics", axum::routing::get(|axum::extract::State(st): axum::extract::State<AppState>| async move { exposition(&st) }))
        .with_state(st)
}
