//! Who is calling, and what they may do.
//!
//! Two credentials reach the service:
//! * an **API token** in `Authorization: Bearer …`, for scripts and robots,
//!   stored as its SHA-256 (`tokens`). An operator token acts with the
//!   admin role; a robot token opens only the agent link.
//! * a **browser session**: the `aros_session` cookie that signing in with
//!   a name and password sets ([`crate::accounts`]), for the dashboard.
//!
//! No credential is ever taken from a URL: a token in a URL leaks into
//! logs, history and referrers. The live WebSocket authenticates by cookie,
//! by header, or by its first message (`api::live`).
//!
//! Roles are ordered: [`Role::Viewer`] reads and may always press the
//! e-stop (stopping is always safe); [`Role::Operator`] also starts, stops
//! and releases; [`Role::Admin`] also manages accounts, tokens and
//! retention. The API's extractors check it.
//!
//! The first start creates an admin operator token (printed once), unless
//! `AROS_ADMIN_TOKEN` provides one.

use crate::store::db::now;
use crate::store::db::Pool;
use axum::http::request::Parts;
use rand::Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub fn hash(token: &str) -> String {
    hex::encode(Sha256::digest(token.as_bytes()))
}

/// A new random token with a readable prefix.
pub fn generate(prefix: &str) -> String {
    let bytes: [u8; 24] = rand::rng().random();
    format!("{prefix}_{}", hex::encode(bytes))
}

/// Labels of the admin tokens this module creates.
const ADMIN_LABEL: &str = "admin";
const ENV_ADMIN_LABEL: &str = "admin (AROS_ADMIN_TOKEN)";

/// Makes sure an operator token exists. Returns the token if it was
/// generated now (to be printed). A token given by `AROS_ADMIN_TOKEN`
/// replaces every earlier admin token (given or generated), so changing the
/// variable and restarting rotates it; other operator tokens stay.
pub async fn ensure_admin(pool: &Pool, given: Option<&str>) -> Result<Option<String>, sqlx::Error> {
    if let Some(t) = given {
        let h = hash(t.trim());
        let mut tx = pool.begin().await?;
        sqlx::query("DELETE FROM tokens WHERE role = 'operator' AND label IN ($1, $2) AND hash <> $3")
            .bind(ADMIN_LABEL)
            .bind(ENV_ADMIN_LABEL)
            .bind(&h)
            .execute(&mut *tx)
            .await?;
        sqlx::query("INSERT INTO tokens (hash, role, label, created_at) VALUES ($1, 'operator', $2, $3) ON CONFLICT DO NOTHING")
            .bind(&h)
            .bind(ENV_ADMIN_LABEL)
            .bind(now())
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        return Ok(None);
    }
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM tokens WHERE role = 'operator'").fetch_one(pool).await?;
    if n > 0 {
        return Ok(None);
    }
    let t = generate("aros_op");
    sqlx::query("INSERT INTO tokens (hash, role, label, created_at) VALUES ($1, 'operator', $2, $3)")
        .bind(hash(&t))
        .bind(ADMIN_LABEL)
        .bind(now())
        .execute(pool)
        .await?;
    Ok(Some(t))
}

/// What a person may do; each role includes the ones before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Reads everything, and may press the e-stop.
    Viewer,
    /// Also starts and stops trials and simulations, releases e-stops,
    /// adds orchards and paths, and annotates trials.
    Operator,
    /// Also manages operator accounts, API tokens and retention.
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Operator => "operator",
            Role::Admin => "admin",
        }
    }

    pub fn parse(s: &str) -> Option<Role> {
        match s {
            "viewer" => Some(Role::Viewer),
            "operator" => Some(Role::Operator),
            "admin" => Some(Role::Admin),
            _ => None,
        }
    }
}

/// The credential a request came with, by its stored hash, so that a long
/// session (the live stream) can end when it is revoked.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Credential {
    Token(String),
    Session(String),
}

/// A person (or script) acting on the fleet, as the audit log names them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Actor {
    /// An operator's name, or `token <label>` for an API token.
    pub name: String,
    pub role: Role,
    pub credential: Credential,
}

/// Who is calling.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Principal {
    Person(Actor),
    /// A robot, and the token it used (a session re-checks it once attached).
    Robot(i64, Credential),
}

/// The session cookie's name.
pub const SESSION_COOKIE: &str = "aros_session";

/// The bearer token of a request. The scheme is case-insensitive (RFC 7235).
pub fn bearer_of(parts: &Parts) -> Option<&str> {
    let h = parts.headers.get(axum::http::header::AUTHORIZATION)?.to_str().ok()?.trim();
    let (scheme, rest) = h.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim()).filter(|t| !t.is_empty())
}

