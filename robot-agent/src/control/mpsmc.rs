//! Model-predictive sliding mode control, Section 4.7.
//!
//! * **Nominal:** the same open-loop NMPC as TBNMPC ([`NominalPlanner`]), but
//!   its constraints are tightened by the sliding-mode tube instead of α, β.
//! * **Ancillary:** an NMPC whose running cost is ‖s‖²_F + ‖u − v*‖²_R over
//!   the surfaces of Eq. (20) evaluated on the error of the estimate to the
//!   nominal state z*_k (Eq. 39), with terminal cost ‖s_N‖²_P (P = F by
//!   default). Inside the OCP, sign and |·| are smoothed
//!   ([`crate::sliding::Smoothing`]: tanh(y/ε_s), √(θ²+ε_a²) − ε_a).
//!   *Choice:* Eq. (39) writes ‖u‖²_R, Eq. (40) minimises over u_e; we
//!   penalise u_e = u − v*, since with ‖u‖² the zero-error state is not an
//!   equilibrium on a moving reference (the cost would trade tracking for
//!   slowing down).
//!
//! **Tube (Eqs. 41–47).** With τ the time since the controller started,
//! ```text
//! Φ̇ = −λΦ + γ        (41)  ⇒ Φ(τ) = γ/λ + (Φ₀ − γ/λ) e^{−λτ}
//! Ṡ = −ρS + Φ        (43)  (closed form below, S(0) = S₀)
//! Z = X ⊖ S           (42)  state box shrunk by [S₁, S₁, S₂]
//! V_v = P₁Φ₁ + Q₁     (46)
//! V_ω = (P₂Φ₂ + Q₂) / (1 − λ_θ/2)   (47)
//! ```
//! and the nominal input box is |v| ≤ v_max − V_v, |ω| ≤ ω_max − V_ω,
//! evaluated at each prediction time τ + kT. *Choices:* Eq. (47) prints
//! P₂s₂ + Q₂Φ₂; we read it, like Eq. (46), as the bound of the switching
//! term P₂s₂ + Q₂ sat(s₂/Φ₂) over the layer |s₂| ≤ Φ₂, which is P₂Φ₂ + Q₂,
//! divided by the smallest denominator of Eq. (31) on the manifold
//! (x_e = 0, σ = −1): 1 − λ_θ/2. Tightened bounds never fall below
//! 10 % of the limit. P, Q are the SMC's Table 1 gains; Φ₀, γ, λ, ρ, S₀ are
//! not given by the paper and their defaults are ours.

use crate::control::check::{self, ParamError};
use crate::control::nmpc::{diagnostics_from, validate_box, validate_common, MpcCore, Weights};
use crate::control::tbnmpc::{ancillary_data, prepare_ancillary};
use crate::control::tube::{NominalPlanner, ReinitPolicy};
use crate::control::{inputs_valid, ControlOutput, ControlStatus, Controller, Limits};
use crate::geometry::{Pose, Twist};
use crate::ocp::{OcpStructure, SlidingCost, SqpSettings, StageCost, StateBox};
use crate::reference::ReferenceWindow;
use crate::sliding::{SlidingSurface, Smoothing};
use crate::tracking::TrackingError;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The time-varying boundary layer (Eq. 41) and tube (Eq. 43).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoundaryLayer {
    /// Φ(0) for [s₁ (m), s₂ (rad)]. Default [0.1, 0.1].
    pub phi0: [f64; 2],
    /// γ. Default [0.05, 0.05] (so Φ(∞) = γ/λ = 0.05).
    pub gamma: [f64; 2],
    /// λ, the layer's convergence rate [1/s]. Default 1.
    pub lambda: f64,
    /// ρ, the tube's convergence rate [1/s]. Default 2.
    pub rho: f64,
    /// S(0) for [position (m), heading (rad)]. Default [0, 0]: the tube
    /// starts lenient and tightens to Φ/ρ.
    pub s0: [f64; 2],
}

impl Default for BoundaryLayer {
    fn default() -> Self {
        Self { phi0: [0.1, 0.1], gamma: [0.05, 0.05], lambda: 1.0, rho: 2.0, s0: [0.0, 0.0] }
    }
}

impl BoundaryLayer {
    /// Φ(τ), Eq. (41) in closed form.
    pub fn phi(&self, tau: f64) -> [f64; 2] {
        let e = (-self.lambda * tau).exp();
        [0, 1].map(|i| {
            let inf = self.gamma[i] / self.lambda;
            inf + (self.phi0[i] - inf) * e
        })
    }

