//! Structure and data of the multiple-shooting OCP.
//!
//! ```text
//! min  Σ_{k<N} ℓ_k(q_k, u_k) + ℓ_N(q_N)
//! s.t. q_0 = q̂                      (initial state, Eq. 33)
//!      q_{k+1} = F_RK4(q_k, u_k)     (Eq. 3, one RK4 step of length T)
//!      u_lo,k ≤ u_k ≤ u_hi,k          (input box U, always on)
//!      q_k ∈ Q, k = 1..N              (optional state box)
//!      q_N ∈ Q_f                      (optional terminal box)
//! ```
//! Decision vector, stage-wise: `w = [q_0, u_0, q_1, u_1, …, u_{N−1}, q_N]`.

use crate::ocp::cost::StageCost;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// An optional `[lower, upper]` interval on one state component.
pub type Bound = Option<[f64; 2]>;

/// A box on the state `(x, y, θ)`; `None` components are unconstrained, and
/// are left out of the QP rather than given huge bounds.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateBox {
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<[f64; 2]>))]
    pub x: Bound,
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<[f64; 2]>))]
    pub y: Bound,
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<[f64; 2]>))]
    pub theta: Bound,
}

impl StateBox {
    pub fn components(&self) -> [Bound; 3] {
        [self.x, self.y, self.theta]
    }

    /// Lower and upper vectors, ±∞ where unconstrained.
    pub fn vectors(&self) -> (Vector3<f64>, Vector3<f64>) {
        let c = self.components();
        let lo = Vector3::from_fn(|i, _| c[i].map_or(f64::NEG_INFINITY, |b| b[0]));
        let hi = Vector3::from_fn(|i, _| c[i].map_or(f64::INFINITY, |b| b[1]));
        (lo, hi)
    }

    /// The box shrunk towards its centre by `factor` ∈ (0, 1] (Z = αX).
    pub fn scaled(&self, factor: f64) -> StateBox {
        let s = |b: Bound| {
            b.map(|[lo, hi]| {
                let (m, h) = (0.5 * (lo + hi), 0.5 * (hi - lo) * factor);
                [m - h, m + h]
            })
        };
        StateBox { x: s(self.x), y: s(self.y), theta: s(self.theta) }
    }

    /// The box shrunk by `margin` on every side (Z = X ⊖ S, Eq. 42); an
    /// interval never inverts, it collapses to its midpoint.
    pub fn shrunk(&self, margin: &Vector3<f64>) -> StateBox {
        let s = |b: Bound, d: f64| {
            b.map(|[lo, hi]| {
                let m = 0.5 * (lo + hi);
                [(lo + d).min(m), (hi - d).max(m)]
            })
        };
        StateBox { x: s(self.x, margin[0]), y: s(self.y, margin[1]), theta: s(self.theta, margin[2]) }
    }
}

/// What is fixed for the life of a solver: the QP's dimensions and pattern.
#[derive(Debug, Clone, PartialEq)]
pub struct OcpStructure {
    /// Number of shooting intervals N ≥ 1.
    pub horizon: usize,
    /// Interval length T [s].
    pub dt: f64,
    /// The stage cost (its kind fixes the Hessian pattern).
    pub cost: StageCost,
    /// Path state box on q_1..q_N; only its `Some` components become rows.
    pub state_box: Option<StateBox>,
    /// Terminal box on q_N.
    pub terminal_box: Option<StateBox>,
}

impl OcpStructure {
    pub const NX: usize = 3;
    pub const NU: usize = 2;

    /// Number of decision variables, 5N + 3.
    pub fn n_vars(&self) -> usize {
        (Self::NX + Self::NU) * self.horizon + Self::NX
    }

    /// Index of q_k in w.
    pub fn x_index(k: usize) -> usize {
        (Self::NX + Self::NU) * k
    }

    /// Index of u_k in w.
    pub fn u_index(k: usize) -> usize {
        (Self::NX + Self::NU) * k + Self::NX
    }
}

/// Everything that changes from one solve to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct OcpData {
    /// Measured (or nominal) initial state q̂, heading continuous.
    pub x0: Vector3<f64>,
    /// N+1 reference states, headings unwrapped next to `x0`.
    pub state_ref: Vec<Vector3<f64>>,
    /// N reference inputs.
    pub input_ref: Vec<Vector2<f64>>,
    /// N input boxes `(lo, hi)`.
    pub input_bounds: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// N path boxes for q_1..q_N (values for the structure's `state_box` rows).
    pub state_bounds: Vec<StateBox>,
    /// Terminal box values.
    pub terminal_bound: Option<StateBox>,
}

impl OcpData {
    /// Data with symmetric input limits on every stage and the structure's
    /// boxes as they are.
    pub fn new(structure: &OcpStructure, x0: Vector3<f64>, state_ref: Vec<Vector3<f64>>, input_ref: Vec<Vector2<f64>>, u_max: Vector2<f64>) -> Self {
        let n = structure.horizon;
        Self {
            x0,
            state_ref,
            input_ref,
            input_bounds: vec![(-u_max, u_max); n],
            state_bounds: structure.state_box.map(|b| vec![b; n]).unwrap_or_default(),
            terminal_bound: structure.terminal_box,
        }
    }
}
