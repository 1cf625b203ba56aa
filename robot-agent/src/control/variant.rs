//! Which reading of a controller runs: the paper's equations as printed, or
//! ours with the documented improvements. A leaf of `control`.
//!
//! * [`Variant::Paper`]: Eqs. (9)–(47) exactly as printed, with the
//!   ambiguities resolved as `docs/controllers.md`'s table documents (those
//!   resolutions are needed to run at all: a sign, a clamp on a denominator
//!   that reaches zero, a boundary layer). For the PD this means no
//!   feed-forward: Eqs. (9)–(14) print none.
//! * [`Variant::Improved`] (the default): our choices. They differ
//!   from the paper only where `docs/controllers.md` says so: the
//!   PD's feed-forward of v_r cos θ_e and ω_r. For the other five
//!   controllers the two variants run the same law.
//!
//! The variant is stored with the parameters, so a trial, a comparison and
//! the dashboard always say which one ran.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// The equations as printed, ambiguities resolved as documented.
    Paper,
    /// Today's choices (the default).
    #[default]
    Improved,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Paper => "paper",
            Variant::Improved => "improved",
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Variant {
    type Err = crate::names::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(Variant::Paper),
            "improved" => Ok(Variant::Improved),
            o => Err(crate::names::UnknownName::new("variant", o, "paper or improved")),
        }
    }
}
