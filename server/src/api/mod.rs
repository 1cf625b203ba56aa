//! The REST API under `/api/v1`, JSON in and out.

pub mod agent;
pub mod approach;
pub mod audit;
pub mod comparisons;
pub mod controllers;
pub mod conversions;
pub mod extract;
pub mod foxglove;
pub mod geojson;
pub mod live;
pub mod openapi;
pub mod operators;
pub mod orchards;
pub mod paths;
pub mod retention;
pub mod robots;
pub mod session;
pub mod simulations;
pub mod teleop;
pub mod tokens;
pub mod trials;

use crate::error::{ApiError, ApiJson};
use crate::state::AppState;
use axum::extract::DefaultBodyLimit;
use axum::routing::{any, delete, get, post};
use axum::Router;

/// Largest request body in general, and for path uploads.
pub const BODY_LIMIT: usize = 1 << 20;
pub const PATH_BODY_LIMIT: usize = 16 << 20;

/// `GET /api/v1/health`.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct Health {
    /// `ok`.
    pub status: &'static str,
    /// `aros-server`.
    pub service: &'static str,
    pub version: &'static str,
}

/// Liveness: the process serves requests (it reads no database).
#[utoipa::path(get, path = "/api/v1/health", tag = "service", security(), responses((status = 200, description = "The service is up", body = Health)))]
pub async fn health() -> ApiJson<Health> {
    ApiJson(Health { status: "ok", service: "aros-server", version: env!("CARGO_PKG_VERSION") })
}

/// Whether the service can do its work now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ReadyStatus {
    Ready,
    NotReady,
}

/// `GET /api/v1/health/ready`: the database and the writers.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct Readiness {
    pub status: ReadyStatus,
    /// Whether the database answered a query within [`READY_WITHIN`].
    pub database_ok: bool,
    /// The database's answer time [ms], when it answered.
    pub database_ms: Option<f64>,
    /// Why the database did not answer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub database_error: Option<String>,
    /// Telemetry batches and statuses waiting for the link's writer.
    pub writer_queue: usize,
    /// The link writer's last error while its commits fail (say, a full disk).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub writer_fault: Option<String>,
    /// E-stop latches delivered and not stored yet.
    pub pending_latches: usize,
    /// Why they are not stored yet.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latch_fault: Option<String>,
}

/// How long readiness waits for the database.
pub const READY_WITHIN: std::time::Duration = std::time::Duration::from_secs(1);

/// Readiness, as load balancers expect beside liveness (`/health`): 200
/// when the database answers and nothing waits to be stored, else 503
/// with the same body saying what is wrong.
#[utoipa::path(get, path = "/api/v1/health/ready", tag = "service", security(), responses((status = 200, description = "Ready", body = Readiness), (status = 503, description = "Not ready: the body says why", body = Readiness)))]
pub async fn ready(axum::extract::State(st): axum::extract::State<AppState>) -> (axum::http::StatusCode, ApiJson<Readiness>) {
    let t0 = std::time::Instant::now();
    let db = tokio::time::timeout(READY_WITHIN, sqlx::query("SELECT 1").execute(&st.pool)).await;
    let (database_ok, database_error) = match db {
        Ok(Ok(_)) => (true, None),
        Ok(Err(e)) => (false, Some(e.to_string())),
        Err(_) => (false, Some(format!("no answer within {} ms", READY_WITHIN.as_millis()))),
    };
    let (pending_latches, latch_fault) = st.latches.backlog();
    let writer_fault = st.ingest.fault();
    let ok = database_ok && writer_fault.is_none() && pending_latches == 0;
    let body = Readiness {
        status: if ok { ReadyStatus::Ready } else { ReadyStatus::NotReady },
        database_ok,
        database_ms: database_ok.then(|| t0.elapsed().as_secs_f64() * 1e3),
        database_error,
        writer_queue: st.ingest.queued(),
        writer_fault,
        pending_latches,
        latch_fault,
    };
    let code = if ok { axum::http::StatusCode::OK } else { axum::http::StatusCode::SERVICE_UNAVAILABLE };
    (code, ApiJson(body))
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::NotFound(format!("no endpoint at {}", uri.path()))
}

/// Every error the API answers is its JSON error body. Handlers answer
/// [`ApiError`]s already; this turns the rest into one: axum's own
/// rejections (path and query parameters, a body over the limit, a plain GET
/// on a WebSocket endpoint) and its empty 405, which keeps its `Allow`
/// header and names the methods the path takes. The original text becomes
/// the message, clipped.
async fn errors_as_json(req: axum::extract::Request, next: axum::middleware::Next) -> axum::response::Response {
    use axum::http::{header, StatusCode};
    use axum::response::IntoResponse;
    let (method, path) = (req.method().clone(), req.uri().path().to_owned());
    let res = next.run(req).await;
    let status = res.status();
    let is_json = res.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).is_some_and(|c| c.starts_with("application/json"));
    if !status.is_client_error() && !status.is_server_error() || is_json || !path.starts_with("/api") {
        return res;
    }
    let allow = res.headers().get(header::ALLOW).cloned();
    let retry = res.headers().get(header::RETRY_AFTER).cloned();
    let mut out = if status == StatusCode::METHOD_NOT_ALLOWED {
        let allowed = allow.as_ref().and_then(|v| v.to_str().ok()).unwrap_or("").replace(',', ", ");
        ApiError::MethodNotAllowed(format!("{method} is not a method of {path}; it takes {allowed}")).into_response()
    } else {
        let bytes = axum::body::to_bytes(res.into_body(), 64 << 10).await.unwrap_or_default();
        let text = String::from_utf8_lossy(&bytes).trim().to_string();
        let text = if text.is_empty() { status.canonical_reason().unwrap_or("error").to_string() } else { crate::error::clip(&text) };
        ApiError::Status(status, text).into_response()
    };
    for (name, value) in [(header::ALLOW, allow), (header::RETRY_AFTER, retry)] {
        if let Some(v) = value {
            out.headers_mut().insert(name, v);
        }
    }
    out
}

