//! Second-order information for the SQP beyond Gauss–Newton: the curvature
//! of the dynamics constraints, weighted by their multipliers.
//!
//! The tracking cost's residuals are linear in the states and inputs, so its
//! Gauss–Newton Hessian is exact; what Gauss–Newton leaves out is the
//! Lagrangian's constraint term `Σ_k λ_{k+1}ᵀ ∇²F(q_k, u_k)` (Eq. 3 through
//! RK4). Far from the reference that term is large (large multipliers), and
//! Gauss–Newton then converges only linearly, at tens of iterations. With it,
//! the SQP converges quadratically near a solution.
//!
//! * [`dynamics_curvature`]: `Σ_i λ_i ∇²F_i` by central differences of the
//!   exact RK4 Jacobians. F is invariant under translation, so only the
//!   (θ, v, ω) block is nonzero.
//!
//! The stage blocks with this term are indefinite in general; the SQP
//! regularises the condensed (reduced) Hessian instead
//! (`SqpSolver::regularize`), as acados' `PROJECT_REDUC_HESS` does.

use crate::geometry::Twist;
use crate::model::rk4_step_with_jacobians;
use nalgebra::{Matrix3, SMatrix, Vector2, Vector3};

/// A stage's Hessian over z = (x, y, θ, v, ω).
pub type Matrix5 = SMatrix<f64, 5, 5>;

/// `Σ_i λ_i ∇²F_i(q, u)` over (θ, v, ω), with F one RK4 step of `dt`.
pub fn dynamics_curvature(q: &Vector3<f64>, u: &Vector2<f64>, dt: f64, lambda: &Vector3<f64>) -> Matrix3<f64> {
    // The gradient of λᵀF over (θ, v, ω): (Aᵀλ)_θ and Bᵀλ.
    let grad = |th: f64, v: f64, w: f64| {
        let j = rk4_step_with_jacobians(&Vector3::new(q[0], q[1], th), &Twist::new(v, w), dt);
        let at = j.a.transpose() * lambda;
        let bt = j.b.transpose() * lambda;
        Vector3::new(at[2], bt[0], bt[1])
    };
    let z = [q[2], u[0], u[1]];
    let mut h = Matrix3::zeros();
    for c in 0..3 {
        let step = 1e-5 * (1.0 + z[c].abs());
        let (mut zp, mut zm) = (z, z);
        zp[c] += step;
        zm[c] -= step;
        let d = (grad(zp[0], zp[1], zp[2]) - grad(zm[0], zm[1], zm[2])) / (2.0 * step);
        h.set_column(c, &d);
    }
    0.5 * (h + h.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// An independent oracle: second differences of λᵀF itself.
    fn second_difference(q: &Vector3<f64>, u: &Vector2<f64>, dt: f64, lambda: &Vector3<f64>, i: usize, j: usize) -> f64 {
        let f = |z: [f64; 3]| lambda.dot(&rk4_step_with_jacobians(&Vector3::new(q[0], q[1], z[0]), &Twist::new(z[1], z[2]), dt).next);
        let z = [q[2], u[0], u[1]];
        let h = 1e-4;
        let at = |di: f64, dj: f64| {
            let mut w = z;
            w[i] += di;
            w[j] += dj;
            f(w)
        };
        (at(h, h) - at(h, -h) - at(-h, h) + at(-h, -h)) / (4.0 * h * h)
    }

    proptest! {
        #[test]
        fn curvature_matches_second_differences_of_the_weighted_dynamics(
            th in -4.0..4.0f64, v in -1.5..1.5f64, w in -1.5..1.5f64, dt in 0.04..0.3f64,
            l0 in -50.0..50.0f64, l1 in -50.0..50.0f64, l2 in -50.0..50.0f64,
        ) {
            let (q, u, lambda) = (Vector3::new(1.0, -2.0, th), Vector2::new(v, w), Vector3::new(l0, l1, l2));
            let h = dynamics_curvature(&q, &u, dt, &lambda);
            for i in 0..3 {
                for j in 0..3 {
                    let oracle = second_difference(&q, &u, dt, &lambda, i, j);
                    prop_assert!((h[(i, j)] - oracle).abs() <= 1e-4 * (1.0 + oracle.abs()), "({i},{j}): {} vs {oracle}", h[(i, j)]);
                }
            }
        }
    }
}
