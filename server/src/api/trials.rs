//! Trials: list with filters, read, stop, and telemetry export.

use crate::api::extract::{Operator, Viewer};
use crate::audit::{self, Action, Target};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::live_event::{round, LiveEvent};
use crate::state::AppState;
use crate::store::db::now;
use crate::trials::settings::TrialSettings;
use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::json;

type TrialRow =
    (i64, String, Option<i64>, i64, String, String, String, String, Option<String>, Option<String>, f64, Option<f64>, Option<f64>, String, String, Option<i64>);

macro_rules! columns {
    () => {
        "id, kind, robot_id, path_id, controller, params, config, status, error, metrics, created_at, started_at, finished_at, notes, tags, batch"
    };
}

/// Who ran a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TrialKind {
    /// A robot's agent, onboard.
    Robot,
    /// The server's simulator.
    Simulation,
    /// A robot's drive to a path's start (`POST /api/v1/robots/{id}/go-to-start`).
    Approach,
}

/// A trial as the API returns it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Trial {
    pub id: i64,
    pub kind: TrialKind,
    /// The robot of a robot trial; null for a simulation.
    pub robot_id: Option<i64>,
    pub path_id: i64,
    /// `pd`, `clf`, `smc`, `nmpc`, `tbnmpc` or `mpsmc`.
    pub controller: String,
    /// Which reading of the controller ran (`aros_agent::control::variant`):
    /// `paper` or `improved`; trials stored before variants existed ran
    /// our choices.
    pub variant: String,
    /// The run's seed, terrain and plant.
    pub config: TrialSettings,
    pub status: crate::trials::lifecycle::TrialStatus,
    /// Why it failed, stopped or was interrupted.
    pub error: Option<String>,
    /// Tables 2 and 3 and more, from the stored telemetry.
    pub metrics: Option<aros_agent::metrics::TrialMetrics>,
    /// The metrics cover only the part that ran (the trial did not complete).
    pub metrics_partial: bool,
    /// UNIX seconds.
    pub created_at: f64,
    pub started_at: Option<f64>,
    pub finished_at: Option<f64>,
    pub notes: String,
    pub tags: Vec<String>,
    /// The simulation batch (its first trial's id); null for a robot trial.
    pub batch: Option<i64>,
    /// The validated controller parameters, tagged by `controller`; in a
    /// single trial's answer only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<aros_agent::control::ControllerParams>,
    /// Samples stored; in `GET /api/v1/trials/{id}` only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub telemetry_samples: Option<i64>,
    /// The sealed trial's telemetry is in compact blocks; in `GET /api/v1/trials/{id}` only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub telemetry_compacted: Option<bool>,
}

impl Trial {
    fn from_row(r: TrialRow, with_params: bool) -> Self {
        let (id, kind, robot_id, path_id, controller, params, config, status, error, metrics, created, started, finished, notes, tags, batch) = r;
        let status = crate::trials::lifecycle::TrialStatus::parse(&status).unwrap_or(crate::trials::lifecycle::TrialStatus::Failed);
        let config: TrialSettings = serde_json::from_str(&config).unwrap_or_default();
        // Stored by this server as `ControllerParams`; the parameter structs
        // default missing fields, so rows from older versions parse too.
        let params: Option<aros_agent::control::ControllerParams> = serde_json::from_str(&params).ok();
        // Metrics of a trial that did not complete cover only the part it
        // ran: flagged, so that no list ranks them beside complete runs.
        let metrics: Option<aros_agent::metrics::TrialMetrics> = metrics.as_deref().and_then(|m| serde_json::from_str(m).ok());
        Self {
            id,
            kind: match (kind.as_str(), config.approach_to) {
                ("robot", Some(_)) => TrialKind::Approach,
                ("robot", None) => TrialKind::Robot,
                _ => TrialKind::Simulation,
            },
            robot_id,
            path_id,
            controller,
            variant: params.as_ref().map_or(aros_agent::control::variant::Variant::Improved, |p| p.variant()).to_string(),
            config,
            status,
            error,
            metrics_partial: metrics.is_some() && status != crate::trials::lifecycle::TrialStatus::Completed,
            metrics,
            created_at: created,
            started_at: started,
            finished_at: finished,
            notes,
            tags: serde_json::from_str(&tags).unwrap_or_default(),
            batch,
            params: params.filter(|_| with_params),
            telemetry_samples: None,
            telemetry_compacted: None,
        }
    }
}

