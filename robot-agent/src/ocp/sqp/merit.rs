//! Globalization and optimality: the dynamics' multipliers a step implies,
//! the exact-penalty merit and its backtracking line search, and the
//! primal and dual residuals a solve reports.

use super::*;

impl SqpSolver {
    /// The dynamics' multipliers the QP step implies, from stationarity in
    /// the states, backwards: λ_N = ∇ℓ_N, λ_k = ∇_q ℓ_k + A_kᵀ λ_{k+1}, each
    /// gradient of the QP's model at the step (state-box multipliers left
    /// out; with boxes the exact Hessian is not used).
    pub(super) fn update_multipliers(&mut self) {
        let n = self.structure.horizon;
        let exact = self.uses_exact_hessian() && self.step_is_exact;
        self.lambdas[n] = self.models[n].hxx * self.dxs[n] + self.models[n].gx;
        for k in (0..n).rev() {
            let m = &self.models[k];
            let gq = if exact {
                let z = nalgebra::Vector5::new(self.dxs[k][0], self.dxs[k][1], self.dxs[k][2], self.dus[k][0], self.dus[k][1]);
                let pz = self.blocks[k] * z;
                Vector3::new(pz[0], pz[1], pz[2]) + m.gx
            } else {
                m.hxx * self.dxs[k] + m.gx
            };
            self.lambdas[k] = gq + self.lin[k].a.transpose() * self.lambdas[k + 1];
        }
        self.has_multipliers = self.lambdas.iter().all(|l| l.iter().all(|v| v.is_finite()));
    }

    /// Halved cost and ‖c‖₁ (initial-state and dynamics defects) at the
    /// iterate moved by `alpha` times the QP step.
    pub(super) fn trial(&self, data: &OcpData, alpha: f64) -> (f64, f64) {
        let n = self.structure.horizon;
        let c = self.structure.cost;
        let x = |k: usize| self.xs[k] + alpha * self.dxs[k];
        let mut infeasible = (data.x0 - x(0)).abs().sum();
        let mut f = 0.0;
        for k in 0..n {
            let (xk, uk) = (x(k), self.us[k] + alpha * self.dus[k]);
            f += c.stage(&xk, &uk, &data.state_ref[k], &data.input_ref[k]).value;
            let next = crate::model::rk4_step(&crate::geometry::Pose::new(xk[0], xk[1], xk[2]), &Twist::new(uk[0], uk[1]), self.structure.dt);
            infeasible += (Vector3::new(next.x, next.y, next.theta) - x(k + 1)).abs().sum();
        }
        f += c.terminal(&x(n), &data.state_ref[n]).value;
        (0.5 * f, infeasible)
    }

    /// Backtracking on the merit φ = f/2 + μ‖c‖₁ along the QP step; the
    /// penalty μ is raised to 1.1 × the largest multiplier. Returns the step
    /// factor: the first of 1, ½, ¼, … (12 halvings) with φ below the Armijo
    /// line, or the last tried.
    pub(super) fn line_search(&mut self, data: &OcpData) -> f64 {
        let n = self.structure.horizon;
        let lambda_max = self.lambdas.iter().map(|l| l.amax()).fold(0.0, f64::max);
        self.penalty = self.penalty.max(1.1 * lambda_max + 1e-9);
        let (f0, c0) = self.trial(data, 0.0);
        let phi0 = f0 + self.penalty * c0;
        let slope: f64 = (0..n).map(|k| self.models[k].gx.dot(&self.dxs[k]) + self.models[k].gu.dot(&self.dus[k])).sum::<f64>()
            + self.models[n].gx.dot(&self.dxs[n])
            - self.penalty * c0;
        if !(slope < 0.0 && phi0.is_finite()) {
            return 1.0;
        }
        let mut alpha = 1.0;
        for _ in 0..12 {
            let (f, c) = self.trial(data, alpha);
            if f + self.penalty * c <= phi0 + 1e-4 * alpha * slope {
                return alpha;
            }
            alpha *= 0.5;
        }
        alpha
    }

    /// How converged the iterate is, in one pass of RK4 with Jacobians:
    /// the largest dynamics defect, the primal residual (that or the
    /// initial-state defect), ‖c‖₁ for the merit, and the dual residual
    /// (full cost units): the Lagrangian's input gradient with first-order
    /// multipliers (λ_N = ∇ℓ_N, λ_k = ∇_q ℓ_k + A_kᵀ λ_{k+1}), projected on
    /// the input bounds (at a bound only the wrong sign counts).
    pub(super) fn residuals(&self, data: &OcpData) -> Residuals {
        let n = self.structure.horizon;
        let c = self.structure.cost;
        let d0 = data.x0 - self.xs[0];
        let (mut max_defect, mut l1): (f64, f64) = (0.0, d0.abs().sum());
        let mut lambda = c.terminal(&self.xs[n], &data.state_ref[n]).gx;
        let mut dual: f64 = 0.0;
        for k in (0..n).rev() {
            let u = self.us[k];
            let j = rk4_step_with_jacobians(&self.xs[k], &Twist::new(u[0], u[1]), self.structure.dt);
            let defect = j.next - self.xs[k + 1];
            max_defect = max_defect.max(defect.amax());
            l1 += defect.abs().sum();
            let m = c.stage(&self.xs[k], &u, &data.state_ref[k], &data.input_ref[k]);
            let r = m.gu + j.b.transpose() * lambda;
            let (lo, hi) = data.input_bounds[k];
            for i in 0..2 {
                let v = if u[i] >= hi[i] - 1e-9 {
                    r[i].max(0.0)
                } else if u[i] <= lo[i] + 1e-9 {
                    (-r[i]).max(0.0)
                } else {
                    r[i].abs()
                };
                dual = dual.max(v);
            }
            lambda = m.gx + j.a.transpose() * lambda;
        }
        Residuals { max_defect, primal: max_defect.max(d0.amax()), infeasibility: l1, dual: 2.0 * dual }
    }
}

/// [`SqpSolver::residuals`]' figures.
pub(super) struct Residuals {
    pub max_defect: f64,
    pub primal: f64,
    /// ‖c‖₁: initial-state and dynamics defects.
    pub infeasibility: f64,
    pub dual: f64,
}