/// Security headers on every response, the dashboard's included: a CSP that
/// loads only from this origin (the dashboard bundles everything), no
/// framing, no MIME sniffing, no referrer.
fn security_headers<S: Clone + Send + Sync + 'static>(router: Router<S>) -> Router<S> {
    use axum::http::{header, HeaderValue};
    use tower_http::set_header::SetResponseHeaderLayer;
    const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self'; \
                       font-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";
    router
        .layer(SetResponseHeaderLayer::if_not_present(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP)))
        .layer(SetResponseHeaderLayer::if_not_present(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff")))
        .layer(SetResponseHeaderLayer::if_not_present(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY")))
        .layer(SetResponseHeaderLayer::if_not_present(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer")))
}

/// The API, and the dashboard's files at every other path.
pub fn router(state: AppState, dashboard: &crate::http::web::Dashboard) -> Router {
    let paths = Router::new().route("/api/v1/paths", post(paths::create).get(paths::list)).layer(DefaultBodyLimit::max(PATH_BODY_LIMIT));
    let api = Router::new()
        .route("/api/v1/health", get(health))
        .route("/api/v1/health/ready", get(ready))
        .route("/metrics", get(crate::monitoring::endpoint))
        .route("/api/openapi.json", get(openapi::document))
        .route("/api/v1/orchards", post(orchards::create).get(orchards::list))
        .route("/api/v1/orchards/{id}", get(orchards::get_one))
        .route("/api/v1/paths/{id}", get(paths::get_one))
        .route("/api/v1/robots", get(robots::list).post(robots::register))
        .route("/api/v1/robots/{id}", get(robots::get_one).patch(robots::update))
        .route("/api/v1/robots/{id}/readiness", get(robots::readiness))
        .route("/api/v1/robots/{id}/go-to-start", post(approach::go_to_start))
        .route("/api/v1/robots/{id}/teleop", post(teleop::take).delete(teleop::release))
        .route("/api/v1/robots/{id}/estop", post(robots::estop))
        .route("/api/v1/robots/{id}/release", post(robots::release))
        .route("/api/v1/estop", post(robots::estop_all))
        .route("/api/v1/release", post(robots::release_all))
        .route("/api/v1/session", post(session::sign_in).get(session::current).delete(session::sign_out))
        .route("/api/v1/operators", get(operators::list).post(operators::create))
        .route("/api/v1/operators/{id}", axum::routing::patch(operators::update).delete(operators::delete))
        .route("/api/v1/audit", get(audit::list))
        .route("/api/v1/tokens", get(tokens::list).post(tokens::issue))
        .route("/api/v1/tokens/{id}", delete(tokens::revoke))
        .route("/api/v1/controllers", get(controllers::list))
        .route("/api/v1/controllers/{name}/validate", post(controllers::validate))
        .route(crate::link::PATH, get(crate::api::agent::agent_ws))
        .route("/api/v1/live", get(live::live_ws))
        .route("/api/v1/foxglove", get(foxglove::foxglove_ws))
        .route("/api/v1/foxglove/tickets", post(foxglove::mint))
        .route("/api/v1/trials", get(trials::list).post(trials::create).delete(retention::delete_before))
        .route("/api/v1/trials/{id}", get(trials::get_one).patch(trials::annotate).delete(retention::delete_one))
        .route("/api/v1/trials/{id}/stop", post(trials::stop))
        .route("/api/v1/trials/{id}/telemetry", get(trials::telemetry))
        .route("/api/v1/trials/{id}/series", get(trials::series))
        .route("/api/v1/simulations", post(crate::api::simulations::create))
        .route("/api/v1/comparisons", post(comparisons::create))
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .merge(paths)
        .route("/api", any(not_found))
        .route("/api/{*rest}", any(not_found))
        .route_layer(axum::middleware::from_fn(crate::monitoring::http_layer))
        .fallback_service(crate::http::web::service(dashboard))
        .with_state(state);
    // Outside the routes, so that it sees axum's own rejections and `Allow` header.
    // Compression outermost: the bundle, JSON and CSV/MCAP exports shrink
    // 3–10×; a WebSocket upgrade has no body and is left alone.
    let api = api.layer(axum::middleware::from_fn(crate::http::csrf::layer));
    security_headers(Router::new().fallback_service(api).layer(axum::middleware::from_fn(errors_as_json)))
        .layer(tower_http::compression::CompressionLayer::new().gzip(true).br(true))
}
