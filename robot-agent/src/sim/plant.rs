//! The force-based skid-steer plant: four wheels with slip-dependent
//! traction, lateral friction, rolling resistance and ground-dependent wheel
//! loads, behind motor speed loops with lag and acceleration limits.
//!
//! Nothing here imposes the kinematic model. Slip, skid in turns and the
//! shift of the instantaneous centre of rotation come out of the contact
//! forces (after Kozłowski & Pazderski 2004 and `plant-models.md` §2):
//!
//! ```text
//! contact:   vc_x = u − ω y_j,   vc_y = w + ω x_j
//! slip:      s = (V_side − vc_x) / max(|V_side|, |vc_x|, 0.2 m/s)
//! traction:  F_x = μ_p N_j tanh(s/s₀) − C_rr N_j tanh(vc_x/ε)
//! lateral:   F_y = −μ_l N_j tanh(vc_y/ε)
//! body:      m(u̇ − wω) = ΣF_x + G_x,  m(ẇ + uω) = ΣF_y + G_y,  I_z ω̇ = Σ(x_j F_y − y_j F_x)
//! ```
//! N_j is the static load modulated by the tyre deflection over uneven
//! ground; G is gravity on the incline. Integrated with semi-implicit Euler
//! at 1 kHz (the friction laws' stiffness bounds the step, see
//! `plant-models.md`).

use crate::geometry::{Pose, Twist};
use crate::sim::params::PlatformParams;
use crate::sim::terrain::Terrain;
use serde::{Deserialize, Serialize};

/// Which plant model a trial runs on.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantKind {
    /// The force-based model of this module.
    Dynamic,
    /// The ICR-kinematic model of [`crate::sim::icr`].
    Icr,
}

impl std::str::FromStr for PlantKind {
    type Err = crate::names::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "dynamic" => Ok(Self::Dynamic),
            "icr" => Ok(Self::Icr),
            o => Err(crate::names::UnknownName::new("plant", o, "dynamic or icr")),
        }
    }
}

/// Ground truth of the simulated robot.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantState {
    pub pose: Pose,
    /// Body-frame forward velocity u [m/s].
    pub u: f64,
    /// Body-frame lateral velocity w [m/s].
    pub w: f64,
    /// Yaw rate [rad/s].
    pub omega: f64,
    /// Rim speeds of the left and right wheels [m/s].
    pub rim: [f64; 2],
    /// Wheel angles, left and right [rad] (what the encoders count).
    pub wheel_angle: [f64; 2],
    /// Mean absolute longitudinal slip over the wheels (diagnostic).
    pub slip: f64,
    /// Energy dissipated in the contacts so far [J] (diagnostic).
    pub dissipated: f64,
    /// Work done by the wheels on the ground so far [J] (diagnostic).
    pub drive_work: f64,
}

impl PlantState {
    /// Body twist (u, ω).
    pub fn twist(&self) -> Twist {
        Twist::new(self.u, self.omega)
    }
}

/// The motor speed loops: a held (v, ω) command mapped to side rim speeds,
/// each through a first-order lag with an acceleration limit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorModel {
    pub target: [f64; 2],
}

impl MotorModel {
    /// Side rim-speed targets for a body command, with the nominal track.
    pub fn set_command(&mut self, cmd: Twist, p: &PlatformParams) {
        let half = 0.5 * p.track * cmd.omega;
        self.target = [(cmd.v - half).clamp(-p.rim_speed_max, p.rim_speed_max), (cmd.v + half).clamp(-p.rim_speed_max, p.rim_speed_max)];
    }

    /// Advances the rim speeds by dt.
    pub fn step(&self, rim: &mut [f64; 2], dt: f64, p: &PlatformParams) {
        for (r, t) in rim.iter_mut().zip(self.target) {
            let a = ((t - *r) / p.motor_tau).clamp(-p.motor_accel_max, p.motor_accel_max);
            *r += a * dt;
        }
    }
}

/// A simulated robot body: takes motor commands, integrates physics.
pub trait Plant: Send {
    /// Holds a new (v, ω) command (the 25 Hz motor interface).
    fn set_command(&mut self, cmd: Twist);
    /// Advances the physics by `dt` seconds over `terrain`.
    fn step(&mut self, dt: f64, terrain: &Terrain);
    fn state(&self) -> &PlantState;
    fn params(&self) -> &PlatformParams;
}

/// The force-based plant.
pub struct DynamicPlant {
    pub p: PlatformParams,
    pub s: PlantState,
    motors: MotorModel,
}

impl DynamicPlant {
    pub fn new(p: PlatformParams, start: Pose) -> Self {
        Self { p, s: PlantState { pose: start, ..Default::default() }, motors: MotorModel::default() }
    }
}

const G: f64 = 9.81;

impl Plant for DynamicPlant {
    fn set_command(&mut self, cmd: Twist) {
        self.motors.set_command(cmd, &self.p);
    }