#[derive(Debug, Deserialize)]
pub struct ListQuery {
    pub robot_id: Option<i64>,
    pub controller: Option<String>,
    pub status: Option<String>,
    /// Only trials with this tag.
    pub tag: Option<String>,
    /// Only the runs of this simulation batch.
    pub batch: Option<i64>,
    pub limit: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/trials", tag = "trials", params(("robot_id" = Option<i64>, Query, description = "Filter"), ("controller" = Option<String>, Query, description = "Filter"), ("status" = Option<String>, Query, description = "Filter"), ("tag" = Option<String>, Query, description = "Only trials with this tag"), ("batch" = Option<i64>, Query, description = "Only this simulation batch"), ("limit" = Option<i64>, Query, description = "At most this many (1–1000)")), responses((status = 200, description = "Trials, newest first", body = Vec<Trial>)))]
pub async fn list(_: Viewer, State(st): State<AppState>, Query(q): Query<ListQuery>) -> ApiResult<ApiJson<Vec<Trial>>> {
    let limit = q.limit.unwrap_or(200).clamp(1, 1000);
    let sql = format!(
        "SELECT {} FROM trials WHERE ($1 IS NULL OR robot_id = $1) AND ($2 IS NULL OR controller = $2) AND ($3 IS NULL OR status = $3) \
         AND ($5 IS NULL OR {}) AND ($6 IS NULL OR batch = $6) ORDER BY id DESC LIMIT $4",
        columns!(),
        crate::store::db::Backend::of_pool(&st.pool).json_array_holds("trials.tags", 5)
    );
    let rows: Vec<TrialRow> = sqlx::query_as(sqlx::AssertSqlSafe(sql))
        .bind(q.robot_id)
        .bind(q.controller)
        .bind(q.status)
        .bind(limit)
        .bind(q.tag)
        .bind(q.batch)
        .fetch_all(&st.pool)
        .await?;
    Ok(ApiJson(rows.into_iter().map(|r| Trial::from_row(r, false)).collect()))
}

pub(crate) async fn load(st: &AppState, id: i64) -> ApiResult<Trial> {
    let row: Option<TrialRow> = sqlx::query_as(concat!("SELECT ", columns!(), " FROM trials WHERE id = $1")).bind(id).fetch_optional(&st.pool).await?;
    Ok(Trial::from_row(row.ok_or_else(|| ApiError::NotFound(format!("no trial {id}")))?, true))
}

#[utoipa::path(get, path = "/api/v1/trials/{id}", tag = "trials", params(("id" = i64, Path, description = "Trial id", example = 1)), responses((status = 200, description = "Trial with status, metrics and telemetry count", body = Trial), (status = 404, description = "No such trial", body = crate::error::ErrorBody)))]
pub async fn get_one(_: Viewer, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Trial>> {
    let mut v = load(&st, id).await?;
    v.telemetry_samples = Some(crate::store::telemetry::count(&st.pool, id).await?);
    let (compacted,): (i64,) = sqlx::query_as("SELECT compacted FROM trials WHERE id = $1").bind(id).fetch_one(&st.pool).await?;
    v.telemetry_compacted = Some(compacted != 0);
    Ok(ApiJson(v))
}

/// `PATCH /api/v1/trials/{id}`: a trial's notes and tags (either or both).
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Annotate {
    /// Free text, at most 4000 characters.
    #[serde(default)]
    pub notes: Option<String>,
    /// At most 20 tags of 1–32 characters: letters, digits, `-`, `_`, `.`, `:`.
    #[serde(default)]
    pub tags: Option<Vec<String>>,
}

/// Most tags on a trial, and longest notes.
pub const MAX_TAGS: usize = 20;
pub const MAX_NOTES: usize = 4000;

fn check_tags(tags: &[String]) -> ApiResult<Vec<String>> {
    if tags.len() > MAX_TAGS {
        return Err(ApiError::Invalid(format!("`tags`: at most {MAX_TAGS} tags, got {}", tags.len())));
    }
    let mut out: Vec<String> = Vec::new();
    for (i, t) in tags.iter().enumerate() {
        let t = t.trim();
        if t.is_empty() || t.chars().count() > 32 || !t.chars().all(|c| c.is_alphanumeric() || "-_.:".contains(c)) {
            return Err(ApiError::Invalid(format!("`tags[{i}]`: 1–32 letters, digits, - _ . or :, got `{}`", crate::error::clip(t))));
        }
        if !out.iter().any(|o| o == t) {
            out.push(t.to_string());
        }
    }
    Ok(out)
}

#[utoipa::path(patch, path = "/api/v1/trials/{id}", tag = "trials", params(("id" = i64, Path, description = "Trial id", example = 1)), request_body = Annotate, responses((status = 200, description = "The trial, annotated", body = Trial), (status = 404, description = "No such trial", body = crate::error::ErrorBody), (status = 422, description = "Notes too long or a bad tag", body = crate::error::ErrorBody)))]
pub async fn annotate(Operator(a): Operator, State(st): State<AppState>, Path(id): Path<i64>, ApiJson(req): ApiJson<Annotate>) -> ApiResult<ApiJson<Trial>> {
    if req.notes.is_none() && req.tags.is_none() {
        return Err(ApiError::Invalid("`notes` or `tags`: give at least one".into()));
    }
    if let Some(n) = &req.notes {
        if n.chars().count() > MAX_NOTES {
            return Err(ApiError::Invalid(format!("`notes`: at most {MAX_NOTES} characters, got {}", n.chars().count())));
        }
    }
    let tags = req.tags.as_deref().map(check_tags).transpose()?;
    let n = sqlx::query("UPDATE trials SET notes = COALESCE($1, notes), tags = COALESCE($2, tags) WHERE id = $3")
        .bind(req.notes.as_deref())
        .bind(tags.as_ref().map(|t| json!(t).to_string()))
        .bind(id)
        .execute(&st.pool)
        .await?
        .rows_affected();
    if n == 0 {
        return Err(ApiError::NotFound(format!("no trial {id}")));
    }
    let what = [req.notes.as_ref().map(|_| "notes".to_string()), tags.as_ref().map(|t| format!("tags [{}]", t.join(", ")))];
    audit::record(&st.pool, &a, Action::TrialAnnotate, Target::trial(id).detail(what.into_iter().flatten().collect::<Vec<_>>().join(", "))).await;
    Ok(ApiJson(load(&st, id).await?))
}

/// `POST /api/v1/trials`: a trial for a robot's agent to run onboard.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateTrial {
    pub robot_id: i64,
    pub path_id: i64,
    /// `pd`, `clf`, `smc`, `nmpc`, `tbnmpc` or `mpsmc`.
    pub controller: String,
    /// Overrides of the controller's Table 1 parameters, e.g.
    /// `{"variant": "paper"}`; absent or null for Table 1.
    #[serde(default)]
    pub params: Option<aros_agent::control::ParamOverrides>,
    #[serde(default)]
    pub seed: Option<u64>,
    /// `firm`, `soft` or `snowmelt` (what the mock robot simulates).
    #[serde(default)]
    pub terrain: Option<String>,
    /// `dynamic` or `icr`.
    #[serde(default)]
    pub plant: Option<String>,
    /// Start even when the robot's readiness checks fail (recorded in the
    /// audit log with the failing checks).
    #[serde(default)]
    pub force: bool,
}

/// Starts a trial on a robot: validated first, 409 when the robot is
/// offline, busy or e-stopped, or not ready for the path
/// (`GET /api/v1/robots/{id}/readiness`) unless `force`; the agent runs
/// it onboard.
#[utoipa::path(post, path = "/api/v1/trials", tag = "trials", request_body = CreateTrial, responses((status = 201, description = "Queued; the agent runs it onboard", body = Trial), (status = 404, description = "No such robot or path", body = crate::error::ErrorBody), (status = 409, description = "Robot offline, busy or e-stopped (`conflict`), or not ready (`not_ready`, with every check)", body = crate::error::ErrorBody), (status = 422, description = "Unknown controller or invalid parameter", body = crate::error::ErrorBody)))]
pub async fn create(
    Operator(a): Operator,
    State(st): State<AppState>,
    ApiJson(req): ApiJson<CreateTrial>,
) -> ApiResult<(axum::http::StatusCode, ApiJson<Trial>)> {
    use aros_agent::control::{ControllerKind, ControllerParams, ParamError};
    use aros_agent::link::ServerMsg;
    let kind: ControllerKind = req.controller.parse().map_err(|e: ParamError| ApiError::Invalid(format!("`controller`: {e}")))?;
    let params = ControllerParams::resolve(kind, req.params.as_ref()).map_err(|e| ApiError::Invalid(format!("`params`: {e}")))?;
    // A real robot is not asked for more than its motors can give.
    params.limits().within(&aros_agent::sim::PlatformParams::default().body_limits()).map_err(|e| ApiError::Invalid(format!("`params`: {e}")))?;
    let (seed, terrain, plant) = TrialSettings::resolve(req.seed, req.terrain.as_deref(), req.plant.as_deref())?;
    let name = robot_name(&st, req.robot_id).await?;
    let (_, orchard_id, _, path) = crate::api::paths::load(&st, req.path_id).await?;
    let orchard = match orchard_id {
        Some(id) => Some(Box::new(crate::api::orchards::load(&st, id).await?)),
        None => None,
    };
    let (path, bytes) = tokio::task::spawn_blocking(move || {
        let n = serde_json::to_vec(&path).map(|v| v.len()).unwrap_or(usize::MAX);
        (path, n)
    })
    .await
    .map_err(|e| ApiError::Unavailable(e.to_string()))?;
    crate::api::paths::fits_the_link(bytes, "path_id", path.duration())?;
    can_drive(&st, req.robot_id, &name).await?;
    let ready = crate::api::robots::readiness_of(&st, req.robot_id, path.samples[0].pose()).await?;
    if !ready.ready && !req.force {
        return Err(ApiError::NotReady(name, Box::new(ready)));
    }
    let config = TrialSettings::new(seed, terrain, plant);
    let start = ServerMsg::StartTrial { trial_id: 0, path: Box::new(path), controller: Box::new(params.clone()), seed, terrain, plant, orchard };
    let id = queue_on_robot(&st, req.robot_id, &name, req.path_id, &params, &config, start).await?;
    audit::record(&st.pool, &a, Action::TrialStart, Target { robot_id: Some(req.robot_id), trial_id: Some(id), detail: format!("{} on {name}", kind.name()) })
        .await;
    if !ready.ready {
        let detail = format!("forced start on {name}, not ready: {}", ready.failures());
        audit::record(&st.pool, &a, Action::TrialForce, Target { robot_id: Some(req.robot_id), trial_id: Some(id), detail }).await;
    }
    Ok((axum::http::StatusCode::CREATED, ApiJson(load(&st, id).await?)))
}

/// A registered robot's name; 404 naming `robot_id` otherwise.
pub(crate) async fn robot_name(st: &AppState, robot_id: i64) -> ApiResult<String> {
    let robot: Option<(String,)> = sqlx::query_as("SELECT name FROM robots WHERE id = $1").bind(robot_id).fetch_optional(&st.pool).await?;
    robot.map(|(n,)| n).ok_or_else(|| ApiError::NotFound(format!("`robot_id`: no robot {robot_id}")))
}

/// 409 unless the robot may be driven by a trial: released, online, and
/// nobody teleoperating it.
pub(crate) async fn can_drive(st: &AppState, robot_id: i64, name: &str) -> ApiResult<()> {
    released_and_online(st, robot_id, name).await?;
    if let Some(d) = crate::api::teleop::driver(st, robot_id).await? {
        return Err(crate::api::teleop::driven_by(name, &d));
    }
    Ok(())
}

/// 409 unless the robot is released (no e-stop latch) and online.
pub(crate) async fn released_and_online(st: &AppState, robot_id: i64, name: &str) -> ApiResult<()> {
    let (estop,): (i64,) = sqlx::query_as("SELECT estop FROM robots WHERE id = $1").bind(robot_id).fetch_one(&st.pool).await?;
    if estop != 0 || st.latches.pending_for(robot_id) {
        return Err(ApiError::Conflict(format!("robot {name} is e-stopped; release it first")));
    }
    if !st.online(robot_id).await {
        return Err(ApiError::Conflict(format!("robot {name} is offline")));
    }
    Ok(())
}

/// Stores a queued robot trial (409 while the robot is busy with another)
/// and sends `start` (a `start_trial`, its id filled in) to the agent; a
/// trial that cannot be sent is failed at once. Returns the trial's id.
pub(crate) async fn queue_on_robot(
    st: &AppState,
    robot_id: i64,
    name: &str,
    path_id: i64,
    params: &aros_agent::control::ControllerParams,
    config: &TrialSettings,
    mut start: aros_agent::link::ServerMsg,
) -> ApiResult<i64> {
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
    let busy: Option<(i64,)> =
        sqlx::query_as("SELECT id FROM trials WHERE robot_id = $1 AND status IN ('queued', 'running') LIMIT 1").bind(robot_id).fetch_optional(&mut *tx).await?;
    if let Some((other,)) = busy {
        return Err(ApiError::Conflict(format!("robot {name} is busy with trial {other}")));
    }
    let id = sqlx::query_scalar::<_, i64>(
        "INSERT INTO trials (kind, robot_id, path_id, controller, params, config, status, created_at) VALUES ('robot', $1, $2, $3, $4, $5, 'queued', $6) RETURNING id",
    )
    .bind(robot_id)
    .bind(path_id)
    .bind(params.kind().name())
    .bind(serde_json::to_string(params).unwrap_or_default())
    .bind(config.to_text())
    .bind(now())
    .fetch_one(&mut *tx)
    .await?;
    tx.commit().await?;
    if let aros_agent::link::ServerMsg::StartTrial { trial_id, .. } = &mut start {
        *trial_id = id;
    }
    if !st.command(robot_id, start).await {
        sqlx::query(
            "UPDATE trials SET status = 'failed', error = 'the robot went offline before the trial could start', sealed = 1, finished_at = $1 WHERE id = $2",
        )
        .bind(now())
        .bind(id)
        .execute(&st.pool)
        .await?;
        return Err(ApiError::Conflict(format!("robot {name} went offline")));
    }
    Ok(id)
}

/// Stops a queued or running trial; a finished one is a conflict. A robot
/// trial's agent is told to stop (its last samples and end report still
/// arrive and seal it); a simulation is cancelled.
#[utoipa::path(post, path = "/api/v1/trials/{id}/stop", tag = "trials", params(("id" = i64, Path, description = "Trial id", example = 1)), responses((status = 200, description = "Stopped", body = Trial), (status = 404, description = "No such trial", body = crate::error::ErrorBody), (status = 409, description = "Already finished", body = crate::error::ErrorBody)))]
pub async fn stop(Operator(a): Operator, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Trial>> {
    use crate::trials::lifecycle::Event;
    let t = load(&st, id).await?;
    let to = t.status.apply(Event::Stop).map_err(|_| ApiError::Conflict(format!("trial {id} is already {}", t.status)))?;
    // A robot is stopped first, straight on its socket: the write below may
    // wait on storage, and the robot's own report of its end settles the
    // trial should the write fail (see docs/safety.md).
    if let Some(robot) = t.robot_id {
        st.command_now(robot, aros_agent::link::ServerMsg::Stop { trial_id: id }).await;
    }
    sqlx::query(
        "UPDATE trials SET status = $1, error = COALESCE(error, 'stopped by the operator'), finished_at = $2 WHERE id = $3 AND status IN ('queued', 'running')",
    )
    .bind(to.as_str())
    .bind(now())
    .bind(id)
    .execute(&st.pool)
    .await
    .map_err(|e| match t.robot_id {
        Some(robot) => ApiError::Unavailable(format!("the stop was sent to robot {robot}, but the trial's end could not be stored: {e}")),
        None => e.into(),
    })?;
    if t.robot_id.is_none() {
        if st.sims.cancel(id) {
            sqlx::query("UPDATE trials SET sealed = 1 WHERE id = $1").bind(id).execute(&st.pool).await?;
        } else {
            // Queued or running on another replica: it seals it there.
            st.replicas.cancel_simulation(id).await?;
        }
    }
    st.publish(LiveEvent::Trial { trial_id: id, robot_id: t.robot_id, status: to, reason: Some("stopped by the operator".into()) });
    audit::record(&st.pool, &a, Action::TrialStop, Target { robot_id: t.robot_id, trial_id: Some(id), detail: String::new() }).await;
    Ok(ApiJson(load(&st, id).await?))
}

#[derive(Debug, Deserialize)]
pub struct TelemetryQuery {
    pub format: Option<String>,
}

#[utoipa::path(get, path = "/api/v1/trials/{id}/telemetry", tag = "trials", params(("id" = i64, Path, description = "Trial id", example = 1), ("format" = Option<String>, Query, description = "csv (default) or mcap")), responses((status = 200, description = "25 Hz telemetry as CSV or MCAP"), (status = 422, description = "Unknown format", body = crate::error::ErrorBody)))]
pub async fn telemetry(_: Viewer, State(st): State<AppState>, Path(id): Path<i64>, Query(q): Query<TelemetryQuery>) -> ApiResult<Response> {
    let t = load(&st, id).await?;
    let fmt = q.format.as_deref().unwrap_or("csv");
    if fmt != "csv" && fmt != "mcap" {
        return Err(ApiError::Invalid(format!("`format`: `{}` is not supported; use csv or mcap", crate::error::clip(fmt))));
    }
    if fmt == "mcap" {
        let start = t.started_at.unwrap_or(t.created_at);
        let info = export_info(&st, &t).await?;
        let pool = st.pool.clone();
        let file = blocking(move || {
            crate::store::mcap_export::export_stored(&pool, id, start, info)
                .map_err(|e| ApiError::Unavailable(format!("the MCAP file could not be written: {e}")))
        })
        .await?;
        let len = file.metadata().map(|m| m.len()).ok();
        let body = axum::body::Body::from_stream(tokio_util::io::ReaderStream::with_capacity(tokio::fs::File::from_std(file), 1 << 16));
        let mut headers = vec![(header::CONTENT_TYPE, "application/x-mcap".to_string()), (header::CONTENT_DISPOSITION, attachment(&t, "mcap"))];
        headers.extend(len.map(|n| (header::CONTENT_LENGTH, n.to_string())));
        let mut resp = body.into_response();
        for (k, v) in headers {
            if let Ok(v) = header::HeaderValue::from_str(&v) {
                resp.headers_mut().insert(k, v);
            }
        }
        return Ok(resp);
    }
    let rows = crate::store::telemetry::load(&st.pool, id).await?;
    let out = blocking(move || Ok(csv(rows))).await?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8".to_string()), (header::CONTENT_DISPOSITION, attachment(&t, "csv"))], out).into_response())
}

/// What an MCAP export says of `t` besides its samples: the trial's
/// settings as metadata, and its path's orchard.
async fn export_info(st: &AppState, t: &Trial) -> ApiResult<crate::store::mcap_export::ExportInfo> {
    let mut trial = std::collections::BTreeMap::new();
    trial.insert("id".to_string(), t.id.to_string());
    trial.insert("kind".into(), serde_json::to_value(t.kind).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default());
    if let Some(r) = t.robot_id {
        trial.insert("robot_id".into(), r.to_string());
    }
    trial.insert("path_id".into(), t.path_id.to_string());
    trial.insert("controller".into(), t.controller.clone());
    trial.insert("variant".into(), t.variant.clone());
    if let Some(p) = &t.params {
        trial.insert("params".into(), serde_json::to_string(p).unwrap_or_default());
    }
    trial.insert("config".into(), serde_json::to_string(&t.config).unwrap_or_default());
    trial.insert("status".into(), t.status.as_str().to_string());
    let orchard_id: Option<(Option<i64>,)> = sqlx::query_as("SELECT orchard_id FROM paths WHERE id = $1").bind(t.path_id).fetch_optional(&st.pool).await?;
    let orchard = match orchard_id.and_then(|(o,)| o) {
        Some(o) => Some(crate::api::orchards::load(st, o).await?),
        None => None,
    };
    // The scene's path every 0.5 s (a deleted path leaves the scene its trees only).
    let path = crate::api::paths::load(st, t.path_id).await.map(|(_, _, _, p)| p.samples.iter().step_by(12).map(|s| (s.x, s.y)).collect()).unwrap_or_default();
    Ok(crate::store::mcap_export::ExportInfo { trial, orchard, path })
}

/// `attachment; filename="trial-<id>-<controller>.<ext>"`: six downloads of
/// one comparison get six names. The controller name is one of ours (ASCII
/// letters), so the name needs no RFC 6266 `filename*` form.
fn attachment(t: &Trial, ext: &str) -> String {
    let controller: String = t.controller.chars().filter(|c| c.is_ascii_alphanumeric()).collect();
    format!("attachment; filename=\"trial-{}-{controller}.{ext}\"", t.id)
}

/// Runs CPU-heavy work (decoding a trial, exports) on the blocking pool, so
/// the async workers keep answering health checks and the agent link.
pub(crate) async fn blocking<T: Send + 'static>(f: impl FnOnce() -> ApiResult<T> + Send + 'static) -> ApiResult<T> {
    tokio::task::spawn_blocking(f).await.map_err(|e| ApiError::Unavailable(format!("worker task failed: {e}")))?
}

/// The trial's telemetry as CSV: `seq`, then every column of the record
/// ([`aros_agent::record::COLUMNS`]); ground truth, in simulated worlds
/// only, is empty otherwise.
fn csv(rows: Vec<(i64, aros_agent::trial::TickRecord)>) -> String {
    use aros_agent::record::{csv_header, csv_line};
    let header = csv_header(&["seq"]);
    let mut out = String::with_capacity(rows.len() * 200 + header.len() + 1);
    out.push_str(&header);
    out.push('\n');
    for (seq, r) in rows {
        out.push_str(&csv_line(&[seq.to_string()], &r));
        out.push('\n');
    }
    out
}

#[derive(Debug, Deserialize)]
pub struct SeriesQuery {
    pub points: Option<usize>,
}

/// Columns of a trial's telemetry for plotting, decimated to at most
/// `points` samples (default 2000, at most 20000) by an even stride:
/// time, the true, estimated and reference positions, the robot-frame
/// tracking error of Eq. (5) against the estimate (as the paper's Fig. 7),
/// commands and reference inputs (Fig. 9), solve times and segments.
#[utoipa::path(get, path = "/api/v1/trials/{id}/series", tag = "trials", params(("id" = i64, Path, description = "Trial id", example = 1), ("points" = Option<usize>, Query, description = "At most this many samples (2–100000, default 2000)")), responses((status = 200, description = "Columnar time series", body = Series), (status = 404, description = "No such trial", body = crate::error::ErrorBody)))]
pub async fn series(_: Viewer, State(st): State<AppState>, Path(id): Path<i64>, Query(q): Query<SeriesQuery>) -> ApiResult<ApiJson<Series>> {
    let points = q.points.unwrap_or(2000);
    if !(2..=MAX_SERIES_POINTS).contains(&points) {
        return Err(ApiError::Invalid(format!("`points`: must be between 2 and {MAX_SERIES_POINTS}, got {points}")));
    }
    let t = load(&st, id).await?;
    let rows = crate::store::telemetry::load(&st.pool, id).await?;
    let n = rows.len() as i64;
    let stride = (n as usize).div_ceil(points).max(1) as i64;
    blocking(move || {
        let records: Vec<aros_agent::trial::TickRecord> = rows.into_iter().filter(|(seq, _)| seq % stride == 0).map(|(_, r)| r).collect();
        let col = |f: &dyn Fn(&aros_agent::trial::TickRecord) -> f64| records.iter().map(|r| round(f(r))).collect::<Vec<_>>();
        let err: Vec<_> = records.iter().map(|r| aros_agent::tracking::TrackingError::between(&r.estimate, &r.reference.pose())).collect();
        let ecol = |f: &dyn Fn(&aros_agent::tracking::TrackingError) -> f64| err.iter().map(|e| round(f(e))).collect::<Vec<_>>();
        Ok(ApiJson(Series {
            trial_id: id,
            controller: t.controller,
            status: t.status,
            samples: n,
            stride,
            t: col(&|r| r.t),
            x: col(&|r| r.truth.map_or(f64::NAN, |p| p.x)),
            y: col(&|r| r.truth.map_or(f64::NAN, |p| p.y)),
            theta: col(&|r| r.truth.map_or(f64::NAN, |p| p.theta)),
            x_est: col(&|r| r.estimate.x),
            y_est: col(&|r| r.estimate.y),
            theta_est: col(&|r| r.estimate.theta),
            x_ref: col(&|r| r.reference.x),
            y_ref: col(&|r| r.reference.y),
            e_x: ecol(&|e| e.x),
            e_y: ecol(&|e| e.y),
            e_theta: ecol(&|e| e.theta),
            v_cmd: col(&|r| r.command.v),
            omega_cmd: col(&|r| r.command.omega),
            v_ref: col(&|r| r.reference.v),
            omega_ref: col(&|r| r.reference.omega),
            solve_us: col(&|r| r.solve_us),
            segment: records.iter().map(|r| aros_agent::record::name_of(&r.segment)).collect(),
        }))
    })
    .await
}

/// A trial's telemetry by column, every `stride`-th sample; each column
/// has one entry per sample. Numbers have five decimals; null where a
/// value does not exist (ground truth on a real robot).
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Series {
    pub trial_id: i64,
    pub controller: String,
    pub status: crate::trials::lifecycle::TrialStatus,
    /// Samples stored.
    pub samples: i64,
    /// Every `stride`-th sample is here.
    pub stride: i64,
    /// Time [s].
    pub t: Vec<Option<f64>>,
    /// Ground truth [m, m, rad]: simulated worlds only.
    pub x: Vec<Option<f64>>,
    pub y: Vec<Option<f64>>,
    pub theta: Vec<Option<f64>>,
    /// The EKF's estimate [m, m, rad].
    pub x_est: Vec<Option<f64>>,
    pub y_est: Vec<Option<f64>>,
    pub theta_est: Vec<Option<f64>>,
    /// The reference position [m].
    pub x_ref: Vec<Option<f64>>,
    pub y_ref: Vec<Option<f64>>,
    /// Robot-frame tracking error of Eq. (5) against the estimate [m, m, rad].
    pub e_x: Vec<Option<f64>>,
    pub e_y: Vec<Option<f64>>,
    pub e_theta: Vec<Option<f64>>,
    /// Commanded and reference inputs [m/s, rad/s].
    pub v_cmd: Vec<Option<f64>>,
    pub omega_cmd: Vec<Option<f64>>,
    pub v_ref: Vec<Option<f64>>,
    pub omega_ref: Vec<Option<f64>>,
    /// The controller's solve time [µs].
    pub solve_us: Vec<Option<f64>>,
    /// `straight`, `small_t_turn` or `large_t_turn`.
    pub segment: Vec<String>,
}

/// The most points a series returns: every 25 Hz sample of a 66-minute
/// trial, so that a replay draws the full-resolution trajectory.
pub const MAX_SERIES_POINTS: usize = 100_000;
