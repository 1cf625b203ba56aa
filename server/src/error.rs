//! API errors: always a 4xx (or 503) with `{"error": code, "message": text}`,
//! never a bare 500. Database faults are reported as 503 `unavailable` with
//! the cause, so a client can retry.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    Invalid(String),
    #[error("not signed in: sign in, or send an API token as `Authorization: Bearer <token>`")]
    Unauthorized,
    #[error("{0}")]
    Forbidden(String),
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    MethodNotAllowed(String),
    #[error("{0}")]
    Conflict(String),
    #[error("request body too large: {0}")]
    TooLarge(String),
    #[error("storage unavailable: {0}")]
    Unavailable(String),
    /// Busy: try again after the given number of seconds (503 with `Retry-After`).
    #[error("{1}")]
    Busy(u64, String),
    /// Too many requests: try again after the given number of seconds (429 with `Retry-After`).
    #[error("{1}")]
    TooMany(u64, String),
    /// Another status with its text, for rejections from outside the handlers.
    #[error("{1}")]
    Status(StatusCode, String),
    /// The robot is not ready for the trial (409), every failing check named.
    #[error("robot {0} is not ready: {failures}; start it with \"force\": true to override", failures = .1.failures())]
    NotReady(String, Box<aros_agent::readiness::Readiness>),
}

impl ApiError {
    fn parts(&self) -> (StatusCode, &'static str) {
        match self {
            Self::BadRequest(_) => (StatusCode::BAD_REQUEST, "bad_request"),
            Self::Invalid(_) => (StatusCode::UNPROCESSABLE_ENTITY, "invalid"),
            Self::Unauthorized => (StatusCode::UNAUTHORIZED, "unauthorized"),
            Self::Forbidden(_) => (StatusCode::FORBIDDEN, "forbidden"),
            Self::NotFound(_) => (StatusCode::NOT_FOUND, "not_found"),
            Self::MethodNotAllowed(_) => (StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed"),
            Self::Conflict(_) => (StatusCode::CONFLICT, "conflict"),
            Self::TooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "too_large"),
            Self::Unavailable(_) => (StatusCode::SERVICE_UNAVAILABLE, "unavailable"),
            Self::Busy(..) => (StatusCode::SERVICE_UNAVAILABLE, "busy"),
            Self::TooMany(..) => (StatusCode::TOO_MANY_REQUESTS, "too_many_requests"),
            Self::Status(s, _) => (*s, status_code_name(*s)),
            Self::NotReady(..) => (StatusCode::CONFLICT, "not_ready"),
        }
    }
}

/// Every error response's body.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// A stable code: `bad_request`, `invalid`, `unauthorized`, `forbidden`,
    /// `not_found`, `method_not_allowed`, `conflict`, `not_ready`,
    /// `too_large`, `unavailable`, `busy`, …
    pub error: String,
    /// What is wrong, naming the field when there is one.
    pub message: String,
    /// The request field the message is about.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// With `not_ready`: every readiness check, failing or not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub readiness: Option<aros_agent::readiness::Readiness>,
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, code) = self.parts();
        let message = self.to_string();
        let field = if matches!(self, Self::NotReady(..)) { None } else { field_of(&message) };
        // A refusal of the request (4xx) is the client's business; the
        // service's own trouble (5xx: storage, a queue full) is logged.
        if status.is_server_error() {
            tracing::warn!(status = status.as_u16(), code, message = %message, "request not served");
        }
        let readiness = match &self {
            Self::NotReady(_, r) => Some((**r).clone()),
            _ => None,
        };
        let mut res = (status, Json(ErrorBody { error: code.to_string(), message, field, readiness })).into_response();
        match self {
            Self::Busy(secs, _) | Self::TooMany(secs, _) => {
                res.headers_mut().insert(axum::http::header::RETRY_AFTER, secs.into());
            }
            Self::Unauthorized => {
                res.headers_mut().insert(axum::http::header::WWW_AUTHENTICATE, axum::http::HeaderValue::from_static("Bearer"));
            }
            _ => {}
        }
        res
    }
}

fn status_code_name(s: StatusCode) -> &'static str {
    match s.as_u16() {
        400 => "bad_request",
        401 => "unauthorized",
        403 => "forbidden",
        404 => "not_found",
        405 => "method_not_allowed",
        408 => "timeout",
        409 => "conflict",
        413 => "too_large",
        415 => "unsupported_media_type",
        422 => "invalid",
        426 => "upgrade_required",
        429 => "too_many_requests",
        503 => "unavailable",
        504 => "timeout",
        _ if s.is_server_error() => "server_error",
        _ => "error",
    }
}

