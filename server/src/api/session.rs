//! `/api/v1/session`: signing in with a name and password, who is signed
//! in, and signing out.
//!
//! Signing in sets the `aros_session` cookie: `HttpOnly` (no script reads
//! it), `SameSite=Strict` (no other site's page sends it, which is the
//! CSRF defence), `Path=/`, a `Max-Age` of the session's lifetime, and
//! `Secure` when the request came over TLS: to aros-server's own TLS
//! listener (`--tls-cert`), or through a reverse proxy that says so with
//! `X-Forwarded-Proto: https` or `Forwarded: proto=https`.

use crate::accounts::{self, SESSION_LIFETIME_S};
use crate::api::extract::Viewer;
use crate::audit::{self, Action, Target};
use crate::auth::{Actor, Credential, Role, SESSION_COOKIE};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use axum::extract::State;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

/// `POST /api/v1/session`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SignIn {
    pub name: String,
    pub password: String,
}

/// Who is signed in.
#[derive(Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Session {
    /// The operator's name, or `token <label>` for an API token.
    pub name: String,
    pub role: Role,
    /// UNIX seconds; none for an API token.
    pub expires_at: Option<f64>,
}

/// Whether the request reached us over TLS (ours, or a proxy's that says so).
fn over_tls(ext: &axum::http::Extensions, headers: &HeaderMap) -> bool {
    if ext.get::<crate::http::tls::OverTls>().is_some() {
        return true;
    }
    let said = |name: &str| headers.get(name).and_then(|v| v.to_str().ok()).map(|v| v.to_ascii_lowercase());
    said("x-forwarded-proto").is_some_and(|v| v.split(',').next().is_some_and(|p| p.trim() == "https"))
        || said("forwarded").is_some_and(|v| v.split([';', ',']).any(|kv| kv.trim() == "proto=https"))
}

fn cookie(value: &str, max_age: i64, secure: bool) -> HeaderValue {
    let s = format!("{SESSION_COOKIE}={value}; Path=/; HttpOnly; SameSite=Strict; Max-Age={max_age}{}", if secure { "; Secure" } else { "" });
    HeaderValue::from_str(&s).expect("cookie text is ASCII")
}

/// The address a request came from: the peer of its connection (the
/// listener puts it in the request's extensions).
fn client_of(parts: &axum::http::Extensions) -> Option<std::net::IpAddr> {
    parts.get::<axum::extract::ConnectInfo<std::net::SocketAddr>>().map(|c| c.0.ip())
}

/// Signing in. Throttled per account and per address ([`crate::throttle`]):
/// 429 with `Retry-After` while an account or address waits out its delay
/// or lockout; every failure and every lockout is audited.
#[utoipa::path(post, path = "/api/v1/session", tag = "session", security(), request_body = SignIn, responses((status = 200, description = "Signed in; the session cookie is set", body = Session), (status = 401, description = "Wrong name or password", body = crate::error::ErrorBody), (status = 429, description = "Too many failed attempts, or too many at once: wait `Retry-After` seconds", body = crate::error::ErrorBody)))]
pub async fn sign_in(State(st): State<AppState>, ext: axum::http::Extensions, headers: HeaderMap, ApiJson(req): ApiJson<SignIn>) -> ApiResult<Response> {
    if req.name.len() > 256 || req.password.len() > 1024 {
        return Err(ApiError::Invalid("`name` or `password`: too long".into()));
    }
    let client = client_of(&ext);
    let name = req.name.trim();
    if let Err(r) = st.throttle.check(name, client, std::time::Instant::now()) {
        let why = if r.locked { "is locked after too many failed sign-ins" } else { "has failed to sign in several times" };
        return Err(ApiError::TooMany(r.retry_after_s, format!("{} {why}: try again in {} s", r.key, r.retry_after_s)));
    }
    let Some(s) = accounts::sign_in(&st.pool, name, &req.password).await? else {
        let locked = st.throttle.failed(name, client, std::time::Instant::now());
        let who = Actor { name: crate::error::clip(name), role: Role::Viewer, credential: Credential::Token(String::new()) };
        let from = client.map_or_else(|| "an unknown address".to_string(), |a| a.to_string());
        audit::record(&st.pool, &who, Action::SignInFailed, Target::default().detail(format!("from {from}"))).await;
        for key in locked {
            let detail = format!("{key} locked for {} s after repeated failures", crate::throttle::LOCKOUT.as_secs());
            audit::record(&st.pool, &who, Action::SignInLockout, Target::default().detail(detail)).await;
        }
        return Err(ApiError::Status(StatusCode::UNAUTHORIZED, "wrong name or password".into()));
    };
    st.throttle.succeeded(name, client);
    let actor = Actor { name: s.name.clone(), role: s.role, credential: Credential::Session(crate::auth::hash(&s.secret)) };
    st.known.remember(&actor, s.expires_at);
    audit::record(&st.pool, &actor, Action::SignIn, Target::default()).await;
    let body = Session { name: s.name, role: s.role, expires_at: Some(s.expires_at) };
    let mut res = ApiJson(body).into_response();
    res.headers_mut().insert(header::SET_COOKIE, cookie(&s.secret, SESSION_LIFETIME_S as i64, over_tls(&ext, &headers)));
    res.headers_mut().insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    Ok(res)
}

#[utoipa::path(get, path = "/api/v1/session", tag = "session", responses((status = 200, description = "Who is signed in (session cookie or API token)", body = Session)))]
pub async fn current(Viewer(a): Viewer, State(st): State<AppState>) -> ApiResult<ApiJson<Session>> {
    let expires_at = match &a.credential {
        Credential::Session(h) => {
            sqlx::query_as::<_, (f64,)>("SELECT expires_at FROM sessions WHERE hash = $1").bind(h).fetch_optional(&st.pool).await?.map(|r| r.0)
        }
        Credential::Token(_) => None,
    };
    Ok(ApiJson(Session { name: a.name, role: a.role, expires_at }))
}

#[utoipa::path(delete, path = "/api/v1/session", tag = "session", responses((status = 204, description = "Signed out; the cookie is cleared")))]
pub async fn sign_out(Viewer(a): Viewer, State(st): State<AppState>, ext: axum::http::Extensions, headers: HeaderMap) -> ApiResult<Response> {
    if let Credential::Session(h) = &a.credential {
        accounts::sign_out(&st.pool, h).await?;
        st.known.forget(&a.credential);
        audit::record(&st.pool, &a, Action::SignOut, Target::default()).await;
    }
    let mut res = StatusCode::NO_CONTENT.into_response();
    res.headers_mut().insert(header::SET_COOKIE, cookie("", 0, over_tls(&ext, &headers)));
    Ok(res)
}
