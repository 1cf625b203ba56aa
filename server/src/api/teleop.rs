//! Teleoperation: one driver per robot at a time, by a lease.
//!
//! `POST /api/v1/robots/{id}/teleop` takes the lease (an operator; the
//! robot online, released, with no trial queued or running, and nobody
//! else driving); `DELETE` gives it back, or, by an admin, breaks another
//! driver's. Every take, release and break is audited, and dashboards hear
//! of it (`LiveEvent::Teleop`), so that every card shows "driven by vera".
//! The lease lives in the `robots` row, so every replica sees the same one.
//!
//! The driver's dashboard then sends `{"type": "teleop", "robot_id", "v",
//! "omega"}` over its live socket at 20 Hz ([`Driving::command`]); each is
//! passed to the agent as [`ServerMsg::Teleop`] with the robot's settings'
//! caps, and the agent applies its own rules (caps, acceleration, deadman,
//! geofence, e-stop: `aros_agent::teleop`). A lease whose driver's
//! dashboard has not driven for [`LEASE_LAPSE_S`] is free for the next
//! driver; a driver's dashboard that closes ends its leases at once.

use crate::api::extract::Operator;
use crate::api::trials::{released_and_online, robot_name};
use crate::audit::{self, Action, Target};
use crate::auth::{Actor, Role};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::live_event::LiveEvent;
use crate::state::AppState;
use crate::store::db::now;
use aros_agent::link::ServerMsg;
use aros_agent::robot_settings::RobotSettings;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Serialize;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// A lease whose driver's dashboard sent no command for this long [s] is
/// free for another driver.
pub const LEASE_LAPSE_S: f64 = 30.0;
/// How often a driving dashboard re-reads its lease (a break takes effect
/// within this) and the robot's caps.
const RECHECK: Duration = Duration::from_secs(1);
/// How often a driving dashboard marks its lease as in use.
const SEEN_EVERY: Duration = Duration::from_secs(5);

/// Who drives a robot.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Driver {
    /// The operator's name (`token <label>` for an API token).
    pub name: String,
    /// When the lease was taken [UNIX s].
    pub since: f64,
}

/// A taken lease, and the caps the robot applies to its driver's twists.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct TeleopLease {
    pub robot_id: i64,
    pub driver: Driver,
    /// Top |v| [m/s] (the robot's `teleop_max_v`).
    pub max_v: f64,
    /// Top |ω| [rad/s] (the robot's `teleop_max_omega`).
    pub max_omega: f64,
    /// How often the dashboard sends its twist [Hz].
    pub rate_hz: f64,
}

/// The stored lease columns: driver, since, last driven.
type LeaseColumns = (Option<String>, Option<f64>, Option<f64>);

/// The lease as stored, if any, and whether it is still held (not lapsed).
pub(crate) fn lease_of((driver, since, seen): LeaseColumns, at: f64) -> Option<Driver> {
    let name = driver?;
    (seen.unwrap_or(0.0) >= at - LEASE_LAPSE_S).then(|| Driver { name, since: since.unwrap_or(0.0) })
}

/// The stored lease of `robot_id` (None: no such robot).
async fn lease_row(st: &AppState, robot_id: i64) -> ApiResult<Option<LeaseColumns>> {
    Ok(sqlx::query_as("SELECT driver, driver_since, driver_seen FROM robots WHERE id = $1").bind(robot_id).fetch_optional(&st.pool).await?)
}

/// Who drives `robot_id` now, if anyone.
pub(crate) async fn driver(st: &AppState, robot_id: i64) -> ApiResult<Option<Driver>> {
    Ok(lease_row(st, robot_id).await?.and_then(|r| lease_of(r, now())))
}

/// "driven by vera": the refusal of anything else while a lease is held.
pub(crate) fn driven_by(name: &str, d: &Driver) -> ApiError {
    ApiError::Conflict(format!("robot {name} is driven by {}; they release it first, or an admin breaks the lease", d.name))
}

fn caps(settings: &RobotSettings) -> (f64, f64) {
    (settings.teleop_max_v, settings.teleop_max_omega)
}

async fn settings(st: &AppState, robot_id: i64) -> ApiResult<RobotSettings> {
    let (text,): (String,) = sqlx::query_as("SELECT settings FROM robots WHERE id = $1").bind(robot_id).fetch_one(&st.pool).await?;
    Ok(crate::api::robots::settings_of(&text))
}

