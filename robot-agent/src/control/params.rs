//! Controller selection by name and parameter validation.
//!
//! [`ControllerParams`] is a serde enum tagged by `controller`, e.g.
//! `{"controller": "nmpc", "q": [1, 1, 1.3]}`; missing fields take the
//! paper's Table 1 defaults. [`ControllerParams::validate`] refuses anything
//! a controller could not run with and names the offending parameter.

pub use crate::control::check::ParamError;
use crate::control::{clf::ClfParams, mpsmc::MpsmcParams, nmpc::NmpcParams, pd::PdParams, smc::SmcParams, tbnmpc::TbnmpcParams};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The six controllers of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    Pd,
    Clf,
    Smc,
    Nmpc,
    Tbnmpc,
    Mpsmc,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 6] = [Self::Pd, Self::Clf, Self::Smc, Self::Nmpc, Self::Tbnmpc, Self::Mpsmc];

    pub fn name(&self) -> &'static str {
        match self {
            Self::Pd => "pd",
            Self::Clf => "clf",
            Self::Smc => "smc",
            Self::Nmpc => "nmpc",
            Self::Tbnmpc => "tbnmpc",
            Self::Mpsmc => "mpsmc",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ControllerKind {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|k| k.name() == s.to_ascii_lowercase()).ok_or_else(|| ParamError::UnknownController(s.to_string()))
    }
}

/// Parameters of any controller, tagged by `controller`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "controller", rename_all = "lowercase")]
pub enum ControllerParams {
    Pd(PdParams),
    Clf(ClfParams),
    Smc(SmcParams),
    Nmpc(NmpcParams),
    Tbnmpc(TbnmpcParams),
    Mpsmc(MpsmcParams),
}

impl ControllerParams {
    /// Table 1 defaults for `kind`.
    pub fn default_for(kind: ControllerKind) -> Self {
        match kind {
            ControllerKind::Pd => Self::Pd(PdParams::default()),
            ControllerKind::Clf => Self::Clf(ClfParams::default()),
            ControllerKind::Smc => Self::Smc(SmcParams::default()),
            ControllerKind::Nmpc => Self::Nmpc(NmpcParams::default()),
            ControllerKind::Tbnmpc => Self::Tbnmpc(TbnmpcParams::default()),
            ControllerKind::Mpsmc => Self::Mpsmc(MpsmcParams::default()),
        }
    }

    /// Parses parameters for a named controller from a JSON object of
    /// overrides (`{}` or null gives Table 1).
    pub fn from_json(kind: ControllerKind, overrides: &serde_json::Value) -> Result<Self, ParamError> {
        let mut obj = match overrides {
            serde_json::Value::Null => serde_json::Map::new(),
            serde_json::Value::Object(m) => m.clone(),
            other => return Err(ParamError::Invalid { name: "params".into(), message: format!("expected a JSON object, got {other}") }),
        };
        obj.insert("controller".into(), kind.name().into());
        let p: Self =
            serde_json::from_value(serde_json::Value::Object(obj)).map_err(|e| ParamError::Invalid { name: "params".into(), message: e.to_string() })?;
        p.validate()?;
        Ok(p)
    }

    pub fn kind(&self) -> ControllerKind {
        match self {
            Self::Pd(_) => ControllerKind::Pd,
            Self::Clf(_) => ControllerKind::Clf,
            Self::Smc(_) => ControllerKind::Smc,
            Self::Nmpc(_) => ControllerKind::Nmpc,
            Self::Tbnmpc(_) => ControllerKind::Tbnmpc,
            Self::Mpsmc(_) => ControllerKind::Mpsmc,
        }
    }

    /// The controller's period and reference window (see [`super::Timing`]).
    pub fn timing(&self) -> super::Timing {
        let mpc = |dt: f64, horizon: usize| super::Timing { period_s: dt, window: horizon };
        match self {
            Self::Pd(_) | Self::Clf(_) | Self::Smc(_) => super::Timing { period_s: super::TABLE1_PERIOD_S, window: 10 },
            Self::Nmpc(p) => mpc(p.dt, p.horizon),
            Self::Tbnmpc(p) => mpc(p.dt, p.horizon),
            Self::Mpsmc(p) => mpc(p.dt, p.horizon),
        }
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        match self {
            Self::Pd(p) => p.validate(),
            Self::Clf(p) => p.validate(),
            Self::Smc(p) => p.validate(),
            Self::Nmpc(p) => p.validate(),
            Self::Tbnmpc(p) => p.validate(),
            Self::Mpsmc(p) => p.validate(),
        }
    }
}
