//! Robots: registered by an operator, which returns the robot's token
//! (shown once, stored hashed). The agent link that reports live status
//! arrives with `/api/v1/agent`.

use crate::api::extract::{Admin, Operator, Stopper, Viewer};
use crate::audit::{self, Action, Target};
use crate::auth::{generate, hash};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::safety::{Latch, Stored};
use crate::state::AppState;
use crate::store::db::now;
use aros_agent::link::LiveStatus;
use aros_agent::readiness::Readiness;
use aros_agent::robot_settings::RobotSettings;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};

/// `POST /api/v1/robots`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Register {
    /// 1–100 characters of letters, digits, `-`, `_`, `.`; unique.
    pub name: String,
}

/// A registered robot and its token.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct RegisteredRobot {
    pub id: i64,
    pub name: String,
    /// The robot's token for the agent link: shown only here.
    pub token: String,
}

/// Whether the robot's agent holds a link now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Link {
    Online,
    Offline,
}

/// Nothing reported yet: `{}` (no properties, so that it is never a
/// reported status too).
#[derive(Debug, Serialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NoStatus {}

/// The latest live status the agent reported, or `{}` before its first.
#[derive(Debug, Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum RobotStatus {
    Reported(LiveStatus),
    None(NoStatus),
}

/// A robot as listed.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Robot {
    pub id: i64,
    pub name: String,
    pub link: Link,
    /// When the agent last sent anything [UNIX s].
    pub last_seen: Option<f64>,
    /// The e-stop latch.
    pub estop: bool,
    pub status: RobotStatus,
    /// Its settings: the readiness checks' limits.
    pub settings: RobotSettings,
    /// Who teleoperates it now, if anyone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub driver: Option<crate::api::teleop::Driver>,
}

/// An e-stop's result. The command went to the robot before anything was
/// stored; `stored` says whether the latch is in the database yet (when
/// not, it is retried until it is, and sent again at the robot's next
/// hello meanwhile).
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct EstopResult {
    pub robot_id: i64,
    /// The robot's latch: always true after an e-stop.
    pub estop: bool,
    /// Whether the robot's agent was online to get it.
    pub delivered: bool,
    /// Whether the latch is stored.
    pub stored: bool,
}

/// The fleet-wide e-stop's result.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct FleetEstop {
    /// Every robot latched in the database; while `stored` is false, the
    /// robots it reached (the rest are latched when the store recovers).
    pub latched: Vec<i64>,
    /// The robots whose agents were online to get it.
    pub delivered: Vec<i64>,
    /// Whether the latch is stored for every robot.
    pub stored: bool,
}

/// How long an e-stop's answer waits for its latch to be stored; the
/// command itself never waits.
pub const STORE_WAIT: std::time::Duration = std::time::Duration::from_secs(1);

/// How long a release waits for the latches before it to be stored.
pub const RELEASE_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

/// The first attempt's outcome of a latch's store, waited for at most
/// [`STORE_WAIT`].
async fn first_store(rx: tokio::sync::oneshot::Receiver<Stored>) -> Stored {
    match tokio::time::timeout(STORE_WAIT, rx).await {
        Ok(Ok(s)) => s,
        Ok(Err(_)) => Stored::Retrying("the latch store stopped".into()),
        Err(_) => Stored::Retrying("the database is slow".into()),
    }
}

#[utoipa::path(post, path = "/api/v1/robots", tag = "robots", request_body = Register, responses((status = 201, description = "The robot and its token (shown once)", body = RegisteredRobot), (status = 409, description = "Name taken")))]
pub async fn register(Admin(a): Admin, State(st): State<AppState>, ApiJson(r): ApiJson<Register>) -> ApiResult<(StatusCode, ApiJson<RegisteredRobot>)> {
    let name = r.name.trim();
    if name.is_empty() || name.len() > 100 || !name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
        return Err(ApiError::Invalid("`name`: 1–100 characters of letters, digits, - _ .".into()));
    }
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
    let exists: Option<(i64,)> = sqlx::query_as("SELECT id FROM robots WHERE name = $1").bind(name).fetch_optional(&mut *tx).await?;
    if exists.is_some() {
        return Err(ApiError::Conflict(format!("a robot named `{name}` is already registered")));
    }
    let id =
        sqlx::query_scalar::<_, i64>("INSERT INTO robots (name, created_at) VALUES ($1, $2) RETURNING id").bind(name).bind(now()).fetch_one(&mut *tx).await?;
    let token = generate("aros_robot");
    sqlx::query("INSERT INTO tokens (hash, role, robot_id, label, created_at) VALUES ($1, 'robot', $2, $3, $4)")
        .bind(hash(&token))
        .bind(id)
        .bind(name)
        .bind(now())
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    audit::record(&st.pool, &a, Action::RobotRegister, Target::robot(id).detail(name)).await;
    Ok((StatusCode::CREATED, ApiJson(RegisteredRobot { id, name: name.to_string(), token })))
}

