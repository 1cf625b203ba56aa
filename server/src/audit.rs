//! The audit log: who started, stopped, e-stopped or released what, and who
//! changed accounts, tokens and retention.
//!
//! An entry is written after the action took effect. A safety action (an
//! e-stop, a stop) is never held back by its entry: an e-stop's entry is
//! stored with its latch by [`crate::safety`], retried until it lands; for
//! the rest, if the entry cannot be written, the action stands and the
//! failure is printed to stderr.

use crate::auth::Actor;
use crate::store::db::Pool;
use serde::{Deserialize, Serialize};

/// What was done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    TrialStart,
    TrialStop,
    TrialAnnotate,
    TrialDelete,
    SimulationStart,
    Estop,
    EstopFleet,
    Release,
    ReleaseFleet,
    SignIn,
    SignInFailed,
    SignInLockout,
    SignOut,
    OperatorCreate,
    OperatorUpdate,
    OperatorDelete,
    TokenIssue,
    TokenRevoke,
    RobotRegister,
    /// A robot's settings changed.
    RobotSettings,
    /// A trial started on a robot that was not ready (`"force": true`).
    TrialForce,
    /// A robot sent to a path's start (`go-to-start`).
    GoToStart,
    /// A driver took a robot's teleoperation lease.
    TeleopTake,
    /// Its driver released it (or their dashboard closed).
    TeleopRelease,
    /// An admin broke another driver's lease.
    TeleopBreak,
    /// A robot's health crossed a threshold (`aros_agent::health`).
    HealthWarning,
    /// It is back within every threshold it had crossed.
    HealthClear,
}

impl Action {
    pub fn as_str(self) -> &'static str {
        match self {
            Action::TrialStart => "trial_start",
            Action::TrialStop => "trial_stop",
            Action::TrialAnnotate => "trial_annotate",
            Action::TrialDelete => "trial_delete",
            Action::SimulationStart => "simulation_start",
            Action::Estop => "estop",
            Action::EstopFleet => "estop_fleet",
            Action::Release => "release",
            Action::ReleaseFleet => "release_fleet",
            Action::SignIn => "sign_in",
            Action::SignInFailed => "sign_in_failed",
            Action::SignInLockout => "sign_in_lockout",
            Action::SignOut => "sign_out",
            Action::OperatorCreate => "operator_create",
            Action::OperatorUpdate => "operator_update",
            Action::OperatorDelete => "operator_delete",
            Action::TokenIssue => "token_issue",
            Action::TokenRevoke => "token_revoke",
            Action::RobotRegister => "robot_register",
            Action::RobotSettings => "robot_settings",
            Action::TrialForce => "trial_force",
            Action::GoToStart => "go_to_start",
            Action::TeleopTake => "teleop_take",
            Action::TeleopRelease => "teleop_release",
            Action::TeleopBreak => "teleop_break",
            Action::HealthWarning => "health_warning",
            Action::HealthClear => "health_clear",
        }
    }
}

/// One entry to write.
#[derive(Debug, Clone, Default)]
pub struct Target {
    pub robot_id: Option<i64>,
    pub trial_id: Option<i64>,
    pub detail: String,
}

impl Target {
    pub fn robot(id: i64) -> Self {
        Target { robot_id: Some(id), ..Default::default() }
    }
    pub fn trial(id: i64) -> Self {
        Target { trial_id: Some(id), ..Default::default() }
    }
    pub fn detail(mut self, d: impl Into<String>) -> Self {
        self.detail = d.into();
        self
    }
}

/// Writes an entry; a failure is printed, never returned (see the module doc).
pub async fn record(pool: &Pool, actor: &Actor, action: Action, target: Target) {
    if let Err(e) = write(pool, crate::store::db::now(), actor, action, target).await {
        tracing::error!(action = action.as_str(), actor = %actor.name, error = %e, "audit entry not written");
    }
}

/// Writes an entry stamped `at` [UNIX s] through `e` (a pool, or a
/// transaction that the entry must commit with).
pub async fn write<'e, E: sqlx::Executor<'e, Database = sqlx::Any>>(e: E, at: f64, actor: &Actor, action: Action, target: Target) -> Result<(), sqlx::Error> {
    sqlx::query("INSERT INTO audit (at, actor, role, action, robot_id, trial_id, detail) VALUES ($1, $2, $3, $4, $5, $6, $7)")
        .bind(at)
        .bind(&actor.name)
        .bind(actor.role.as_str())
        .bind(action.as_str())
        .bind(target.robot_id)
        .bind(target.trial_id)
        .bind(target.detail)
        .execute(e)
        .await?;
    Ok(())
}