    fn step(&mut self, dt: f64, terrain: &Terrain) {
        let p = &self.p;
        let s = &mut self.s;
        self.motors.step(&mut s.rim, dt, p);
        let (sn, cs) = s.pose.theta.sin_cos();
        let wheels = p.wheel_positions();
        // Wheel loads from tyre deflection over the uneven ground.
        let mut z = [0.0; 4];
        for (j, &(xj, yj)) in wheels.iter().enumerate() {
            z[j] = terrain.height(s.pose.x + cs * xj - sn * yj, s.pose.y + sn * xj + cs * yj);
        }
        let zm = z.iter().sum::<f64>() / 4.0;
        let (hx, hy) = terrain.slope(s.pose.x, s.pose.y);
        let cos_beta = 1.0 / (1.0 + hx * hx + hy * hy).sqrt();
        let n_static = p.mass * G * cos_beta / 4.0;
        let mut loads = z.map(|zj| (n_static + p.tyre_stiffness * (zj - zm)).max(0.0));
        let total: f64 = loads.iter().sum();
        if total > 0.0 {
            loads.iter_mut().for_each(|n| *n *= 4.0 * n_static / total);
        }
        let (mut fx, mut fy, mut mz, mut slip_sum, mut diss, mut work) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for (j, &(xj, yj)) in wheels.iter().enumerate() {
            let tr = terrain.traction_at(s.pose.x + cs * xj - sn * yj, s.pose.y + sn * xj + cs * yj);
            let rim = if yj > 0.0 { s.rim[0] } else { s.rim[1] };
            let vcx = s.u - s.omega * yj;
            let vcy = s.w + s.omega * xj;
            let slip = (rim - vcx) / rim.abs().max(vcx.abs()).max(0.2);
            let n = loads[j];
            let ftr = tr.mu_peak * n * (slip / tr.slip0).tanh();
            let frr = -tr.rolling * n * (vcx / p.friction_eps).tanh();
            let flat = -tr.mu_lateral * n * (vcy / p.friction_eps).tanh();
            let fxj = ftr + frr;
            fx += fxj;
            fy += flat;
            mz += xj * flat - yj * fxj;
            slip_sum += slip.abs();
            // Power: the wheel's traction acts at the rim; the ground sees the contact speed.
            work += ftr * rim * dt;
            diss += (ftr * (rim - vcx) - frr * vcx - flat * vcy) * dt;
        }
        // Gravity along the incline, in the body frame.
        let (gwx, gwy) = (-p.mass * G * hx * cos_beta, -p.mass * G * hy * cos_beta);
        let (gx, gy) = (cs * gwx + sn * gwy, -sn * gwx + cs * gwy);
        let du = (fx + gx) / p.mass + s.w * s.omega;
        let dw = (fy + gy) / p.mass - s.u * s.omega;
        let dom = mz / p.yaw_inertia;
        s.u += du * dt;
        s.w += dw * dt;
        s.omega += dom * dt;
        let (sn, cs) = s.pose.theta.sin_cos();
        s.pose.x += (s.u * cs - s.w * sn) * dt;
        s.pose.y += (s.u * sn + s.w * cs) * dt;
        s.pose.theta += s.omega * dt;
        for i in 0..2 {
            s.wheel_angle[i] += s.rim[i] / p.wheel_radius * dt;
        }
        s.slip = slip_sum / 4.0;
        s.dissipated += diss;
        s.drive_work += work;
    }

    fn state(&self) -> &PlantState {
        &self.s
    }

    fn params(&self) -> &PlatformParams {
        &self.p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::terrain::TerrainKind;

    fn drive(kind: TerrainKind, cmd: Twist, secs: f64) -> DynamicPlant {
        let mut plant = DynamicPlant::new(PlatformParams::default(), Pose::default());
        let t = Terrain::flat(kind);
        plant.set_command(cmd);
        for _ in 0..(secs * 1000.0) as usize {
            plant.step(0.001, &t);
        }
        plant
    }

    #[test]
    fn straight_driving_settles_near_the_command_with_small_slip() {
        let p = drive(TerrainKind::Firm, Twist::new(0.8, 0.0), 5.0);
        let s = p.state();
        assert!((s.u - 0.8).abs() < 0.03, "u = {}", s.u);
        assert!(s.w.abs() < 1e-6 && s.omega.abs() < 1e-6 && s.pose.y.abs() < 1e-6);
        assert!(s.slip < 0.02, "firm slip {}", s.slip);
    }

    #[test]
    fn turning_skids_and_the_icr_expands() {
        let p = drive(TerrainKind::Soft, Twist::new(0.4, 0.5), 6.0);
        let s = p.state();
        assert!(s.omega > 0.0 && s.omega < 0.5, "yaw rate {} should fall short of 0.5", s.omega);
        assert!(s.w.abs() > 1e-4, "a skid-steer robot side-slips in a turn");
    }
}
