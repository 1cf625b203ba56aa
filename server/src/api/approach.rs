//! `POST /api/v1/robots/{id}/go-to-start`: drive a robot to a path's start.
//!
//! The approach is planned here, from the robot's latest estimate, on
//! Reeds–Shepp curves checked against the path's orchard
//! ([`aros_agent::approach`]); a start no curve reaches is refused with
//! the reason (409). The plan is stored as a path of its own, so that the
//! map shows it, and runs as a robot trial of kind `approach`: the agent
//! tracks it with the NMPC at the approach's limits (0.5 m/s, 0.8 rad/s,
//! a heavier weight on the lateral error: `ApproachSettings::controller`)
//! under the same safety layer as any trial, and its telemetry and result
//! are stored like a trial's. Readiness at the start is then answered by
//! `GET /api/v1/robots/{id}/readiness`.

use crate::api::extract::Operator;
use crate::api::trials::{can_drive, load, queue_on_robot, robot_name, Trial};
use crate::audit::{self, Action, Target};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use crate::trials::settings::TrialSettings;
use aros_agent::approach::{plan, ApproachSettings};
use aros_agent::geometry::Pose;
use aros_agent::link::{LiveStatus, ServerMsg};
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Deserialize;

/// `POST /api/v1/robots/{id}/go-to-start`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GoToStart {
    /// The path whose first pose to drive to.
    pub path_id: i64,
}

/// The robot's pose now, if it is localized (its estimate within a metre).
fn localized(live: Option<&LiveStatus>) -> Option<Pose> {
    let l = live?;
    let s = l.sensing.as_deref()?;
    (s.sigma_xy_m <= 1.0 && l.x.is_finite() && l.y.is_finite() && l.theta.is_finite()).then(|| Pose::new(l.x, l.y, l.theta))
}

#[utoipa::path(post, path = "/api/v1/robots/{id}/go-to-start", tag = "robots", params(("id" = i64, Path, description = "Robot id")), request_body = GoToStart, responses((status = 201, description = "The approach, queued as a trial of kind `approach` on its own path", body = Trial), (status = 404, description = "No such robot or path", body = crate::error::ErrorBody), (status = 409, description = "Robot offline, busy, e-stopped or not localized, or no collision-free approach (the reason named)", body = crate::error::ErrorBody)))]
pub async fn go_to_start(
    Operator(a): Operator,
    State(st): State<AppState>,
    Path(id): Path<i64>,
    ApiJson(req): ApiJson<GoToStart>,
) -> ApiResult<(StatusCode, ApiJson<Trial>)> {
    let name = robot_name(&st, id).await?;
    let (target_name, orchard_id, _, target) = crate::api::paths::load(&st, req.path_id).await.map_err(|e| match e {
        ApiError::NotFound(_) => ApiError::NotFound(format!("`path_id`: no path {}", req.path_id)),
        e => e,
    })?;
    let orchard = match orchard_id {
        Some(o) => crate::api::orchards::load(&st, o).await?,
        None => aros_agent::orchard::Orchard { name: "no orchard".into(), rows: Vec::new(), origin: None },
    };
    can_drive(&st, id, &name).await?;
    let live = st.statuses.lock().expect("statuses lock").get(&id).cloned();
    let from =
        localized(live.as_ref()).ok_or_else(|| ApiError::Conflict(format!("robot {name} is not localized yet (no estimate within 1 m); wait for its fix")))?;
    let goal = target.samples[0].pose();
    let settings = ApproachSettings::default();
    let o = orchard.clone();
    let planned = tokio::task::spawn_blocking(move || plan(from, goal, &o, &settings).map(|a| (a.length(), a.to_path(&settings, crate::api::paths::PATH_DT))))
        .await
        .map_err(|e| ApiError::Unavailable(e.to_string()))?;
    let (length, path) = planned.map_err(|e| ApiError::Conflict(format!("no approach for robot {name}: {e}")))?;
    let text = serde_json::to_string(&path).map_err(|e| ApiError::Unavailable(e.to_string()))?;
    crate::api::paths::fits_the_link(text.len(), "path_id", path.duration())?;
    let label = format!("approach of {name} to the start of «{target_name}» from ({:.1}, {:.1})", from.x, from.y);
    let path_id = crate::api::paths::store(&st, orchard_id, &label, "generated", text, &path).await?;
    let params = settings.controller();
    let (seed, terrain, plant) = TrialSettings::resolve(None, None, None)?;
    let config = TrialSettings { approach_to: Some(req.path_id), ..TrialSettings::new(seed, terrain, plant) };
    let start = ServerMsg::StartTrial {
        trial_id: 0,
        path: Box::new(path),
        controller: Box::new(params.clone()),
        seed,
        terrain,
        plant,
        orchard: orchard_id.map(|_| Box::new(orchard)),
    };
    let trial = queue_on_robot(&st, id, &name, path_id, &params, &config, start).await?;
    let detail = format!("approach of {name} to path {} ({length:.1} m from ({:.2}, {:.2}))", req.path_id, from.x, from.y);
    audit::record(&st.pool, &a, Action::GoToStart, Target { robot_id: Some(id), trial_id: Some(trial), detail }).await;
    Ok((StatusCode::CREATED, ApiJson(load(&st, trial).await?)))
}