#[utoipa::path(post, path = "/api/v1/robots/{id}/teleop", tag = "robots", params(("id" = i64, Path, description = "Robot id")),
    description = "Takes the robot's teleoperation lease. Then send `{\"type\": \"teleop\", \"robot_id\": ID, \"v\": V, \"omega\": W}` over `/api/v1/live` at 20 Hz; the agent zeroes the twist 250 ms after the last one.",
    responses((status = 200, description = "The lease (taken again by its holder: the same lease)", body = TeleopLease), (status = 404, description = "No such robot", body = crate::error::ErrorBody), (status = 409, description = "Offline, e-stopped, running a trial, or driven by someone else (named)", body = crate::error::ErrorBody)))]
pub async fn take(Operator(a): Operator, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<TeleopLease>> {
    let name = robot_name(&st, id).await?;
    // Its driver renews a held lease whatever the robot's state (an
    // e-stop stops the robot, not the lease).
    if let Some(d) = driver(&st, id).await?.filter(|d| d.name == a.name) {
        sqlx::query("UPDATE robots SET driver_seen = $1 WHERE id = $2 AND driver = $3").bind(now()).bind(id).bind(&a.name).execute(&st.pool).await?;
        let (max_v, max_omega) = caps(&settings(&st, id).await?);
        return Ok(ApiJson(TeleopLease { robot_id: id, driver: d, max_v, max_omega, rate_hz: 20.0 }));
    }
    released_and_online(&st, id, &name).await?;
    let busy: Option<(i64,)> =
        sqlx::query_as("SELECT id FROM trials WHERE robot_id = $1 AND status IN ('queued', 'running') LIMIT 1").bind(id).fetch_optional(&st.pool).await?;
    if let Some((trial,)) = busy {
        return Err(ApiError::Conflict(format!("robot {name} is running trial {trial}; nothing drives it while a trial runs")));
    }
    let at = now();
    let taken = sqlx::query(
        "UPDATE robots SET driver_since = CASE WHEN driver = $1 THEN driver_since ELSE $2 END, driver = $1, driver_seen = $2 \
         WHERE id = $3 AND (driver IS NULL OR driver = $1 OR driver_seen IS NULL OR driver_seen < $4)",
    )
    .bind(&a.name)
    .bind(at)
    .bind(id)
    .bind(at - LEASE_LAPSE_S)
    .execute(&st.pool)
    .await?
    .rows_affected();
    if taken == 0 {
        return Err(match driver(&st, id).await? {
            Some(d) => driven_by(&name, &d),
            None => ApiError::Conflict(format!("robot {name}'s lease changed hands; try again")),
        });
    }
    let d = driver(&st, id).await?.unwrap_or(Driver { name: a.name.clone(), since: at });
    if d.since == at {
        audit::record(&st.pool, &a, Action::TeleopTake, Target::robot(id).detail(format!("took {name}"))).await;
        st.publish(LiveEvent::Teleop { robot_id: id, driver: Some(d.name.clone()) });
    }
    let (max_v, max_omega) = caps(&settings(&st, id).await?);
    Ok(ApiJson(TeleopLease { robot_id: id, driver: d, max_v, max_omega, rate_hz: 20.0 }))
}

/// Ends `holder`'s lease of `id` (if it still holds it): the agent stops at
/// once, dashboards hear of it. True when it did.
async fn end(st: &AppState, id: i64, holder: &str) -> ApiResult<bool> {
    let n = sqlx::query("UPDATE robots SET driver = NULL, driver_since = NULL, driver_seen = NULL WHERE id = $1 AND driver = $2")
        .bind(id)
        .bind(holder)
        .execute(&st.pool)
        .await?
        .rows_affected();
    st.command(id, ServerMsg::TeleopEnd).await;
    if n > 0 {
        st.publish(LiveEvent::Teleop { robot_id: id, driver: None });
    }
    Ok(n > 0)
}

#[utoipa::path(delete, path = "/api/v1/robots/{id}/teleop", tag = "robots", params(("id" = i64, Path, description = "Robot id")),
    description = "Releases the lease (its driver), or breaks another driver's (an admin). The robot stops at once.",
    responses((status = 204, description = "No lease any longer"), (status = 403, description = "Someone else's lease, and not an admin", body = crate::error::ErrorBody), (status = 404, description = "No such robot", body = crate::error::ErrorBody)))]
