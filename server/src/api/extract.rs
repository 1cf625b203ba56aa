//! Who is calling a handler, and with which role: the extractors every
//! handler takes ([`Viewer`], [`Operator`], [`Admin`], the e-stop's
//! [`Stopper`], the agent link's [`Robot`]), each answering an HTTP error
//! when the caller may not. What a credential is and how it is checked is
//! [`crate::auth`]'s.

use crate::auth::{bearer_of, by_session, by_token, credential_of, session_of, Actor, Credential, Principal, Role, KNOWN_TOKEN_S};
use crate::error::ApiError;
use crate::state::AppState;
use crate::store::db::now;
use axum::extract::FromRequestParts;
use axum::http::request::Parts;

/// The caller of a request: its bearer token if it sends one, else its
/// session cookie.
pub async fn principal(state: &AppState, parts: &Parts) -> Result<Principal, ApiError> {
    if let Some(token) = bearer_of(parts) {
        let p = by_token(&state.pool, token).await?.ok_or(ApiError::Unauthorized)?;
        if let Principal::Person(a) = &p {
            state.known.remember(a, now() + KNOWN_TOKEN_S);
        }
        return Ok(p);
    }
    let secret = session_of(parts).ok_or(ApiError::Unauthorized)?;
    let (actor, until) = by_session(&state.pool, secret).await?.ok_or(ApiError::Unauthorized)?;
    state.known.remember(&actor, until);
    Ok(Principal::Person(actor))
}

/// The person calling, who must hold at least `needed`.
async fn person(state: &AppState, parts: &Parts, needed: Role) -> Result<Actor, ApiError> {
    match principal(state, parts).await? {
        Principal::Person(a) if a.role >= needed => Ok(a),
        Principal::Person(a) => Err(ApiError::Forbidden(format!("{} is signed in as {}; this needs the {} role", a.name, a.role.as_str(), needed.as_str()))),
        Principal::Robot(..) => Err(ApiError::Forbidden("robot tokens may only use the agent link".into())),
    }
}

macro_rules! role_extractor {
    ($(#[$doc:meta])* $name:ident, $role:expr) => {
        $(#[$doc])*
        pub struct $name(pub Actor);

        impl FromRequestParts<AppState> for $name {
            type Rejection = ApiError;
            async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
                person(state, parts, $role).await.map($name)
            }
        }
    };
}

role_extractor!(
    /// Extractor: anyone signed in (viewer or above).
    Viewer,
    Role::Viewer
);
role_extractor!(
    /// Extractor: the operator role or above.
    Operator,
    Role::Operator
);
role_extractor!(
    /// Extractor: the admin role.
    Admin,
    Role::Admin
);

/// Extractor for the e-stop: anyone signed in, like [`Viewer`], but taken
/// from [`KnownCredentials`] when this replica has seen the credential
/// valid, with no database read: the e-stop never waits on storage.
pub struct Stopper(pub Actor);

impl FromRequestParts<AppState> for Stopper {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        if let Some(a) = credential_of(parts).and_then(|c| state.known.get(&c)) {
            return Ok(Stopper(a));
        }
        person(state, parts, Role::Viewer).await.map(Stopper)
    }
}

/// Extractor for the agent link: a robot's token.
pub struct Robot(pub i64, pub Credential);

impl FromRequestParts<AppState> for Robot {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        match principal(state, parts).await? {
            Principal::Robot(id, credential) => Ok(Robot(id, credential)),
            Principal::Person(_) => Err(ApiError::Forbidden("the agent link takes a robot token".into())),
        }
    }
}
