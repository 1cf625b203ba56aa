//! Controller selection by name and parameter validation.
//!
//! [`ControllerParams`] is a serde enum tagged by `controller`, e.g.
//! `{"controller": "nmpc", "q": [1, 1, 1.3]}`; missing fields take the
//! paper's Table 1 defaults. [`ControllerParams::validate`] refuses anything
//! a controller could not run with and names the offending parameter.
//! `"variant": "paper"` starts from the paper-faithful preset
//! ([`ControllerParams::preset`], see [`crate::control::variant`]) instead
//! of today's choices; other keys override it.

pub use crate::control::check::ParamError;
pub use crate::control::variant::Variant;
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

    /// Table 1 with a variant's choices: [`Variant::Paper`] turns off what
    /// the paper does not print (the PD's feed-forward).
    pub fn preset(kind: ControllerKind, variant: Variant) -> Self {
        let mut p = Self::default_for(kind);
        match &mut p {
            Self::Pd(x) => {
                x.variant = variant;
                x.feedforward = variant == Variant::Improved;
            }
            Self::Clf(x) => x.variant = variant,
            Self::Smc(x) => x.variant = variant,
            Self::Nmpc(x) => x.variant = variant,
            Self::Tbnmpc(x) => x.variant = variant,
            Self::Mpsmc(x) => x.variant = variant,
        }
        p
    }

    /// Which variant these parameters are.
    pub fn variant(&self) -> Variant {
        match self {
            Self::Pd(x) => x.variant,
            Self::Clf(x) => x.variant,
            Self::Smc(x) => x.variant,
            Self::Nmpc(x) => x.variant,
            Self::Tbnmpc(x) => x.variant,
            Self::Mpsmc(x) => x.variant,
        }
    }

    /// Parses parameters for a named controller from a JSON object of
    /// overrides (`{}` or null gives Table 1): the overrides go on top of
    /// the preset of their `variant` (default improved), key by key.
    pub fn from_json(kind: ControllerKind, overrides: &serde_json::Value) -> Result<Self, ParamError> {
        let obj = match overrides {
            serde_json::Value::Null => serde_json::Map::new(),
            serde_json::Value::Object(m) => m.clone(),
            other => return Err(ParamError::Invalid { name: "params".into(), message: format!("expected a JSON object, got {other}") }),
        };
        let variant = match obj.get("variant") {
            None => Variant::Improved,
            Some(serde_json::Value::String(v)) => v.parse().map_err(|message| ParamError::Invalid { name: "variant".into(), message })?,
            Some(other) => return Err(ParamError::Invalid { name: "variant".into(), message: format!("expected \"paper\" or \"improved\", got {other}") }),
        };
        let mut base = serde_json::to_value(Self::preset(kind, variant)).map_err(|e| ParamError::Invalid { name: "params".into(), message: e.to_string() })?;
        merge(&mut base, serde_json::Value::Object(obj));
        base["controller"] = kind.name().into();
        let p: Self = serde_json::from_value(base).map_err(|e| ParamError::Invalid { name: "params".into(), message: e.to_string() })?;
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

/// Puts `over` on top of `base`, object key by object key; anything else
/// (numbers, arrays, strings) replaces.
fn merge(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

#[cfg(test)]
mod variant_tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_paper_variant_is_the_printed_law_and_overrides_go_on_top() {
        let paper = ControllerParams::from_json(ControllerKind::Pd, &json!({"variant": "paper"})).unwrap();
        let ControllerParams::Pd(p) = &paper else { panic!() };
        assert!(!p.feedforward, "Eqs. 9–14 print no feed-forward");
        assert_eq!(paper.variant(), Variant::Paper);
        let tuned = ControllerParams::from_json(ControllerKind::Pd, &json!({"variant": "paper", "k_px": 1.2, "limits": {"v_max": 0.8}})).unwrap();
        let ControllerParams::Pd(t) = &tuned else { panic!() };
        assert_eq!((t.k_px, t.limits.v_max, t.limits.w_max, t.feedforward), (1.2, 0.8, 1.0, false), "a nested override keeps its siblings");
        let improved = ControllerParams::from_json(ControllerKind::Pd, &json!({})).unwrap();
        assert_eq!(improved.variant(), Variant::Improved);
        assert_eq!(improved, ControllerParams::default_for(ControllerKind::Pd));
        // The stored form says which ran, and reads back the same.
        let stored = serde_json::to_value(&paper).unwrap();
        assert_eq!(stored["variant"], "paper");
        assert_eq!(serde_json::from_value::<ControllerParams>(stored).unwrap(), paper);
    }

    #[test]
    fn a_variant_that_contradicts_its_parameters_or_is_unknown_is_refused_by_name() {
        let e = ControllerParams::from_json(ControllerKind::Pd, &json!({"variant": "paper", "feedforward": true})).unwrap_err();
        assert!(e.to_string().contains("`feedforward`"), "{e}");
        let e = ControllerParams::from_json(ControllerKind::Nmpc, &json!({"variant": "best"})).unwrap_err();
        assert!(e.to_string().contains("`variant`") && e.to_string().contains("paper or improved"), "{e}");
        for k in ControllerKind::ALL {
            let p = ControllerParams::from_json(k, &json!({"variant": "paper"})).unwrap();
            assert_eq!(p.variant(), Variant::Paper, "{k}");
            p.validate().unwrap();
        }
    }
}
