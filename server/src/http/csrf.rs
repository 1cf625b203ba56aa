//! Cross-site request forgery: a request that a browser sends with the
//! session cookie must show that it comes from the dashboard's own origin.
//!
//! `SameSite=Strict` keeps other *sites'* pages from sending the cookie,
//! but not pages on the same site: another port of the same host, or a
//! sibling subdomain. So every state-changing request (`POST`, `PUT`,
//! `PATCH`, `DELETE`) that carries the session cookie and no bearer token
//! must carry
//! * an `Origin` that is this service's own (the request's `Host`, or
//!   `X-Forwarded-Host` behind a proxy, over http or https), or one of
//!   `AROS_ALLOWED_ORIGINS` (comma-separated), or else
//!   `Sec-Fetch-Site: same-origin` when the browser sends no `Origin`; and
//! * a JSON content type (`POST`, `PUT`, `PATCH`): an HTML form can send
//!   neither, and a script on another origin cannot send it without a
//!   CORS preflight, which this service never answers.
//!
//! Signing in, which has no cookie yet, is held to the `Origin` rule when
//! the browser sends one (login CSRF). The live WebSocket checks `Origin`
//! the same way ([`origin_allowed`]). Requests with an API token
//! (`Authorization: Bearer`, scripts and robots) are not affected: no
//! browser adds that header by itself.

use crate::error::ApiError;
use axum::extract::Request;
use axum::http::{header, HeaderMap, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// The variable that lists extra origins allowed to use the session
/// cookie, e.g. `https://aros.example.org`.
pub const ALLOWED_ORIGINS: &str = "AROS_ALLOWED_ORIGINS";

/// Why a request was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CsrfError {
    #[error("cross-origin request refused: `Origin` {0} is not this service's origin")]
    ForeignOrigin(String),
    #[error("cross-origin request refused: a request signed in by cookie must send `Origin` (or `Sec-Fetch-Site: same-origin`)")]
    NoOrigin,
    #[error("cross-origin request refused: `Sec-Fetch-Site` is {0}")]
    CrossSite(String),
    #[error("`Content-Type`: a request signed in by cookie must be application/json")]
    NotJson,
}

impl From<CsrfError> for ApiError {
    fn from(e: CsrfError) -> Self {
        ApiError::Forbidden(e.to_string())
    }
}

fn text<'h>(headers: &'h HeaderMap, name: &str) -> Option<&'h str> {
    headers.get(name).and_then(|v| v.to_str().ok()).map(str::trim)
}

/// Whether `origin` (`scheme://host[:port]`) is this service's own for a
/// request with `headers`, or listed in [`ALLOWED_ORIGINS`].
pub fn same_origin(origin: &str, headers: &HeaderMap) -> bool {
    let origin = origin.trim_end_matches('/');
    let listed = std::env::var(ALLOWED_ORIGINS).unwrap_or_default();
    if listed.split(',').map(|o| o.trim().trim_end_matches('/')).any(|o| !o.is_empty() && o.eq_ignore_ascii_case(origin)) {
        return true;
    }
    let Some(host) = origin.strip_prefix("http://").or_else(|| origin.strip_prefix("https://")) else {
        return false;
    };
    let forwarded = text(headers, "x-forwarded-host").and_then(|h| h.split(',').next()).map(str::trim);
    [text(headers, header::HOST.as_str()), forwarded].into_iter().flatten().any(|h| h.eq_ignore_ascii_case(host))
}

/// The `Origin` rule alone: a request that sends `Origin` must send its
/// own; one that sends none passes on `Sec-Fetch-Site` (when sent) being
/// `same-origin` or `none` (typed by the user), or, when `required` is
/// false, on sending neither (not a browser).
pub fn origin_allowed(headers: &HeaderMap, required: bool) -> Result<(), CsrfError> {
    if let Some(o) = text(headers, header::ORIGIN.as_str()) {
        return if same_origin(o, headers) { Ok(()) } else { Err(CsrfError::ForeignOrigin(crate::error::clip(o))) };
    }
    match text(headers, "sec-fetch-site") {
        Some("same-origin" | "none") => Ok(()),
        Some(other) => Err(CsrfError::CrossSite(crate::error::clip(other))),
        None if required => Err(CsrfError::NoOrigin),
        None => Ok(()),
    }
}

