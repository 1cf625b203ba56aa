//! Sign-in throttling, per account and per client address.
//!
//! The first [`FREE_FAILURES`] wrong passwords cost nothing more than the
//! Argon2 check. Each further failure doubles the wait before the next
//! attempt is heard, from [`DELAY_FIRST`] up to [`DELAY_MAX`]; an attempt
//! that comes sooner is answered 429 with `Retry-After`, without running
//! Argon2 at all. [`LOCKOUT_FAILURES`] failures lock the account (or the
//! address) for [`LOCKOUT`], with an audit entry; every failure is audited
//! by the caller. A success clears the account's record and the address's.
//! A record is forgotten [`FORGET_AFTER`] after its last failure, and at
//! most [`MAX_RECORDS`] are kept, so a flood of names cannot grow memory.
//!
//! Throttling is clocked by [`std::time::Instant`] values the caller
//! passes in, so that the rules are plain, testable functions of time.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// An account's failures before the first delay.
pub const FREE_FAILURES: u32 = 3;
/// An address's (many people may share one, behind a NAT).
pub const CLIENT_FREE_FAILURES: u32 = 10;
/// The delay after the first failure past [`FREE_FAILURES`].
pub const DELAY_FIRST: Duration = Duration::from_secs(1);
/// The longest delay between two attempts short of a lockout.
pub const DELAY_MAX: Duration = Duration::from_secs(60);
/// Failures that lock an account.
pub const LOCKOUT_FAILURES: u32 = 10;
/// Failures that lock an address.
pub const CLIENT_LOCKOUT_FAILURES: u32 = 50;
/// How long a lockout lasts.
pub const LOCKOUT: Duration = Duration::from_secs(15 * 60);
/// A record's life after its last failure.
pub const FORGET_AFTER: Duration = Duration::from_secs(3600);
/// Records kept at most (the oldest go first past it).
pub const MAX_RECORDS: usize = 10_000;

/// Who an attempt's failures count against.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Key {
    /// The account's name, as typed (trimmed).
    Account(String),
    Client(IpAddr),
}

impl Key {
    /// Failures before the first delay, and failures that lock.
    fn limits(&self) -> (u32, u32) {
        match self {
            Key::Account(_) => (FREE_FAILURES, LOCKOUT_FAILURES),
            Key::Client(_) => (CLIENT_FREE_FAILURES, CLIENT_LOCKOUT_FAILURES),
        }
    }
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Key::Account(n) => write!(f, "account {n}"),
            Key::Client(a) => write!(f, "address {a}"),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Record {
    failures: u32,
    last: Instant,
}

impl Record {
    /// When the next attempt on `key` is heard.
    fn next_allowed(&self, key: &Key) -> Instant {
        let (free, lockout) = key.limits();
        if self.failures >= lockout {
            return self.last + LOCKOUT;
        }
        match self.failures.checked_sub(free) {
            None | Some(0) => self.last,
            Some(k) => self.last + DELAY_FIRST.saturating_mul(1 << (k - 1).min(16)).min(DELAY_MAX),
        }
    }
}

/// An attempt that is not heard now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refused {
    /// Whole seconds until it would be, for `Retry-After` (at least 1).
    pub retry_after_s: u64,
    pub locked: bool,
    pub key: Key,
}

/// The throttle's records; one per service.
#[derive(Default)]
pub struct Throttle {
    records: Mutex<HashMap<Key, Record>>,
}

impl Throttle {
    /// Whether an attempt on `account` from `client` is heard at `now`.
    pub fn check(&self, account: &str, client: Option<IpAddr>, now: Instant) -> Result<(), Refused> {
        let records = self.records.lock().expect("throttle lock");
        for key in keys(account, client) {
            if let Some(r) = records.get(&key) {
                let at = r.next_allowed(&key);
                if at > now {
                    let secs = (at - now).as_secs_f64().ceil().max(1.0) as u64;
                    return Err(Refused { retry_after_s: secs, locked: r.failures >= key.limits().1, key });
                }
            }
        }
        Ok(())
    }

