//! The kinematic skid-steer model of Eq. (3), `q̇ = f(q, u)`, and its RK4
//! discretisation with exact sensitivities.
//!
//! With the instantaneous centre of rotation on the body's y axis (Eq. 2 with
//! x_ICR = 0) the skid-steer robot reduces to a unicycle:
//! ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω. The NMPCs use one RK4 step per
//! shooting interval; [`rk4_step_with_jacobians`] returns ∂F/∂q and ∂F/∂u of
//! that step by forward differentiation through the four stages, which is what
//! the SQP linearises with.

use crate::geometry::{Pose, Twist};
use nalgebra::{Matrix3, Matrix3x2, Vector3};

/// Continuous-time unicycle rates, Eq. (3).
pub fn unicycle_rate(q: &Vector3<f64>, u: &Twist) -> Vector3<f64> {
    Vector3::new(u.v * q[2].cos(), u.v * q[2].sin(), u.omega)
}

fn jac_q(q: &Vector3<f64>, u: &Twist) -> Matrix3<f64> {
    let (s, c) = q[2].sin_cos();
    Matrix3::new(0.0, 0.0, -u.v * s, 0.0, 0.0, u.v * c, 0.0, 0.0, 0.0)
}

fn jac_u(q: &Vector3<f64>) -> Matrix3x2<f64> {
    let (s, c) = q[2].sin_cos();
    Matrix3x2::new(c, 0.0, s, 0.0, 0.0, 1.0)
}

/// One explicit RK4 step of length `dt` [s] with the input held constant.
pub fn rk4_step(pose: &Pose, u: &Twist, dt: f64) -> Pose {
    let q = Vector3::new(pose.x, pose.y, pose.theta);
    let k1 = unicycle_rate(&q, u);
    let k2 = unicycle_rate(&(q + 0.5 * dt * k1), u);
    let k3 = unicycle_rate(&(q + 0.5 * dt * k2), u);
    let k4 = unicycle_rate(&(q + dt * k3), u);
    let n = q + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    Pose::new(n[0], n[1], n[2])
}

/// The RK4 step and its Jacobians: next = F(q, u), A = ∂F/∂q, B = ∂F/∂u.
#[derive(Debug, Clone, Copy)]
pub struct StepJacobians {
    pub next: Vector3<f64>,
    pub a: Matrix3<f64>,
    pub b: Matrix3x2<f64>,
}

/// RK4 step with exact forward sensitivities (the same arithmetic as
/// [`rk4_step`], differentiated stage by stage).
pub fn rk4_step_with_jacobians(q: &Vector3<f64>, u: &Twist, dt: f64) -> StepJacobians {
    let i3 = Matrix3::identity();
    let h = dt;
    let q1 = *q;
    let k1 = unicycle_rate(&q1, u);
    let dk1_dq = jac_q(&q1, u);
    let dk1_du = jac_u(&q1);

    let q2 = q + 0.5 * h * k1;
    let dq2_dq = i3 + 0.5 * h * dk1_dq;
    let dq2_du = 0.5 * h * dk1_du;
    let k2 = unicycle_rate(&q2, u);
    let dk2_dq = jac_q(&q2, u) * dq2_dq;
    let dk2_du = jac_q(&q2, u) * dq2_du + jac_u(&q2);

    let q3 = q + 0.5 * h * k2;
    let dq3_dq = i3 + 0.5 * h * dk2_dq;
    let dq3_du = 0.5 * h * dk2_du;
    let k3 = unicycle_rate(&q3, u);
    let dk3_dq = jac_q(&q3, u) * dq3_dq;
    let dk3_du = jac_q(&q3, u) * dq3_du + jac_u(&q3);

    let q4 = q + h * k3;
    let dq4_dq = i3 + h * dk3_dq;
    let dq4_du = h * dk3_du;
    let k4 = unicycle_rate(&q4, u);
    let dk4_dq = jac_q(&q4, u) * dq4_dq;
    let dk4_du = jac_q(&q4, u) * dq4_du + jac_u(&q4);

    StepJacobians {
        next: q + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4),
        a: i3 + h / 6.0 * (dk1_dq + 2.0 * dk2_dq + 2.0 * dk3_dq + dk4_dq),
        b: h / 6.0 * (dk1_du + 2.0 * dk2_du + 2.0 * dk3_du + dk4_du),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_and_turn_in_place_are_exact() {
        let p = rk4_step(&Pose::new(1.0, 2.0, 0.0), &Twist::new(0.5, 0.0), 0.2);
        assert!((p.x - 1.1).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12);
        let p = rk4_step(&Pose::new(0.0, 0.0, 3.0), &Twist::new(0.0, 1.0), 0.2);
        assert!((p.theta - 3.2).abs() < 1e-12 && p.x == 0.0);
    }

    #[test]
    fn arc_matches_the_closed_form_to_rk4_accuracy() {
        // v = 1, ω = 1: a circle of radius 1. Closed form after dt.
        let dt = 0.2;
        let p = rk4_step(&Pose::default(), &Twist::new(1.0, 1.0), dt);
        assert!((p.x - dt.sin()).abs() < 1e-5);
        assert!((p.y - (1.0 - dt.cos())).abs() < 1e-5);
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let q = Vector3::new(0.3, -0.2, 2.9);
        let u = Twist::new(0.7, -0.4);
        let dt = 0.2;
        let j = rk4_step_with_jacobians(&q, &u, dt);
        let f = |q: Vector3<f64>, u: Twist| {
            let p = rk4_step(&Pose::new(q[0], q[1], q[2]), &u, dt);
            Vector3::new(p.x, p.y, p.theta)
        };
        assert!((j.next - f(q, u)).norm() < 1e-14);
        let e = 1e-6;
        for i in 0..3 {
            let mut d = Vector3::zeros();
            d[i] = e;
            let fd = (f(q + d, u) - f(q - d, u)) / (2.0 * e);
            assert!((fd - j.a.column(i)).norm() < 1e-8, "A col {i}");
        }
        let fdv = (f(q, Twist::new(u.v + e, u.omega)) - f(q, Twist::new(u.v - e, u.omega))) / (2.0 * e);
        let fdw = (f(q, Twist::new(u.v, u.omega + e)) - f(q, Twist::new(u.v, u.omega - e))) / (2.0 * e);
        assert!((fdv - j.b.column(0)).norm() < 1e-8);
        assert!((fdw - j.b.column(1)).norm() < 1e-8);
    }
}
