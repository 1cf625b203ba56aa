//! The orchard ground: a 3° incline in the middle of the rows, 1–3 cm of
//! unevenness, and terrain patches whose traction differs.
//!
//! Heights are a deterministic function of position and seed (a sum of
//! seeded sinusoids), so the same seed gives the same ground.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// Ground condition of a patch.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TerrainKind {
    Firm,
    Soft,
    Snowmelt,
}

impl FromStr for TerrainKind {
    type Err = crate::names::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "firm" => Ok(Self::Firm),
            "soft" => Ok(Self::Soft),
            "snowmelt" | "snow-melt" => Ok(Self::Snowmelt),
            o => Err(crate::names::UnknownName::new("terrain", o, "firm, soft or snowmelt")),
        }
    }
}

/// Tyre–ground coefficients of a terrain kind. Values from the ranges in
/// `shared/research/plant-models.md` §2 (lateral friction from P3-AT and
/// EspeleoRobo simulators, rolling resistance from Moyer; peak traction and
/// s0 are estimates there too).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Traction {
    /// Peak longitudinal friction coefficient μ_p.
    pub mu_peak: f64,
    /// Slip at which traction reaches 76 % of the peak (tanh(1)).
    pub slip0: f64,
    /// Lateral friction coefficient μ_l.
    pub mu_lateral: f64,
    /// Rolling resistance coefficient C_rr.
    pub rolling: f64,
}

impl TerrainKind {
    pub fn traction(&self) -> Traction {
        match self {
            Self::Firm => Traction { mu_peak: 0.8, slip0: 0.05, mu_lateral: 0.45, rolling: 0.015 },
            Self::Soft => Traction { mu_peak: 0.6, slip0: 0.12, mu_lateral: 0.3, rolling: 0.06 },
            Self::Snowmelt => Traction { mu_peak: 0.45, slip0: 0.15, mu_lateral: 0.22, rolling: 0.09 },
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Wave {
    kx: f64,
    ky: f64,
    phase: f64,
    amp: f64,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Patch {
    x: f64,
    y: f64,
    radius: f64,
    kind: TerrainKind,
}

/// The ground model.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Terrain {
    pub base: TerrainKind,
    /// Incline [rad] (3°) along +x, as a smooth hump centred at `incline_center`.
    pub incline: f64,
    pub incline_center: f64,
    pub incline_length: f64,
    waves: Vec<Wave>,
    patches: Vec<Patch>,
    /// Scales μ_peak and μ_lateral ([`super::disturbance::Disturbance::friction`]).
    #[serde(default = "one")]
    pub friction_scale: f64,
    /// Scales C_rr ([`super::disturbance::Disturbance::rolling`]).
    #[serde(default = "one")]
    pub rolling_scale: f64,
}

fn one() -> f64 {
    1.0
}

impl Terrain {
    /// The Simcoe site in March: 3° incline mid-row, 1–3 cm unevenness,
    /// patches of other kinds on the `base` ground over the `extent` (m).
    pub fn orchard(base: TerrainKind, seed: u64, extent: (f64, f64, f64, f64)) -> Self {
        Self::orchard_with(base, seed, extent, &super::disturbance::Disturbance::default())
    }

    /// [`Terrain::orchard`] with the disturbance's ground: friction and
    /// rolling scales, the number and size of the patches.
    pub fn orchard_with(base: TerrainKind, seed: u64, extent: (f64, f64, f64, f64), d: &super::disturbance::Disturbance) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e77a1);
        let waves = (0..12)
            .map(|_| {
                let wavelength = rng.random_range(0.5..2.0);
                let dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let k = std::f64::consts::TAU / wavelength;
                Wave { kx: k * dir.cos(), ky: k * dir.sin(), phase: rng.random_range(0.0..std::f64::consts::TAU), amp: rng.random_range(0.002..0.006) }
            })
            .collect();
        let (x0, x1, y0, y1) = extent;
        let others: Vec<TerrainKind> = [TerrainKind::Firm, TerrainKind::Soft, TerrainKind::Snowmelt].into_iter().filter(|k| *k != base).collect();
        let patches = (0..d.patches)
            .map(|i| Patch {
                x: rng.random_range(x0..x1),
                y: rng.random_range(y0..y1),
                radius: d.patch_radius * rng.random_range(1.0..4.0),
                kind: others[i % others.len()],
            })
            .collect();
        Self {
            base,
            incline: 3f64.to_radians(),
            incline_center: 0.5 * (x0 + x1),
            incline_length: (x1 - x0).abs().max(1.0),
            waves,
            patches,
            friction_scale: d.friction,
            rolling_scale: d.rolling,
        }
    }

    /// Flat, uniform ground of one kind (for tests).
    pub fn flat(base: TerrainKind) -> Self {
        Self { base, incline: 0.0, incline_center: 0.0, incline_length: 1.0, waves: Vec::new(), patches: Vec::new(), friction_scale: 1.0, rolling_scale: 1.0 }
    }

    /// Ground height [m] at (x, y): the incline hump plus unevenness.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        // Hump whose maximum slope is `incline`: h = A·sin(π(x−c)/ℓ) over ±ℓ/2.
        let l = self.incline_length;
        let u = (x - self.incline_center) / l;
        let hump = if u.abs() <= 0.5 { self.incline.tan() * l / std::f64::consts::PI * (std::f64::consts::PI * u).cos() } else { 0.0 };
        hump + self.waves.iter().map(|w| w.amp * (w.kx * x + w.ky * y + w.phase).sin()).sum::<f64>()
    }

    /// Ground slope (∂h/∂x, ∂h/∂y) of the incline alone (unevenness is too
    /// short-waved to tilt the whole body).
    pub fn slope(&self, x: f64, _y: f64) -> (f64, f64) {
        let l = self.incline_length;
        let u = (x - self.incline_center) / l;
        if u.abs() <= 0.5 {
            (-self.incline.tan() * (std::f64::consts::PI * u).sin(), 0.0)
        } else {
            (0.0, 0.0)
        }
    }

    /// Terrain kind under (x, y).
    pub fn kind_at(&self, x: f64, y: f64) -> TerrainKind {
        self.patches.iter().find(|p| (p.x - x).hypot(p.y - y) <= p.radius).map(|p| p.kind).unwrap_or(self.base)
    }

    pub fn traction_at(&self, x: f64, y: f64) -> Traction {
        let t = self.kind_at(x, y).traction();
        Traction { mu_peak: t.mu_peak * self.friction_scale, mu_lateral: t.mu_lateral * self.friction_scale, rolling: t.rolling * self.rolling_scale, ..t }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn incline_is_three_degrees_and_unevenness_centimetres() {
        let t = Terrain::orchard(TerrainKind::Soft, 1, (0.0, 40.0, -5.0, 5.0));
        let max_slope = (0..400).map(|i| t.slope(i as f64 * 0.1, 0.0).0.abs()).fold(0.0, f64::max);
        assert!((max_slope.atan().to_degrees() - 3.0).abs() < 0.1);
        let flat = Terrain { incline: 0.0, ..t.clone() };
        let hs: Vec<f64> = (0..2000).map(|i| flat.height(i as f64 * 0.02, 0.3)).collect();
        let span = hs.iter().cloned().fold(f64::MIN, f64::max) - hs.iter().cloned().fold(f64::MAX, f64::min);
        assert!((0.01..=0.08).contains(&span), "unevenness span {span}");
    }
}
