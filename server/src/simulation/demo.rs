//! `aros-server --demo`: a small simulated fleet. It makes sure the Simcoe
//! orchard and its default trial path exist, registers `demo-1` … `demo-N`
//! (new tokens at every start), and runs one agent with mock motors per
//! robot in this process, connected to the server over real loopback
//! WebSockets, exactly as `aros-agent run` would. Demo agents die with the
//! server: at the next start each reconciles like any agent, and a trial it
//! was running ends `interrupted` (demo agents do not resume).
//!
//! The robots are parked at different poses of the orchard ([`parking`]):
//! `demo-1` at the default path's start, ready for it; `demo-2` in the
//! west headland facing north; `demo-3` halfway down the north lane facing
//! west; any more in columns of five in the west headland. Each has to be driven to a
//! path's start before its trial (or started with `force`).

use crate::auth::{generate, hash};
use crate::state::AppState;
use crate::store::db::now;
use aros_agent::agent::{run_agent, AgentConfig};
use aros_agent::orchard::{Orchard, Path, PathSpec};
use std::sync::Arc;
use tokio::sync::Notify;

/// Why the demo fleet could not start.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(transparent)]
    Storage(#[from] sqlx::Error),
    #[error("the demo path could not be made: {0}")]
    Path(#[from] tokio::task::JoinError),
}

/// Where the demo robot `i` (from 1) is parked when the server starts.
pub fn parking(i: usize) -> aros_agent::geometry::Pose {
    use aros_agent::geometry::Pose;
    use std::f64::consts::{FRAC_PI_2, PI};
    match i {
        1 => Pose::new(0.0, 0.0, 0.0),
        2 => Pose::new(-2.5, -2.7, FRAC_PI_2),
        3 => Pose::new(20.0, 2.7, PI),
        // Five to a column in the west headland, the columns 1.5 m apart.
        n => {
            let (col, row) = ((n - 4) / 5, (n - 4) % 5);
            Pose::new(-4.0 - 1.5 * col as f64, -5.4 + 2.7 * row as f64, 0.0)
        }
    }
}

pub async fn start(st: &AppState, base_url: &str, robots: usize, time_scale: f64, spool_root: std::path::PathBuf) -> Result<Arc<Notify>, DemoError> {
    let e = DemoError::Storage;
    let (orchards,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM orchards").fetch_one(&st.pool).await.map_err(e)?;
    if orchards == 0 {
        let o = Orchard::simcoe();
        let oid = sqlx::query_scalar::<_, i64>("INSERT INTO orchards (name, spec, created_at) VALUES ($1, $2, $3) RETURNING id")
            .bind(&o.name)
            .bind(serde_json::to_string(&o).unwrap_or_default())
            .bind(now())
            .fetch_one(&st.pool)
            .await
            .map_err(e)?;
        for (name, dur) in [("Simcoe trial (1538 s, the paper's)", 1538.0), ("Simcoe short (5 min)", 300.0)] {
            let spec = PathSpec { target_duration: dur, ..Default::default() };
            let oc = o.clone();
            let p = tokio::task::spawn_blocking(move || Path::orchard(&oc, &spec)).await?;
            sqlx::query("INSERT INTO paths (orchard_id, name, source, samples, duration_s, length_m, created_at) VALUES ($1, $2, 'generated', $3, $4, $5, $6)")
                .bind(oid)
                .bind(name)
                .bind(serde_json::to_string(&p).unwrap_or_default())
                .bind(p.duration())
                .bind(p.length())
                .bind(now())
                .execute(&st.pool)
                .await
                .map_err(e)?;
        }
    }
    let shutdown = Arc::new(Notify::new());
    for i in 1..=robots {
        let name = format!("demo-{i}");
        let existing: Option<(i64,)> = sqlx::query_as("SELECT id FROM robots WHERE name = $1").bind(&name).fetch_optional(&st.pool).await.map_err(e)?;
        let id = match existing {
            Some((id,)) => id,
            None => sqlx::query_scalar::<_, i64>("INSERT INTO robots (name, created_at) VALUES ($1, $2) RETURNING id")
                .bind(&name)
                .bind(now())
                .fetch_one(&st.pool)
                .await
                .map_err(e)?,
        };
        sqlx::query("DELETE FROM tokens WHERE role = 'robot' AND robot_id = $1").bind(id).execute(&st.pool).await.map_err(e)?;
        let token = generate("aros_robot");
        sqlx::query("INSERT INTO tokens (hash, role, robot_id, label, created_at) VALUES ($1, 'robot', $2, $3, $4)")
            .bind(hash(&token))
            .bind(id)
            .bind(&name)
            .bind(now())
            .execute(&st.pool)
            .await
            .map_err(e)?;
        let cfg = AgentConfig {
            server: base_url.to_string(),
            token,
            name: name.clone(),
            time_scale,
            spool_dir: Some(spool_root.join(&name)),
            resume: false,
            robot: aros_agent::agent::robot::Robot::Sim { at: parking(i) },
            security: Default::default(),
        };
        let sd = shutdown.clone();
        tokio::spawn(async move {
            if let Err(e) = run_agent(cfg, sd).await {
                tracing::error!(robot = %name, error = %e, "demo agent ended");
            }
        });
    }
    Ok(shutdown)
}
