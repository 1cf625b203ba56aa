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
//! * [`dynamics_curvature`]: `Σ_i λ_i ∇²F_i` in closed form: one RK4 step of
//!   the unicycle is an explicit function of (θ, v, ω). F is invariant under
//!   translation, so only the (θ, v, ω) block is nonzero.
//!
//! The stage blocks with this term are indefinite in general; the SQP
//! regularises the condensed (reduced) Hessian instead
//! (`SqpSolver::regularize`), as acados' `PROJECT_REDUC_HESS` does.

use nalgebra::{Matrix3, SMatrix, Vector2, Vector3};

/// A stage's Hessian over z = (x, y, θ, v, ω).
pub type Matrix5 = SMatrix<f64, 5, 5>;

/// `Σ_i λ_i ∇²F_i(q, u)` over (θ, v, ω), with F one RK4 step of `dt`.
///
/// For the unicycle (Eq. 3) the heading rate is ω whatever the stage's
/// position, so RK4's stage headings are θ, θ + hω/2 (twice) and θ + hω,
/// and one step is exactly
/// x⁺ = x + (hv/6) C, y⁺ = y + (hv/6) S, θ⁺ = θ + hω, with
/// C = cos θ + 4 cos(θ + a) + cos(θ + 2a), S likewise with sin, a = hω/2.
/// So λᵀF = (hv/6) Φ + terms linear in (x, y, θ, ω), Φ = λ_x C + λ_y S,
/// and its Hessian over (θ, v, ω) is, analytically,
/// [[hv/6 Φ_θθ, h/6 Φ_θ, hv/6 Φ_θω], [·, 0, h/6 Φ_ω], [·, ·, hv/6 Φ_ωω]].
/// The test checks it against second differences of the RK4 step itself.
pub fn dynamics_curvature(q: &Vector3<f64>, u: &Vector2<f64>, dt: f64, lambda: &Vector3<f64>) -> Matrix3<f64> {
    let (h, th, v, w) = (dt, q[2], u[0], u[1]);
    let a = 0.5 * h * w;
    let (s0, c0) = th.sin_cos();
    let (s1, c1) = (th + a).sin_cos();
    let (s2, c2) = (th + 2.0 * a).sin_cos();
    let (lx, ly) = (lambda[0], lambda[1]);
    // Derivatives of C and S in θ and ω (∂a/∂ω = h/2).
    let c_t = -s0 - 4.0 * s1 - s2;
    let c_w = -2.0 * h * s1 - h * s2;
    let c_tt = -c0 - 4.0 * c1 - c2;
    let c_tw = -2.0 * h * c1 - h * c2;
    let c_ww = -h * h * c1 - h * h * c2;
    let s_t = c0 + 4.0 * c1 + c2;
    let s_w = 2.0 * h * c1 + h * c2;
    let s_tt = -s0 - 4.0 * s1 - s2;
    let s_tw = -2.0 * h * s1 - h * s2;
    let s_ww = -h * h * s1 - h * h * s2;
    let phi = |dc: f64, ds: f64| lx * dc + ly * ds;
    let (k, kv) = (h / 6.0, h * v / 6.0);
    let tv = k * phi(c_t, s_t);
    let vw = k * phi(c_w, s_w);
    let tw = kv * phi(c_tw, s_tw);
    Matrix3::new(kv * phi(c_tt, s_tt), tv, tw, tv, 0.0, vw, tw, vw, kv * phi(c_ww, s_ww))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Twist;
    use crate::model::rk4_step_with_jacobians;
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
