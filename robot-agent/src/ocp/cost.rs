//! Least-squares stage costs with their Gauss–Newton models.
//!
//! Each stage cost is `‖r(q, u)‖²` for a weighted residual r. The SQP uses
//! the Gauss–Newton model `H = JᵀJ`, `g = Jᵀr` (the cost halved, which leaves
//! the minimiser unchanged). For the tracking cost the residual is linear up
//! to the heading wrap, so H is exact and constant.

use crate::geometry::{wrap_angle, Pose};
use crate::sliding::{SlidingSurface, Smoothing};
use crate::tracking::TrackingError;
use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

/// `Σ‖q_k − q_r,k‖²_Q + ‖u_k − u_r,k‖²_R + ‖q_N − q_r,N‖²_P`, heading error
/// wrapped (Eqs. 32, 35, 37). Weights are diagonals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingCost {
    pub q: Vector3<f64>,
    pub r: Vector2<f64>,
    pub p: Vector3<f64>,
}

/// `Σ‖s_k‖²_F + ‖u_k − u_r,k‖²_R + ‖s_N‖²_P` over the smoothed surfaces of
/// Eq. (20), evaluated on the error of q_k to the reference (nominal) state
/// (Eq. 39, with Eq. 40's u_e).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlidingCost {
    pub f: Vector2<f64>,
    pub r: Vector2<f64>,
    pub p: Vector2<f64>,
    pub surface: SlidingSurface,
    pub smoothing: Smoothing,
}

/// A stage cost of one of the two kinds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StageCost {
    Tracking(TrackingCost),
    Sliding(SlidingCost),
}

/// Quadratic model of a stage: value, state block (symmetric), input block
/// (diagonal), gradients.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageModel {
    pub value: f64,
    pub hxx: Matrix3<f64>,
    pub gx: Vector3<f64>,
    pub huu: Vector2<f64>,
    pub gu: Vector2<f64>,
}

fn tracking_error_vec(x: &Vector3<f64>, xr: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(x[0] - xr[0], x[1] - xr[1], wrap_angle(x[2] - xr[2]))
}

/// s(q; z) and ∂s/∂q for the sliding cost: Eq. (5) error of z seen from q,
/// then Eq. (20).
fn surface_and_jacobian(c: &SlidingCost, x: &Vector3<f64>, z: &Vector3<f64>) -> (Vector2<f64>, Matrix2x3<f64>) {
    let e = TrackingError::between(&Pose::new(x[0], x[1], x[2]), &Pose::new(z[0], z[1], z[2]));
    let (s, ds_de) = c.surface.smooth(&e, &c.smoothing);
    let (sn, cs) = x[2].sin_cos();
    // ∂(x_e, y_e, θ_e)/∂(x, y, θ) from Eq. (5).
    let de_dq = Matrix3::new(-cs, -sn, e.y, sn, -cs, -e.x, 0.0, 0.0, -1.0);
    (s, ds_de * de_dq)
}

impl StageCost {
    /// True when the state Hessian block is dense (sliding), false when diagonal.
    pub fn dense_state_hessian(&self) -> bool {
        matches!(self, StageCost::Sliding(_))
    }

    /// Quadratic model of stage k < N.
    pub fn stage(&self, x: &Vector3<f64>, u: &Vector2<f64>, xr: &Vector3<f64>, ur: &Vector2<f64>) -> StageModel {
        let (r_w, du) = match self {
            StageCost::Tracking(c) => (c.r, u - ur),
            StageCost::Sliding(c) => (c.r, u - ur),
        };
        let huu = r_w;
        let gu = r_w.component_mul(&du);
        let uval = du.dot(&gu);
        let (value, hxx, gx) = self.state_part(x, xr, false);
        StageModel { value: value + uval, hxx, gx, huu, gu }
    }

    /// Quadratic model of the terminal cost.
    pub fn terminal(&self, x: &Vector3<f64>, xr: &Vector3<f64>) -> StageModel {
        let (value, hxx, gx) = self.state_part(x, xr, true);
        StageModel { value, hxx, gx, ..Default::default() }
    }

    fn state_part(&self, x: &Vector3<f64>, xr: &Vector3<f64>, terminal: bool) -> (f64, Matrix3<f64>, Vector3<f64>) {
        match self {
            StageCost::Tracking(c) => {
                let w = if terminal { c.p } else { c.q };
                let e = tracking_error_vec(x, xr);
                let g = w.component_mul(&e);
                (e.dot(&g), Matrix3::from_diagonal(&w), g)
            }
            StageCost::Sliding(c) => {
                let w = if terminal { c.p } else { c.f };
                let (s, j) = surface_and_jacobian(c, x, xr);
                let ws = w.component_mul(&s);
                let wj = Matrix2x3::from_fn(|i, k| w[i] * j[(i, k)]);
                (s.dot(&ws), j.transpose() * wj, j.transpose() * ws)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sliding_gradient_matches_finite_differences_of_the_cost() {
        let c = StageCost::Sliding(SlidingCost {
            f: Vector2::new(1.0, 2.0),
            r: Vector2::new(1.0, 1.0),
            p: Vector2::new(1.0, 1.0),
            surface: SlidingSurface { lambda_y: 0.6, lambda_theta: 0.7 },
            smoothing: Smoothing::default(),
        });
        let x = Vector3::new(0.1, -0.2, 0.3);
        let z = Vector3::new(0.5, 0.1, 0.2);
        let m = c.terminal(&x, &z);
        let h = 1e-7;
        for i in 0..3 {
            let mut d = Vector3::zeros();
            d[i] = h;
            let fd = (c.terminal(&(x + d), &z).value - c.terminal(&(x - d), &z).value) / (2.0 * h);
            // value = Σ w s², gradient of value = 2 Jᵀ W s = 2 g.
            assert!((fd - 2.0 * m.gx[i]).abs() < 1e-5, "component {i}: {fd} vs {}", 2.0 * m.gx[i]);
        }
    }
}