    /// S(τ), Eq. (43) in closed form with Φ(τ) of Eq. (41).
    pub fn tube(&self, tau: f64) -> [f64; 2] {
        let (l, r) = (self.lambda, self.rho);
        [0, 1].map(|i| {
            let phi_inf = self.gamma[i] / l;
            let d = self.phi0[i] - phi_inf;
            let s_inf = phi_inf / r;
            // Particular response to d·e^{−λτ}.
            let (part, part0) = if (r - l).abs() > 1e-9 { (d / (r - l) * (-l * tau).exp(), d / (r - l)) } else { (d * tau * (-l * tau).exp(), 0.0) };
            s_inf + part + (self.s0[i] - s_inf - part0) * (-r * tau).exp()
        })
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        for i in 0..2 {
            check::positive(&format!("boundary_layer.phi0[{i}]"), self.phi0[i])?;
            check::positive(&format!("boundary_layer.gamma[{i}]"), self.gamma[i])?;
            check::non_negative(&format!("boundary_layer.s0[{i}]"), self.s0[i])?;
        }
        check::positive("boundary_layer.lambda", self.lambda)?;
        check::positive("boundary_layer.rho", self.rho)
    }
}

/// MPSMC parameters, Table 1.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpsmcParams {
    pub horizon: usize,
    pub dt: f64,
    /// Q_nom = diag[1, 1, 1.3], R_nom = diag[1, 1].
    pub nominal: Weights,
    /// F_aux = diag[1, 1].
    pub f_aux: [f64; 2],
    /// R_aux = diag[1, 1].
    pub r_aux: [f64; 2],
    /// P_aux (terminal), default F_aux.
    pub p_aux: Option<[f64; 2]>,
    /// λ_y = 0.6.
    pub lambda_y: f64,
    /// λ_θ = 0.7.
    pub lambda_theta: f64,
    /// Reaching rates P of Eqs. (44)–(47). Default [0.5, 0.1] (SMC, Table 1).
    pub reaching_p: [f64; 2],
    /// Switching gains Q of Eqs. (44)–(47). Default [0.1, 0.1] (SMC, Table 1).
    pub reaching_q: [f64; 2],
    pub boundary_layer: BoundaryLayer,
    pub smoothing: Smoothing,
    pub limits: Limits,
    pub state_box: Option<StateBox>,
    pub terminal_box: Option<StateBox>,
    pub reinit: ReinitPolicy,
    pub solver: SqpSettings,
    pub max_failures: u32,
    /// Paper or improved (see `control::variant`); default improved.
    pub variant: crate::control::variant::Variant,
}

impl Default for MpsmcParams {
    fn default() -> Self {
        Self {
            variant: crate::control::variant::Variant::Improved,
            horizon: 10,
            dt: 0.2,
            nominal: Weights::new([1.0, 1.0, 1.3], [1.0, 1.0]),
            f_aux: [1.0, 1.0],
            r_aux: [1.0, 1.0],
            p_aux: None,
            lambda_y: 0.6,
            lambda_theta: 0.7,
            reaching_p: [0.5, 0.1],
            reaching_q: [0.1, 0.1],
            boundary_layer: BoundaryLayer::default(),
            smoothing: Smoothing::default(),
            limits: Limits::default(),
            state_box: None,
            terminal_box: None,
            reinit: ReinitPolicy::default(),
            solver: SqpSettings::default(),
            max_failures: 3,
        }
    }
}

impl MpsmcParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        validate_common(self.horizon, self.dt, &self.limits, &self.solver)?;
        self.nominal.validate("nominal.")?;
        check::positive_definite("f_aux", &self.f_aux)?;
        check::positive_definite("r_aux", &self.r_aux)?;
        if let Some(p) = &self.p_aux {
            check::positive_definite("p_aux", p)?;
        }
        check::unit_interval("lambda_y", self.lambda_y)?;
        check::unit_interval("lambda_theta", self.lambda_theta)?;
        for i in 0..2 {
            check::non_negative(&format!("reaching_p[{i}]"), self.reaching_p[i])?;
            check::non_negative(&format!("reaching_q[{i}]"), self.reaching_q[i])?;
        }
        check::positive("smoothing.sign_width", self.smoothing.sign_width)?;
        check::positive("smoothing.abs_width", self.smoothing.abs_width)?;
        self.boundary_layer.validate()?;
        validate_box("state_box", &self.state_box)?;
        validate_box("terminal_box", &self.terminal_box)?;
        self.reinit.validate()
    }

    pub fn surface(&self) -> SlidingSurface {
        SlidingSurface { lambda_y: self.lambda_y, lambda_theta: self.lambda_theta }
    }

    /// Nominal input bounds at tube time τ (Eqs. 46–47).
    pub fn nominal_input_max(&self, tau: f64) -> Vector2<f64> {
        let phi = self.boundary_layer.phi(tau);
        let vv = self.reaching_p[0] * phi[0] + self.reaching_q[0];
        let vw = (self.reaching_p[1] * phi[1] + self.reaching_q[1]) / (1.0 - 0.5 * self.lambda_theta);
        Vector2::new((self.limits.v_max - vv).max(0.1 * self.limits.v_max), (self.limits.w_max - vw).max(0.1 * self.limits.w_max))
    }

    /// Writes the tube's tightened bounds at tube time τ into the nominal
    /// problem: inputs by Eqs. (46)–(47), state boxes by Eq. (42).
    fn tighten(&self, d: &mut crate::ocp::OcpData, tau: f64) {
        for (k, b) in d.input_bounds.iter_mut().enumerate() {
            let m = self.nominal_input_max(tau + k as f64 * self.dt);
            *b = (-m, m);
        }
        if let Some(x) = &self.state_box {
            for (k, b) in d.state_bounds.iter_mut().enumerate() {
                *b = x.shrunk(&self.state_margin(tau + (k + 1) as f64 * self.dt));
            }
        }
        if let Some(x) = &self.terminal_box {
            d.terminal_bound = Some(x.shrunk(&self.state_margin(tau + self.horizon as f64 * self.dt)));
        }
    }

    /// Nominal state-box margin at tube time τ (Eq. 42).
    pub fn state_margin(&self, tau: f64) -> Vector3<f64> {
        let s = self.boundary_layer.tube(tau);
        Vector3::new(s[0], s[0], s[1])
    }
}