/// `id, name, last_seen, estop, status, settings, driver, driver_since,
/// driver_seen` of a robot.
type RobotColumns = (i64, String, Option<f64>, i64, String, String, Option<String>, Option<f64>, Option<f64>);

/// The columns [`RobotColumns`] reads.
const ROBOT_COLUMNS: &str = "id, name, last_seen, estop, status, settings, driver, driver_since, driver_seen";

/// Stored settings: the fields changed from their defaults, over the defaults.
pub(crate) fn settings_of(text: &str) -> RobotSettings {
    serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(text).ok().and_then(|m| RobotSettings::default().patched(&m).ok()).unwrap_or_default()
}

fn robot(online: &std::collections::HashSet<i64>, (id, name, last_seen, estop, status, settings, driver, since, seen): RobotColumns) -> Robot {
    let status = serde_json::from_str::<LiveStatus>(&status).map(RobotStatus::Reported).unwrap_or(RobotStatus::None(NoStatus {}));
    Robot {
        id,
        name,
        link: if online.contains(&id) { Link::Online } else { Link::Offline },
        last_seen,
        estop: estop != 0,
        status,
        settings: settings_of(&settings),
        driver: crate::api::teleop::lease_of((driver, since, seen), now()),
    }
}

/// Latching e-stop: sent to the agent first (which stops the motors within
/// one motor period and ends its trial), then stored, and re-sent when the
/// agent reconnects. Anyone signed in may press it, a viewer too: stopping
/// is always safe. It never waits on storage ([`crate::safety`]).
#[utoipa::path(post, path = "/api/v1/robots/{id}/estop", tag = "robots", params(("id" = i64, Path, description = "Robot id")), responses((status = 200, description = "Sent and latched; `delivered` says whether the agent was online, `stored` whether the latch is stored yet", body = EstopResult), (status = 404, description = "No such robot", body = crate::error::ErrorBody)))]
pub async fn estop(Stopper(a): Stopper, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<EstopResult>> {
    let delivered = st.command_now(id, aros_agent::link::ServerMsg::Estop).await;
    metrics::counter!(crate::monitoring::ESTOPS, "scope" => "robot").increment(1);
    // Dashboards hear of it at once, and before any release that follows
    // it (published after the store, it could come after that release's).
    let latched = crate::live_event::LiveEvent::Estop { robot_id: id, estop: true };
    if delivered {
        st.publish(latched.clone());
    }
    let detail = if delivered { "delivered" } else { "robot offline: sent when it reconnects" };
    let stored = first_store(st.latches.latch(Latch::Robot(id), a, detail.into())).await;
    if stored == Stored::NoSuchRobot && !delivered {
        return Err(ApiError::NotFound(format!("no robot {id}")));
    }
    if !delivered {
        st.publish(latched);
    }
    Ok(ApiJson(EstopResult { robot_id: id, estop: true, delivered, stored: matches!(stored, Stored::Yes(_)) }))
}

#[utoipa::path(post, path = "/api/v1/robots/{id}/release", tag = "robots", params(("id" = i64, Path, description = "Robot id")), responses((status = 200, description = "Released", body = Robot)))]
pub async fn release(Operator(a): Operator, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Robot>> {
    st.latches.flush(RELEASE_WAIT).await.map_err(|e| ApiError::Unavailable(e.to_string()))?;
    let n = sqlx::query("UPDATE robots SET estop = 0 WHERE id = $1").bind(id).execute(&st.pool).await?.rows_affected();
    metrics::counter!(crate::monitoring::RELEASES, "scope" => "robot").increment(n);
    if n == 0 {
        return Err(ApiError::NotFound(format!("no robot {id}")));
    }
    st.command(id, aros_agent::link::ServerMsg::Release).await;
    st.publish(crate::live_event::LiveEvent::Estop { robot_id: id, estop: false });
    audit::record(&st.pool, &a, Action::Release, Target::robot(id)).await;
    Ok(ApiJson(fetch(&st, id).await?))
}

#[utoipa::path(get, path = "/api/v1/robots", tag = "robots", responses((status = 200, description = "Robots with live status: link, pose, fix, trial, e-stop", body = [Robot])))]
pub async fn list(_: Viewer, State(st): State<AppState>) -> ApiResult<ApiJson<Vec<Robot>>> {
    let rows: Vec<RobotColumns> = sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT {ROBOT_COLUMNS} FROM robots ORDER BY id"))).fetch_all(&st.pool).await?;
    let online = st.online_robots().await;
    Ok(ApiJson(rows.into_iter().map(|r| robot(&online, r)).collect()))
}

/// One robot as the API shows it.
async fn fetch(st: &AppState, id: i64) -> ApiResult<Robot> {
    let row: Option<RobotColumns> =
        sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT {ROBOT_COLUMNS} FROM robots WHERE id = $1"))).bind(id).fetch_optional(&st.pool).await?;
    let row = row.ok_or_else(|| ApiError::NotFound(format!("no robot {id}")))?;
    Ok(robot(&st.online_robots().await, row))
}

#[utoipa::path(get, path = "/api/v1/robots/{id}", tag = "robots", params(("id" = i64, Path, description = "Robot id")), responses((status = 200, description = "Robot", body = Robot), (status = 404, description = "No such robot")))]
pub async fn get_one(_: Viewer, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Robot>> {
    Ok(ApiJson(fetch(&st, id).await?))
}

/// Fleet-wide e-stop, the dashboard's always-visible button: latches every
/// robot at once (the same as `/robots/{id}/estop` on each), sent to every
/// connected agent before anything is stored. Anyone signed in may press it.
#[utoipa::path(post, path = "/api/v1/estop", tag = "robots", responses((status = 200, description = "Sent to every connected robot; every robot latched (`stored` says whether in the database yet)", body = FleetEstop)))]
pub async fn estop_all(Stopper(a): Stopper, State(st): State<AppState>) -> ApiResult<ApiJson<FleetEstop>> {
    let msg = aros_agent::link::ServerMsg::Estop;
    let mut delivered = st.send_to_all_here(&msg).await;
    delivered.extend(st.relay_to_all_elsewhere(&msg).await);
    metrics::counter!(crate::monitoring::ESTOPS, "scope" => "fleet").increment(1);
    delivered.sort_unstable();
    delivered.dedup();
    // The robots it reached are shown latched at once; the rest once stored.
    for id in &delivered {
        st.publish(crate::live_event::LiveEvent::Estop { robot_id: *id, estop: true });
    }
    let detail = format!("{} online", delivered.len());
    let stored = first_store(st.latches.latch(Latch::Fleet, a, detail)).await;
    let (latched, stored) = match stored {
        Stored::Yes(ids) => (ids, true),
        _ => (delivered.clone(), false),
    };
    for id in latched.iter().filter(|id| !delivered.contains(id)) {
        st.publish(crate::live_event::LiveEvent::Estop { robot_id: *id, estop: true });
    }
    Ok(ApiJson(FleetEstop { latched, delivered, stored }))
}

/// The fleet-wide release's result.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct FleetRelease {
    /// The robots that were latched and are now released.
    pub released: Vec<i64>,
}

/// Releases every latched robot (the dashboard asks for a confirming
/// second press first). Needs the operator role.
#[utoipa::path(post, path = "/api/v1/release", tag = "robots", responses((status = 200, description = "Every latched robot released", body = FleetRelease)))]
pub async fn release_all(Operator(a): Operator, State(st): State<AppState>) -> ApiResult<ApiJson<FleetRelease>> {
    st.latches.flush(RELEASE_WAIT).await.map_err(|e| ApiError::Unavailable(e.to_string()))?;
    let ids: Vec<(i64,)> = sqlx::query_as("UPDATE robots SET estop = 0 WHERE estop <> 0 RETURNING id").fetch_all(&st.pool).await?;
    metrics::counter!(crate::monitoring::RELEASES, "scope" => "fleet").increment(1);
    for (id,) in &ids {
        st.command(*id, aros_agent::link::ServerMsg::Release).await;
        st.publish(crate::live_event::LiveEvent::Estop { robot_id: *id, estop: false });
    }
    let released: Vec<i64> = ids.iter().map(|(i,)| *i).collect();
    audit::record(&st.pool, &a, Action::ReleaseFleet, Target::default().detail(format!("{} robots released", released.len()))).await;
    Ok(ApiJson(FleetRelease { released }))
}

/// `PATCH /api/v1/robots/{id}`: some of the robot's settings.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UpdateRobot {
    /// Settings to change, by name (`{"start_tolerance_m": 1.0}`); the rest
    /// keep their values.
    pub settings: aros_agent::robot_settings::SettingsPatch,
}

#[utoipa::path(patch, path = "/api/v1/robots/{id}", tag = "robots", params(("id" = i64, Path, description = "Robot id")), request_body = UpdateRobot, responses((status = 200, description = "The robot with its settings", body = Robot), (status = 404, description = "No such robot", body = crate::error::ErrorBody), (status = 422, description = "An unknown setting or one out of its range, named", body = crate::error::ErrorBody)))]
pub async fn update(Operator(a): Operator, State(st): State<AppState>, Path(id): Path<i64>, ApiJson(req): ApiJson<UpdateRobot>) -> ApiResult<ApiJson<Robot>> {
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
    let stored: Option<(String,)> = sqlx::query_as("SELECT settings FROM robots WHERE id = $1").bind(id).fetch_optional(&mut *tx).await?;
    let (stored,) = stored.ok_or_else(|| ApiError::NotFound(format!("no robot {id}")))?;
    let settings = settings_of(&stored).apply(&req.settings).map_err(|e| ApiError::Invalid(format!("`settings`: {e}")))?;
    // Only what differs from the defaults is stored, so a robot follows a
    // default that a later version changes unless it was set.
    let (now, defaults) = (serde_json::to_value(settings).unwrap_or_default(), serde_json::to_value(RobotSettings::default()).unwrap_or_default());
    let changed: serde_json::Map<String, serde_json::Value> = now
        .as_object()
        .map(|m| m.iter().filter(|(k, v)| defaults.get(k.as_str()) != Some(*v)).map(|(k, v)| (k.clone(), v.clone())).collect())
        .unwrap_or_default();
    sqlx::query("UPDATE robots SET settings = $1 WHERE id = $2").bind(serde_json::Value::Object(changed).to_string()).bind(id).execute(&mut *tx).await?;
    tx.commit().await?;
    let what: Vec<String> = req.settings.fields().iter().map(|(k, v)| format!("{k} = {v}")).collect();
    audit::record(&st.pool, &a, Action::RobotSettings, Target::robot(id).detail(what.join(", "))).await;
    Ok(ApiJson(fetch(&st, id).await?))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
pub struct ReadinessQuery {
    /// The path the trial would run.
    pub path_id: i64,
}

/// A robot's readiness for a trial on a path, each check with its value,
/// its limit and pass or fail, from the robot's latest status.
pub async fn readiness_of(st: &AppState, robot_id: i64, start: aros_agent::geometry::Pose) -> ApiResult<Readiness> {
    let row: Option<(i64, String, String)> =
        sqlx::query_as("SELECT estop, status, settings FROM robots WHERE id = $1").bind(robot_id).fetch_optional(&st.pool).await?;
    let (estop, stored, settings) = row.ok_or_else(|| ApiError::NotFound(format!("`robot_id`: no robot {robot_id}")))?;
    let online = st.online(robot_id).await;
    // This replica's copy is the newest; another replica's robot is read from the database.
    let here = st.statuses.lock().expect("statuses lock").get(&robot_id).cloned();
    let live = here.or_else(|| serde_json::from_str::<LiveStatus>(&stored).ok());
    let link = aros_agent::readiness::LinkState { online, estop_latched: estop != 0 || st.latches.pending_for(robot_id) };
    Ok(aros_agent::readiness::evaluate(live.as_ref().filter(|_| online), link, &settings_of(&settings), start))
}

#[utoipa::path(get, path = "/api/v1/robots/{id}/readiness", tag = "robots", params(("id" = i64, Path, description = "Robot id"), ReadinessQuery), responses((status = 200, description = "Every check with its value, limit and pass/fail", body = Readiness), (status = 404, description = "No such robot or path", body = crate::error::ErrorBody)))]
pub async fn readiness(
    _: Viewer,
    State(st): State<AppState>,
    Path(id): Path<i64>,
    axum::extract::Query(q): axum::extract::Query<ReadinessQuery>,
) -> ApiResult<ApiJson<Readiness>> {
    let start = crate::api::paths::first_pose(&st, q.path_id).await?;
    Ok(ApiJson(readiness_of(&st, id, start).await?))
}