    /// Counts a failure; returns the keys this failure locked.
    pub fn failed(&self, account: &str, client: Option<IpAddr>, now: Instant) -> Vec<Key> {
        let mut records = self.records.lock().expect("throttle lock");
        if records.len() >= MAX_RECORDS {
            records.retain(|_, r| now.saturating_duration_since(r.last) < FORGET_AFTER);
            while records.len() >= MAX_RECORDS {
                let Some(oldest) = records.iter().min_by_key(|(_, r)| r.last).map(|(k, _)| k.clone()) else { break };
                records.remove(&oldest);
            }
        }
        let mut locked = Vec::new();
        for key in keys(account, client) {
            let r = records.entry(key.clone()).or_insert(Record { failures: 0, last: now });
            if now.saturating_duration_since(r.last) >= FORGET_AFTER {
                r.failures = 0;
            }
            r.failures += 1;
            r.last = now;
            if r.failures == key.limits().1 {
                locked.push(key);
            }
        }
        locked
    }

    /// Clears the records of a successful sign-in.
    pub fn succeeded(&self, account: &str, client: Option<IpAddr>) {
        let mut records = self.records.lock().expect("throttle lock");
        for key in keys(account, client) {
            records.remove(&key);
        }
    }
}

fn keys(account: &str, client: Option<IpAddr>) -> impl Iterator<Item = Key> {
    std::iter::once(Key::Account(account.trim().to_string())).chain(client.map(Key::Client))
}

#[cfg(test)]
mod tests {
    use super::*;

    const IP: Option<IpAddr> = Some(IpAddr::V4(std::net::Ipv4Addr::new(127, 0, 0, 9)));

    #[test]
    fn delays_double_after_the_free_failures_then_lock_the_account() {
        let th = Throttle::default();
        let t0 = Instant::now();
        let mut t = t0;
        for _ in 0..FREE_FAILURES {
            assert!(th.check("ana", IP, t).is_ok());
            assert!(th.failed("ana", IP, t).is_empty());
        }
        assert!(th.check("ana", IP, t).is_ok(), "the free failures add no delay");
        let mut waits = Vec::new();
        for n in FREE_FAILURES + 1..LOCKOUT_FAILURES {
            th.failed("ana", IP, t);
            let r = th.check("ana", IP, t).unwrap_err();
            assert!(!r.locked);
            waits.push(r.retry_after_s);
            // Heard again exactly when the delay is over.
            let d = DELAY_FIRST.saturating_mul(1 << (n - FREE_FAILURES - 1)).min(DELAY_MAX);
            assert!(th.check("ana", IP, t + d - Duration::from_millis(1)).is_err());
            t += d;
            assert!(th.check("ana", IP, t).is_ok());
        }
        assert_eq!(waits, [1, 2, 4, 8, 16, 32]);
        let locked = th.failed("ana", IP, t);
        assert_eq!(locked, [Key::Account("ana".into())]);
        let r = th.check("ana", IP, t + Duration::from_secs(60)).unwrap_err();
        assert!(r.locked);
        assert!(th.check("ana", IP, t + LOCKOUT).is_ok(), "a lockout ends");
        // Another account is not affected, from the same address either
        // (it has failed fewer times than an address may).
        assert!(th.check("otto", IP, t).is_ok());
    }

    #[test]
    fn a_success_clears_and_records_stay_bounded() {
        let th = Throttle::default();
        let t = Instant::now();
        for _ in 0..FREE_FAILURES + 2 {
            th.failed("ana", IP, t);
        }
        assert!(th.check("ana", IP, t).is_err());
        th.succeeded("ana", IP);
        assert!(th.check("ana", IP, t).is_ok());
        for i in 0..MAX_RECORDS + 50 {
            th.failed(&format!("name {i}"), None, t + Duration::from_millis(i as u64));
        }
        assert!(th.records.lock().unwrap().len() <= MAX_RECORDS);
    }
}
