//! A trial's settings on the server's side besides its controller and
//! path: the seed, terrain and plant of the world it ran in, stored with it
//! (`trials.config`). The agent's whole run configuration is
//! `aros_agent::trial::TrialConfig`; this is what the server keeps of it.

use aros_agent::sim::{PlantKind, TerrainKind};
use serde::{Deserialize, Serialize};

/// A request's settings that do not parse, naming the field.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SettingsError {
    #[error("`terrain`: {0}")]
    Terrain(aros_agent::names::UnknownName),
    #[error("`plant`: {0}")]
    Plant(aros_agent::names::UnknownName),
}

/// What a trial ran on besides its controller and path, stored with it
/// (`trials.config`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TrialSettings {
    /// The run's seed (sensor noise, terrain patches). Null only on trials
    /// stored before configs were.
    #[serde(default)]
    pub seed: Option<u64>,
    /// The ground the simulated plant drives on.
    #[serde(default)]
    pub terrain: Option<aros_agent::sim::terrain::TerrainKind>,
    /// The simulated plant's model.
    #[serde(default)]
    pub plant: Option<aros_agent::sim::plant::PlantKind>,
    /// An approach's target (`POST /api/v1/robots/{id}/go-to-start`): the
    /// path whose start it drives to; absent for a trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach_to: Option<i64>,
}

impl TrialSettings {
    pub fn new(seed: u64, terrain: aros_agent::sim::terrain::TerrainKind, plant: aros_agent::sim::plant::PlantKind) -> Self {
        Self { seed: Some(seed), terrain: Some(terrain), plant: Some(plant), approach_to: None }
    }

    /// The stored form.
    pub fn to_text(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|_| "{}".into())
    }
}

impl TrialSettings {
    /// Validated (seed, terrain, plant) of a request; defaults 1, soft, dynamic.
    pub fn resolve(seed: Option<u64>, terrain: Option<&str>, plant: Option<&str>) -> Result<(u64, TerrainKind, PlantKind), SettingsError> {
        let terrain = terrain.unwrap_or("soft").parse().map_err(SettingsError::Terrain)?;
        let plant = plant.unwrap_or("dynamic").parse().map_err(SettingsError::Plant)?;
        Ok((seed.unwrap_or(1), terrain, plant))
    }
}