/// The request field a message is about, for forms that show an error next
/// to its field: the message's first `quoted` name, joined with a second
/// quoted name when the first is a parameter object, so "`params`: parameter
/// `weights.q` must be …" names `params.weights.q`.
pub fn field_of(message: &str) -> Option<String> {
    let mut quoted = message.split('`').skip(1).step_by(2);
    let first = quoted.next()?.to_string();
    if first.ends_with("params") {
        if let Some(inner) = quoted.next().filter(|n| !n.contains(' ')) {
            return Some(format!("{first}.{inner}"));
        }
    }
    (!first.contains(' ')).then_some(first)
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        match e {
            sqlx::Error::RowNotFound => Self::NotFound("no such record".into()),
            other => Self::Unavailable(other.to_string()),
        }
    }
}

/// What a request body claims to be, from its `Content-Type` essence (the
/// media type without parameters, case-insensitive): `application/json` or
/// any `+json` type, or `text/csv`. `application/jsonXYZ` is neither.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyKind {
    Json,
    Csv,
}

pub fn body_kind(headers: &axum::http::HeaderMap) -> Option<BodyKind> {
    let ctype = headers.get(axum::http::header::CONTENT_TYPE)?.to_str().ok()?;
    let essence = ctype.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    let (kind, sub) = essence.split_once('/')?;
    match (kind, sub) {
        ("application", "json") => Some(BodyKind::Json),
        ("application", s) if s.ends_with("+json") && !s.contains(char::is_whitespace) => Some(BodyKind::Json),
        ("text", "csv") => Some(BodyKind::Csv),
        _ => None,
    }
}

/// Parses a request body that must be one JSON object. serde's derived
/// structs also take a JSON array (field by position); a body is an object
/// or it is refused, naming what it was.
pub fn parse_object<T: serde::de::DeserializeOwned>(body: &[u8]) -> Result<T, ApiError> {
    match body.iter().find(|b| !b.is_ascii_whitespace()) {
        Some(b'{') => {
            // The error names the field it is in (`geojson.features[0].geometry`),
            // which serde's own message does not.
            serde_path_to_error::deserialize(&mut serde_json::Deserializer::from_slice(body)).map_err(|e| {
                let path = e.path().to_string();
                let inner = clip(&e.into_inner().to_string());
                match path.as_str() {
                    "." | "" => ApiError::BadRequest(format!("invalid JSON body: {inner}")),
                    _ => ApiError::BadRequest(format!("invalid JSON body: `{path}`: {inner}")),
                }
            })
        }
        Some(b'[') => Err(ApiError::BadRequest("invalid JSON body: expected an object, got an array".into())),
        None => Err(ApiError::BadRequest("invalid JSON body: the body is empty; expected an object".into())),
        Some(_) => match serde_json::from_slice::<serde_json::Value>(body) {
            Ok(v) => Err(ApiError::BadRequest(format!("invalid JSON body: expected an object, got {}", json_kind(&v)))),
            Err(e) => Err(ApiError::BadRequest(format!("invalid JSON body: {}", clip(&e.to_string())))),
        },
    }
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// Error texts quote input; at most this much of it is echoed.
pub const MAX_ECHO: usize = 240;

/// `text` cut to [`MAX_ECHO`] bytes at a character boundary, marked when cut.
pub fn clip(text: &str) -> String {
    if text.len() <= MAX_ECHO {
        return text.to_string();
    }
    let mut end = MAX_ECHO;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} bytes in all)", &text[..end], text.len())
}

/// A JSON object body, whose rejections are [`ApiError`]s: a JSON content
/// type (see [`body_kind`]), within the route's body limit, one object.
#[derive(Debug, Clone, Copy, Default)]
pub struct ApiJson<T>(pub T);

/// An optional JSON body: none when the request has no body and no
/// content type; otherwise it must be JSON, as [`ApiJson`] requires.
impl<T: serde::de::DeserializeOwned, S: Send + Sync> axum::extract::OptionalFromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;
    async fn from_request(req: axum::extract::Request, state: &S) -> Result<Option<Self>, ApiError> {
        let empty = req.headers().get(axum::http::header::CONTENT_LENGTH).is_some_and(|l| l == "0")
            || (!req.headers().contains_key(axum::http::header::CONTENT_TYPE) && !req.headers().contains_key(axum::http::header::TRANSFER_ENCODING));
        if empty {
            return Ok(None);
        }
        <Self as axum::extract::FromRequest<S>>::from_request(req, state).await.map(Some)
    }
}

impl<T: serde::de::DeserializeOwned, S: Send + Sync> axum::extract::FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;
    async fn from_request(req: axum::extract::Request, state: &S) -> Result<Self, ApiError> {
        if body_kind(req.headers()) != Some(BodyKind::Json) {
            return Err(ApiError::BadRequest("expected Content-Type: application/json".into()));
        }
        let body = axum::body::Bytes::from_request(req, state).await.map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::TooLarge(e.body_text())
            } else {
                ApiError::BadRequest(format!("cannot read the body: {}", e.body_text()))
            }
        })?;
        parse_object(&body).map(ApiJson)
    }
}

impl<T: serde::Serialize> IntoResponse for ApiJson<T> {
    fn into_response(self) -> Response {
        Json(self.0).into_response()
    }
}

pub type ApiResult<T> = Result<T, ApiError>;
