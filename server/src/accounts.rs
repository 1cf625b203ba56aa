//! Named operator accounts: Argon2id password hashes, the first admin
//! account, and browser sessions.
//!
//! Passwords are hashed with the `argon2` crate's defaults (Argon2id,
//! 19 MiB, 2 passes, 1 lane: OWASP's recommended minimum) into PHC strings,
//! on the blocking pool, a bounded number at once ([`hashing`]), so that a
//! sign-in never stalls the agent link and a flood of them cannot grow memory. A
//! session is a random 192-bit secret, stored as its SHA-256 like an API
//! token, valid for [`SESSION_LIFETIME`].

use crate::auth::{generate, hash, Role};
use crate::store::db::now;
use crate::store::db::Pool;
use argon2::password_hash::{PasswordHash, PasswordHasher, SaltString};
use argon2::Argon2;
use rand::Rng;

/// How long a sign-in lasts: a field day.
pub const SESSION_LIFETIME_S: f64 = 12.0 * 3600.0;

/// The first admin account's name.
pub const ADMIN_NAME: &str = "admin";

/// Shortest and longest password taken.
pub const PASSWORD_CHARS: std::ops::RangeInclusive<usize> = 8..=256;

/// Why an account operation failed.
#[derive(Debug, thiserror::Error)]
pub enum AccountError {
    #[error("`name`: {0}")]
    Name(String),
    #[error("`password`: must be {min}–{max} characters", min = PASSWORD_CHARS.start(), max = PASSWORD_CHARS.end())]
    Password,
    #[error("password hashing failed: {0}")]
    Hash(String),
    #[error("too many sign-ins at once; try again in a second")]
    Busy,
    #[error(transparent)]
    Storage(#[from] sqlx::Error),
}

/// An account's name: 1–64 characters, letters, digits, `.`, `_`, `-` and
/// inner spaces (it is shown in the audit log and beside every action).
pub fn check_name(name: &str) -> Result<&str, AccountError> {
    let n = name.trim();
    if n.is_empty() || n.chars().count() > 64 {
        return Err(AccountError::Name("1–64 characters".into()));
    }
    if let Some(c) = n.chars().find(|c| !(c.is_alphanumeric() || matches!(c, '.' | '_' | '-' | ' '))) {
        return Err(AccountError::Name(format!("`{c}` is not allowed; use letters, digits, spaces, `.`, `_` or `-`")));
    }
    Ok(n)
}

pub fn check_password(p: &str) -> Result<(), AccountError> {
    if PASSWORD_CHARS.contains(&p.chars().count()) {
        Ok(())
    } else {
        Err(AccountError::Password)
    }
}

/// The PHC string of `password` (blocking: call on the blocking pool).
pub fn hash_password(password: &str) -> Result<String, AccountError> {
    let salt_bytes: [u8; 16] = rand::rng().random();
    let salt = SaltString::encode_b64(&salt_bytes).map_err(|e| AccountError::Hash(e.to_string()))?;
    Ok(Argon2::default().hash_password(password.as_bytes(), &salt).map_err(|e| AccountError::Hash(e.to_string()))?.to_string())
}

/// Whether `password` matches a stored PHC string (blocking). Argon2's
/// memory is this thread's own buffer, kept from call to call
/// ([`with_blocks`]), so a hasher thread allocates it once, not 19 MiB per
/// attempt. The comparison is constant-time (`Output`'s equality).
pub fn verify_password(password: &str, phc: &str) -> bool {
    let verify = || -> Option<bool> {
        let h = PasswordHash::new(phc).ok()?;
        let (salt, expected) = (h.salt?, h.hash?);
        let params = argon2::Params::try_from(&h).ok()?;
        let algorithm = argon2::Algorithm::try_from(h.algorithm).ok()?;
        let version = match h.version {
            Some(v) => argon2::Version::try_from(v).ok()?,
            None => argon2::Version::default(),
        };
        let mut salt_buf = [0u8; 64];
        let salt = salt.decode_b64(&mut salt_buf).ok()?;
        let mut out = vec![0u8; expected.len()];
        let blocks = params.block_count();
        let argon = Argon2::new(algorithm, version, params);
        with_blocks(blocks, |memory| argon.hash_password_into_with_memory(password.as_bytes(), salt, &mut out, memory)).ok()?;
        Some(argon2::password_hash::Output::new(&out).ok()? == expected)
    };
    verify().unwrap_or(false)
}

/// Runs `f` on this thread's Argon2 memory, grown to `blocks` blocks and
/// kept for the next call.
fn with_blocks<T>(blocks: usize, f: impl FnOnce(&mut [argon2::Block]) -> T) -> T {
    thread_local! {
        static MEMORY: std::cell::RefCell<Vec<argon2::Block>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    MEMORY.with_borrow_mut(|m| {
        if m.len() < blocks {
            m.resize(blocks, argon2::Block::default());
        }
        f(&mut m[..blocks])
    })
}

/// A hash to verify against when the name is unknown, so that a wrong name
/// takes as long as a wrong password.
pub fn decoy_hash() -> &'static str {
    static DECOY: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    DECOY.get_or_init(|| hash_password("not the password of anyone").unwrap_or_default())
}

/// Argon2 runs at most this many at once, one per core: each takes
/// 19 MiB, so memory stays bounded however many attempts come.
pub fn hashers() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2)
}