pub async fn release(Operator(a): Operator, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<StatusCode> {
    let name = robot_name(&st, id).await?;
    let Some(holder) = lease_row(&st, id).await?.and_then(|r| r.0) else {
        return Ok(StatusCode::NO_CONTENT);
    };
    let (action, detail) = if holder == a.name {
        (Action::TeleopRelease, format!("released {name}"))
    } else if a.role == Role::Admin {
        (Action::TeleopBreak, format!("broke {holder}'s lease of {name}"))
    } else {
        return Err(ApiError::Forbidden(format!("robot {name} is driven by {holder}; only they or an admin can end the lease")));
    };
    if end(&st, id, &holder).await? {
        audit::record(&st.pool, &a, action, Target::robot(id).detail(detail)).await;
    }
    Ok(StatusCode::NO_CONTENT)
}

/// One driving dashboard's leases, as its live socket sees them.
#[derive(Default)]
pub struct Driving {
    robots: HashMap<i64, Permit>,
}

struct Permit {
    /// When the lease was last read, and what it said: the caps, or why not.
    checked: Instant,
    allowed: Result<(f64, f64), String>,
    seen: Instant,
    /// When this dashboard was last told why not (once a second at most).
    refused: Option<Instant>,
}

impl Driving {
    /// A twist from this dashboard's driver: sent to the agent when the
    /// driver holds the robot's lease. Returns a refusal to tell the
    /// dashboard (at most one a second per robot).
    pub async fn command(&mut self, st: &AppState, actor: &Actor, robot_id: i64, v: f64, omega: f64) -> Option<LiveEvent> {
        let stale = self.robots.get(&robot_id).is_none_or(|p| p.checked.elapsed() >= RECHECK);
        if stale {
            let read = permit(st, actor, robot_id).await;
            match (self.robots.get_mut(&robot_id), read) {
                (Some(p), Ok(allowed)) => {
                    p.checked = Instant::now();
                    p.allowed = allowed;
                }
                // The lease could not be read now (a busy database): the
                // last answer stands until the next read.
                (Some(p), Err(_)) => p.checked = Instant::now(),
                (None, read) => {
                    let allowed = read.unwrap_or_else(Err);
                    self.robots.insert(robot_id, Permit { checked: Instant::now(), allowed, seen: Instant::now(), refused: None });
                }
            }
        }
        let p = self.robots.get_mut(&robot_id)?;
        match p.allowed.clone() {
            Ok((max_v, max_omega)) => {
                if p.seen.elapsed() >= SEEN_EVERY {
                    // Off the twists' path: a slow write never delays a command.
                    p.seen = Instant::now();
                    let (pool, name) = (st.pool.clone(), actor.name.clone());
                    tokio::spawn(async move {
                        let _ = sqlx::query("UPDATE robots SET driver_seen = $1 WHERE id = $2 AND driver = $3")
                            .bind(now())
                            .bind(robot_id)
                            .bind(name)
                            .execute(&pool)
                            .await;
                    });
                }
                if !(v.is_finite() && omega.is_finite()) {
                    return Some(LiveEvent::Refused { robot_id: Some(robot_id), message: "`v` and `omega` must be finite numbers [m/s, rad/s]".into() });
                }
                st.command(robot_id, ServerMsg::Teleop { v, omega, max_v, max_omega }).await;
                None
            }
            Err(message) => {
                if p.refused.is_some_and(|r| r.elapsed() < RECHECK) {
                    return None;
                }
                p.refused = Some(Instant::now());
                Some(LiveEvent::Refused { robot_id: Some(robot_id), message })
            }
        }
    }

    /// The dashboard closed: every lease it drove ends now.
    pub async fn close(self, st: &AppState, actor: &Actor) {
        for (id, p) in self.robots {
            if p.allowed.is_ok() && matches!(end(st, id, &actor.name).await, Ok(true)) {
                audit::record(&st.pool, actor, Action::TeleopRelease, Target::robot(id).detail("the driver's dashboard closed")).await;
            }
        }
    }
}

/// Whether `actor` holds `robot_id`'s lease, with the robot's caps (or
/// why not); the outer error when the database could not be read.
async fn permit(st: &AppState, actor: &Actor, robot_id: i64) -> Result<Result<(f64, f64), String>, String> {
    let row: Option<(Option<String>, String)> = sqlx::query_as("SELECT driver, settings FROM robots WHERE id = $1")
        .bind(robot_id)
        .fetch_optional(&st.pool)
        .await
        .map_err(|e| format!("robot {robot_id}'s driver cannot be read now: {e}"))?;
    Ok(match row {
        None => Err(format!("no robot {robot_id}")),
        Some((Some(d), settings)) if d == actor.name => Ok(caps(&crate::api::robots::settings_of(&settings))),
        Some((Some(d), _)) => Err(format!("robot {robot_id} is driven by {d}")),
        Some((None, _)) => Err(format!("take robot {robot_id}'s lease first (POST /api/v1/robots/{robot_id}/teleop)")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lease_lapses_after_its_driver_stops_driving() {
        let held = (Some("vera".to_string()), Some(100.0), Some(120.0));
        assert_eq!(lease_of(held.clone(), 140.0), Some(Driver { name: "vera".into(), since: 100.0 }));
        assert_eq!(lease_of(held, 120.0 + LEASE_LAPSE_S + 0.1), None);
        assert_eq!(lease_of((None, None, None), 0.0), None);
    }
}
