//! The fast ICR-kinematic plant after Mandow et al. (2007): per-terrain
//! correction factor a and ICR expansion χ, behind the same motor model.
//!
//! ```text
//! v = a (V_R + V_L)/2,   ω = a (V_R − V_L)/(χ B),   v_y = −x_ICR ω
//! ```
//! Values: a and χ from the ranges in `plant-models.md` §1 (firm 0.97/1.2,
//! soft 0.9/1.5, snow-melt 0.85/1.8), x_ICR = −0.01 m.

use crate::geometry::Twist;
use crate::sim::params::PlatformParams;
use crate::sim::plant::{MotorModel, Plant, PlantState};
use crate::sim::terrain::{Terrain, TerrainKind};

/// ICR parameters of a terrain kind: (a, χ).
pub fn icr_factors(kind: TerrainKind) -> (f64, f64) {
    match kind {
        TerrainKind::Firm => (0.97, 1.2),
        TerrainKind::Soft => (0.90, 1.5),
        TerrainKind::Snowmelt => (0.85, 1.8),
    }
}

pub struct IcrPlant {
    pub p: PlatformParams,
    pub s: PlantState,
    motors: MotorModel,
    pub x_icr: f64,
}

impl IcrPlant {
    pub fn new(p: PlatformParams, start: crate::geometry::Pose) -> Self {
        Self { p, s: PlantState { pose: start, ..Default::default() }, motors: MotorModel::default(), x_icr: -0.01 }
    }
}

impl Plant for IcrPlant {
    fn set_command(&mut self, cmd: Twist) {
        self.motors.set_command(cmd, &self.p);
    }

    fn step(&mut self, dt: f64, terrain: &Terrain) {
        let s = &mut self.s;
        self.motors.step(&mut s.rim, dt, &self.p);
        let (a, chi) = icr_factors(terrain.kind_at(s.pose.x, s.pose.y));
        let [vl, vr] = s.rim;
        s.u = a * 0.5 * (vr + vl);
        s.omega = a * (vr - vl) / (chi * self.p.track);
        s.w = -self.x_icr * s.omega;
        let (sn, cs) = s.pose.theta.sin_cos();
        s.pose.x += (s.u * cs - s.w * sn) * dt;
        s.pose.y += (s.u * sn + s.w * cs) * dt;
        s.pose.theta += s.omega * dt;
        for i in 0..2 {
            s.wheel_angle[i] += s.rim[i] / self.p.wheel_radius * dt;
        }
        let mean_rim = 0.5 * (vl.abs() + vr.abs());
        s.slip = if mean_rim > 1e-3 { 1.0 - a } else { 0.0 };
    }

    fn state(&self) -> &PlantState {
        &self.s
    }

    fn params(&self) -> &PlatformParams {
        &self.p
    }
}