/// Attempts that may wait for a hasher; past them an attempt is refused
/// with [`AccountError::Busy`] (429 with `Retry-After`).
pub const HASH_QUEUE: usize = 32;

/// Argon2 work waiting for, or running on, a hasher thread.
type Job = Box<dyn FnOnce() + Send>;

struct Hashing {
    jobs: std::sync::Mutex<std::sync::mpsc::Sender<Job>>,
    /// Attempts running or waiting.
    admitted: std::sync::atomic::AtomicUsize,
}

/// The hashers: [`hashers`] threads of their own, started at first use.
/// Not the blocking pool: its threads come and go, and each thread that
/// ran Argon2 once kept its 19 MiB in its own malloc arena (500 attempts
/// at once held 360 MiB afterwards); a fixed set of threads keeps at most
/// one such arena each.
fn hashing_pool() -> &'static Hashing {
    static POOL: std::sync::OnceLock<Hashing> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        let (tx, rx) = std::sync::mpsc::channel::<Job>();
        let rx = std::sync::Arc::new(std::sync::Mutex::new(rx));
        for i in 0..hashers() {
            let rx = rx.clone();
            let spawned = std::thread::Builder::new().name(format!("aros-argon2-{i}")).spawn(move || loop {
                let job = rx.lock().map(|r| r.recv());
                match job {
                    Ok(Ok(job)) => job(),
                    _ => return,
                }
            });
            if let Err(e) = spawned {
                tracing::error!(hasher = i, error = %e, "cannot start a password hasher");
            }
        }
        Hashing { jobs: std::sync::Mutex::new(tx), admitted: Default::default() }
    })
}