/// The MPSMC controller.
pub struct Mpsmc {
    p: MpsmcParams,
    nominal: NominalPlanner,
    ancillary: MpcCore,
    t0: Option<f64>,
}

impl Mpsmc {
    pub fn new(p: MpsmcParams) -> Self {
        let nominal_ocp = OcpStructure { horizon: p.horizon, dt: p.dt, cost: p.nominal.cost(), state_box: p.state_box, terminal_box: p.terminal_box };
        let nominal = NominalPlanner::new(nominal_ocp, p.solver, p.max_failures, p.reinit);
        let cost = StageCost::Sliding(SlidingCost {
            f: Vector2::from(p.f_aux),
            r: Vector2::from(p.r_aux),
            p: Vector2::from(p.p_aux.unwrap_or(p.f_aux)),
            surface: p.surface(),
            smoothing: p.smoothing,
        });
        let ancillary =
            MpcCore::new(OcpStructure { horizon: p.horizon, dt: p.dt, cost, state_box: p.state_box, terminal_box: p.terminal_box }, p.solver, p.max_failures);
        Self { p, nominal, ancillary, t0: None }
    }
}

impl Controller for Mpsmc {
    fn name(&self) -> &'static str {
        "mpsmc"
    }

    fn step(&mut self, t: f64, state: &Pose, reference: &ReferenceWindow) -> ControlOutput {
        let started = Instant::now();
        if !inputs_valid(state, reference, self.p.horizon + 1) {
            return ControlOutput::stop(ControlStatus::InvalidInput);
        }
        let tau = t - *self.t0.get_or_insert(t);
        let nom = self.nominal.step(t, state, reference, |d| self.p.tighten(d, tau));
        if nom.outcome.status == ControlStatus::SafeStop {
            return ControlOutput::stop(ControlStatus::SafeStop);
        }
        let data = ancillary_data(&self.ancillary, state, self.nominal.plan(), &self.p.limits);
        let anc = self.ancillary.solve(&data);
        let mut diagnostics = diagnostics_from(&[&nom.outcome, &anc], started, self.ancillary.failures());
        let z = Pose::new(nom.z0[0], nom.z0[1], nom.z0[2]);
        diagnostics.nominal = Some(z);
        diagnostics.reinitialised = nom.reinitialised;
        diagnostics.surfaces = Some(self.p.surface().eval(&TrackingError::between(state, &z)));
        let command = self.p.limits.enforce(Twist::new(anc.u0[0], anc.u0[1]));
        ControlOutput { command, diagnostics }
    }

    /// Both phases ahead, as TBNMPC prepares: the next nominal solve under
    /// the tube's bounds at its time, then the ancillary linearisation.
    fn prepare(&mut self, next_reference: &ReferenceWindow) {
        let (Some(t), Some(t0)) = (next_reference.first().map(|s| s.t), self.t0) else { return };
        self.nominal.prepare(t, next_reference, |d| self.p.tighten(d, t - t0));
        if self.nominal.is_prepared() {
            prepare_ancillary(&mut self.ancillary, self.nominal.plan(), &self.p.limits);
        }
    }

    fn reset(&mut self) {
        self.nominal.reset();
        self.ancillary.reset();
        self.t0 = None;
    }

    fn limits(&self) -> Limits {
        self.p.limits
    }
}