/// The session cookie's secret, from any `Cookie` header (RFC 6265 §5.4).
pub fn session_of(parts: &Parts) -> Option<&str> {
    parts
        .headers
        .get_all(axum::http::header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|kv| kv.trim().strip_prefix(SESSION_COOKIE)?.strip_prefix('='))
        .filter(|s| !s.is_empty())
}

/// The principal of an API token.
pub async fn by_token(pool: &Pool, token: &str) -> Result<Option<Principal>, sqlx::Error> {
    let h = hash(token);
    let row: Option<(String, Option<i64>, String)> =
        sqlx::query_as("SELECT role, robot_id, label FROM tokens WHERE hash = $1").bind(&h).fetch_optional(pool).await?;
    Ok(match row {
        Some((role, _, label)) if role == "operator" => {
            Some(Principal::Person(Actor { name: format!("token {label}"), role: Role::Admin, credential: Credential::Token(h) }))
        }
        Some((_, Some(id), _)) => Some(Principal::Robot(id, Credential::Token(h))),
        _ => None,
    })
}

/// The person of a live browser session, and when the session ends [UNIX s].
pub async fn by_session(pool: &Pool, secret: &str) -> Result<Option<(Actor, f64)>, sqlx::Error> {
    let h = hash(secret);
    let row: Option<(String, String, f64)> =
        sqlx::query_as("SELECT o.name, o.role, s.expires_at FROM sessions s JOIN operators o ON o.id = s.operator_id WHERE s.hash = $1 AND s.expires_at > $2")
            .bind(&h)
            .bind(now())
            .fetch_optional(pool)
            .await?;
    Ok(row.and_then(|(name, role, until)| Some((Actor { name, role: Role::parse(&role)?, credential: Credential::Session(h) }, until))))
}

/// The credential's stored hash a request carries: its bearer token's if
/// it sends one, else its session cookie's.
pub fn credential_of(parts: &Parts) -> Option<Credential> {
    match bearer_of(parts) {
        Some(t) => Some(Credential::Token(hash(t))),
        None => session_of(parts).map(|s| Credential::Session(hash(s))),
    }
}

/// How long a token seen valid stays known to [`KnownCredentials`] [s].
pub const KNOWN_TOKEN_S: f64 = 12.0 * 3600.0;
/// The most credentials [`KnownCredentials`] keeps.
const KNOWN_MAX: usize = 4096;

/// The people whose credentials this replica has seen valid, so that the
/// e-stop ([`Stopper`]) needs no database read, and works while the
/// database is down. Only the e-stop trusts it: pressing it with a
/// credential revoked a moment ago stops robots, which is always safe.
#[derive(Clone, Default)]
pub struct KnownCredentials(std::sync::Arc<std::sync::Mutex<std::collections::HashMap<Credential, (Actor, f64)>>>);

impl KnownCredentials {
    /// Remembers a credential seen valid until `until` [UNIX s].
    pub fn remember(&self, actor: &Actor, until: f64) {
        let mut m = self.0.lock().expect("credentials lock");
        if m.len() >= KNOWN_MAX {
            let t = now();
            m.retain(|_, (_, u)| *u > t);
            if m.len() >= KNOWN_MAX {
                m.clear();
            }
        }
        m.insert(actor.credential.clone(), (actor.clone(), until));
    }

    pub fn get(&self, c: &Credential) -> Option<Actor> {
        let m = self.0.lock().expect("credentials lock");
        m.get(c).filter(|(_, until)| *until > now()).map(|(a, _)| a.clone())
    }

    /// Forgets one credential (signed out, revoked).
    pub fn forget(&self, c: &Credential) {
        self.0.lock().expect("credentials lock").remove(c);
    }

    /// Forgets every credential (accounts changed).
    pub fn forget_all(&self) {
        self.0.lock().expect("credentials lock").clear();
    }
}

/// Whether a credential is still valid (not revoked, not signed out, not expired).
pub async fn still_valid(pool: &Pool, credential: &Credential) -> Result<bool, sqlx::Error> {
    let row: Option<(i64,)> = match credential {
        Credential::Token(h) => sqlx::query_as("SELECT 1 FROM tokens WHERE hash = $1").bind(h).fetch_optional(pool).await?,
        Credential::Session(h) => sqlx::query_as("SELECT 1 FROM sessions WHERE hash = $1 AND expires_at > $2").bind(h).bind(now()).fetch_optional(pool).await?,
    };
    Ok(row.is_some())
}