/// Leaves the admitted count when the attempt ends, however it ends.
struct Admitted(&'static Hashing);

impl Drop for Admitted {
    fn drop(&mut self) {
        self.0.admitted.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
    }
}

/// Runs Argon2 work on the hasher threads, at most [`hashers`] at once and
/// [`HASH_QUEUE`] more waiting, off the async workers.
pub async fn hashing<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T, AccountError> {
    use std::sync::atomic::Ordering;
    let pool = hashing_pool();
    if pool.admitted.fetch_add(1, Ordering::SeqCst) >= hashers() + HASH_QUEUE {
        pool.admitted.fetch_sub(1, Ordering::SeqCst);
        return Err(AccountError::Busy);
    }
    let _admitted = Admitted(pool);
    let (tx, rx) = tokio::sync::oneshot::channel();
    let job: Job = Box::new(move || {
        let _ = tx.send(f());
    });
    pool.jobs.lock().map_err(|e| AccountError::Hash(e.to_string()))?.send(job).map_err(|_| AccountError::Hash("the password hashers stopped".into()))?;
    rx.await.map_err(|_| AccountError::Hash("a password hasher failed".into()))
}

/// Makes sure an admin account exists. `AROS_ADMIN_PASSWORD` sets (and at
/// every start resets) the password of the account `admin`, creating it if
/// needed; a password that differs from the stored one ends the account's
/// sessions. Without it, a first start with no accounts creates `admin` with
/// a random password, returned to be printed once.
pub async fn ensure_admin_account(pool: &Pool, given: Option<&str>) -> Result<Option<String>, AccountError> {
    if let Some(p) = given {
        check_password(p)?;
        let stored: Option<(String, String)> =
            sqlx::query_as("SELECT password_hash, role FROM operators WHERE name = $1").bind(ADMIN_NAME).fetch_optional(pool).await?;
        let p = p.to_string();
        if let Some((phc, role)) = stored {
            let q = p.clone();
            if role == Role::Admin.as_str() && hashing(move || verify_password(&q, &phc)).await? {
                return Ok(None);
            }
        }
        let phc = hashing(move || hash_password(&p)).await??;
        let mut tx = pool.begin().await?;
        sqlx::query(
            "INSERT INTO operators (name, role, password_hash, created_at) VALUES ($1, 'admin', $2, $3) \
             ON CONFLICT(name) DO UPDATE SET password_hash = excluded.password_hash, role = 'admin'",
        )
        .bind(ADMIN_NAME)
        .bind(phc)
        .bind(now())
        .execute(&mut *tx)
        .await?;
        // A new password ends the sessions signed in with the old one.
        sqlx::query("DELETE FROM sessions WHERE operator_id IN (SELECT id FROM operators WHERE name = $1)").bind(ADMIN_NAME).execute(&mut *tx).await?;
        tx.commit().await?;
        return Ok(None);
    }
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM operators").fetch_one(pool).await?;
    if n > 0 {
        return Ok(None);
    }
    let password = generate("aros").replace('_', "-");
    let p = password.clone();
    let phc = hashing(move || hash_password(&p)).await??;
    sqlx::query("INSERT INTO operators (name, role, password_hash, created_at) VALUES ($1, 'admin', $2, $3)")
        .bind(ADMIN_NAME)
        .bind(phc)
        .bind(now())
        .execute(pool)
        .await?;
    Ok(Some(password))
}

/// A signed-in account.
#[derive(Debug, Clone)]
pub struct SignedIn {
    pub operator_id: i64,
    pub name: String,
    pub role: Role,
    /// The cookie's secret (shown only in `Set-Cookie`).
    pub secret: String,
    /// UNIX seconds.
    pub expires_at: f64,
}

/// Checks a name and password; on a match opens a session. `None` for a
/// wrong name or password (the caller says which of neither).
pub async fn sign_in(pool: &Pool, name: &str, password: &str) -> Result<Option<SignedIn>, AccountError> {
    let row: Option<(i64, String, String, String)> =
        sqlx::query_as("SELECT id, name, role, password_hash FROM operators WHERE name = $1").bind(name.trim()).fetch_optional(pool).await?;
    let phc = row.as_ref().map(|r| r.3.clone());
    let p = password.to_string();
    // The decoy is made on a hasher thread too, the first time it is needed.
    let ok = hashing(move || match &phc {
        Some(h) => verify_password(&p, h),
        None => verify_password(&p, decoy_hash()),
    })
    .await?;
    let Some((operator_id, name, role, _)) = row.filter(|_| ok) else {
        return Ok(None);
    };
    let role = Role::parse(&role).unwrap_or(Role::Viewer);
    let secret = generate("aros_session");
    let t = now();
    let expires_at = t + SESSION_LIFETIME_S;
    sqlx::query("DELETE FROM sessions WHERE expires_at <= $1").bind(t).execute(pool).await?;
    sqlx::query("INSERT INTO sessions (hash, operator_id, created_at, expires_at) VALUES ($1, $2, $3, $4)")
        .bind(hash(&secret))
        .bind(operator_id)
        .bind(t)
        .bind(expires_at)
        .execute(pool)
        .await?;
    Ok(Some(SignedIn { operator_id, name, role, secret, expires_at }))
}

/// Ends a session (signing out).
pub async fn sign_out(pool: &Pool, session_hash: &str) -> Result<(), sqlx::Error> {
    sqlx::query("DELETE FROM sessions WHERE hash = $1").bind(session_hash).execute(pool).await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_password_verifies_against_its_own_hash_only() {
        let h = hash_password("correct horse battery").unwrap();
        assert!(h.starts_with("$argon2id$"), "{h}");
        assert!(verify_password("correct horse battery", &h));
        assert!(!verify_password("correct horse batterz", &h));
        assert!(!verify_password("correct horse battery", "not a phc string"));
        // Salted: the same password hashes differently.
        assert_ne!(h, hash_password("correct horse battery").unwrap());
    }

    #[test]
    fn names_and_passwords_are_checked_with_the_field_named() {
        assert_eq!(check_name("  Ana María ").unwrap(), "Ana María");
        assert!(check_name("").unwrap_err().to_string().starts_with("`name`"));
        assert!(check_name("a<b").unwrap_err().to_string().contains("`<`"));
        assert!(check_name(&"x".repeat(65)).is_err());
        assert!(check_password("short").unwrap_err().to_string().starts_with("`password`"));
        assert!(check_password("long enough").is_ok());
    }
}