/// The whole check of one request ([the module doc](self)).
pub fn check(method: &Method, headers: &HeaderMap, path: &str) -> Result<(), CsrfError> {
    let changes = matches!(*method, Method::POST | Method::PUT | Method::PATCH | Method::DELETE);
    if !changes || headers.contains_key(header::AUTHORIZATION) {
        return Ok(());
    }
    let by_cookie = headers.get_all(header::COOKIE).iter().filter_map(|v| v.to_str().ok()).any(|v| v.contains(crate::auth::SESSION_COOKIE));
    if !by_cookie {
        // Signing in (or an unauthenticated request, which is refused later).
        return if path == "/api/v1/session" { origin_allowed(headers, false) } else { Ok(()) };
    }
    origin_allowed(headers, true)?;
    let json =
        text(headers, header::CONTENT_TYPE.as_str()).and_then(|c| c.split(';').next()).is_some_and(|c| c.trim().eq_ignore_ascii_case("application/json"));
    if *method != Method::DELETE && !json {
        return Err(CsrfError::NotJson);
    }
    Ok(())
}

/// The middleware over `/api`.
pub async fn layer(req: Request, next: Next) -> Response {
    if req.uri().path().starts_with("/api/") {
        if let Err(e) = check(req.method(), req.headers(), req.uri().path()) {
            return ApiError::from(e).into_response();
        }
    }
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(axum::http::HeaderName::from_bytes(k.as_bytes()).unwrap(), v.parse().unwrap());
        }
        h
    }

    const COOKIE: (&str, &str) = ("cookie", "aros_session=abc");
    const HOST: (&str, &str) = ("host", "127.0.0.1:8080");
    const JSON: (&str, &str) = ("content-type", "application/json");

    #[test]
    fn cookie_requests_need_their_own_origin_and_json() {
        let post = Method::POST;
        let p = "/api/v1/release";
        assert_eq!(check(&post, &headers(&[COOKIE, HOST, JSON, ("origin", "http://127.0.0.1:8080")]), p), Ok(()));
        assert_eq!(check(&post, &headers(&[COOKIE, HOST, JSON, ("sec-fetch-site", "same-origin")]), p), Ok(()));
        // Another port of the same host: same site, another origin.
        assert!(matches!(check(&post, &headers(&[COOKIE, HOST, JSON, ("origin", "http://127.0.0.1:19999")]), p), Err(CsrfError::ForeignOrigin(_))));
        assert_eq!(check(&post, &headers(&[COOKIE, HOST, JSON, ("sec-fetch-site", "same-site")]), p), Err(CsrfError::CrossSite("same-site".into())));
        assert_eq!(check(&post, &headers(&[COOKIE, HOST, JSON]), p), Err(CsrfError::NoOrigin));
        // A form's content type.
        let form = ("content-type", "application/x-www-form-urlencoded");
        assert_eq!(check(&post, &headers(&[COOKIE, HOST, form, ("origin", "http://127.0.0.1:8080")]), p), Err(CsrfError::NotJson));
        assert_eq!(check(&post, &headers(&[COOKIE, HOST, ("origin", "http://127.0.0.1:8080")]), p), Err(CsrfError::NotJson));
        // Behind a proxy that names the public host.
        let fwd = headers(&[COOKIE, ("host", "127.0.0.1:8080"), ("x-forwarded-host", "aros.example.org"), JSON, ("origin", "https://aros.example.org")]);
        assert_eq!(check(&post, &fwd, p), Ok(()));
        // DELETE needs the origin, not a body.
        assert_eq!(check(&Method::DELETE, &headers(&[COOKIE, HOST, ("origin", "http://127.0.0.1:8080")]), "/api/v1/session"), Ok(()));
        assert_eq!(check(&Method::DELETE, &headers(&[COOKIE, HOST]), "/api/v1/session"), Err(CsrfError::NoOrigin));
    }

    #[test]
    fn tokens_reads_and_sign_in_without_origin_pass() {
        let p = "/api/v1/release";
        assert_eq!(check(&Method::POST, &headers(&[("authorization", "Bearer t"), HOST]), p), Ok(()));
        assert_eq!(check(&Method::GET, &headers(&[COOKIE, HOST, ("origin", "http://evil.test")]), "/api/v1/robots"), Ok(()));
        assert_eq!(check(&Method::POST, &headers(&[HOST, JSON]), "/api/v1/session"), Ok(()));
        assert!(check(&Method::POST, &headers(&[HOST, JSON, ("origin", "http://evil.test")]), "/api/v1/session").is_err());
    }
}
