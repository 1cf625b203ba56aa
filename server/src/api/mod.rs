//! The REST API under `/api/v1`, JSON in and out.

pub mod comparisons;
pub mod controllers;
pub mod live;
pub mod openapi;
pub mod orchards;
pub mod paths;
pub mod robots;
pub mod trials;

use crate::error::{ApiError, ApiJson};
use crate::state::AppState;
use axum::extract::DefaultBodyLimit;
use axum::routing::{any, get, post};
use axum::Router;
use serde_json::{json, Value};

/// Largest request body in general, and for path uploads.
pub const BODY_LIMIT: usize = 1 << 20;
pub const PATH_BODY_LIMIT: usize = 16 << 20;

#[utoipa::path(get, path = "/api/v1/health", tag = "service", security(), responses((status = 200, description = "The service is up", body = serde_json::Value)))]
pub async fn health() -> ApiJson<Value> {
    ApiJson(json!({"status": "ok", "service": "aros-server", "version": env!("CARGO_PKG_VERSION")}))
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::NotFound(format!("no endpoint at {}", uri.path()))
}

/// A known path with the wrong method: axum answers 405 with an empty body
/// and an `Allow` header; this turns it into the API's JSON error, naming
/// the methods that path takes.
async fn method_not_allowed_as_json(req: axum::extract::Request, next: axum::middleware::Next) -> axum::response::Response {
    use axum::http::{header::ALLOW, StatusCode};
    use axum::response::IntoResponse;
    let (method, path) = (req.method().clone(), req.uri().path().to_owned());
    let res = next.run(req).await;
    if res.status() != StatusCode::METHOD_NOT_ALLOWED {
        return res;
    }
    let allow = res.headers().get(ALLOW).cloned();
    let allowed = allow.as_ref().and_then(|v| v.to_str().ok()).unwrap_or("").replace(',', ", ");
    let mut out = ApiError::MethodNotAllowed(format!("{method} is not a method of {path}; it takes {allowed}")).into_response();
    if let Some(a) = allow {
        out.headers_mut().insert(ALLOW, a);
    }
    out
}

/// The API, and the dashboard's files from `web_dir` at every other path.
pub fn router(state: AppState, web_dir: &std::path::Path) -> Router {
    let paths = Router::new().route("/api/v1/paths", post(paths::create).get(paths::list)).layer(DefaultBodyLimit::max(PATH_BODY_LIMIT));
    let api = Router::new()
        .route("/api/v1/health", get(health))
        .route("/api/openapi.json", get(openapi::document))
        .route("/api/v1/orchards", post(orchards::create).get(orchards::list))
        .route("/api/v1/orchards/{id}", get(orchards::get_one))
        .route("/api/v1/paths/{id}", get(paths::get_one))
        .route("/api/v1/robots", get(robots::list).post(robots::register))
        .route("/api/v1/robots/{id}", get(robots::get_one))
        .route("/api/v1/robots/{id}/estop", post(robots::estop))
        .route("/api/v1/robots/{id}/release", post(robots::release))
        .route("/api/v1/estop", post(robots::estop_all))
        .route("/api/v1/controllers", get(controllers::list))
        .route("/api/v1/controllers/{name}/validate", post(controllers::validate))
        .route("/api/v1/agent", get(crate::link::agent_ws))
        .route("/api/v1/live", get(live::live_ws))
        .route("/api/v1/trials", get(trials::list).post(trials::create))
        .route("/api/v1/trials/{id}", get(trials::get_one))
        .route("/api/v1/trials/{id}/stop", post(trials::stop))
        .route("/api/v1/trials/{id}/telemetry", get(trials::telemetry))
        .route("/api/v1/trials/{id}/series", get(trials::series))
        .route("/api/v1/simulations", post(crate::sim::create))
        .route("/api/v1/comparisons", post(comparisons::create))
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .merge(paths)
        .route("/api", any(not_found))
        .route("/api/{*rest}", any(not_found))
        .fallback_service(crate::web::service(web_dir))
        .with_state(state);
    // Outside the routes, so that it sees the response with axum's `Allow` header.
    Router::new().fallback_service(api).layer(axum::middleware::from_fn(method_not_allowed_as_json))
}

/// Parses a stored JSON column.
pub(crate) fn parse_json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or(Value::Null)
}
