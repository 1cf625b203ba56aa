//! The optimal control problem behind the NMPC, TBNMPC and MPSMC
//! controllers (Sections 4.5–4.7), and its SQP solver on Clarabel.
//!
//! * [`problem`]: problem *structure* (horizon, which bounds exist, cost kind)
//!   is fixed when a solver is built; problem *data* (initial state,
//!   references, bound values) changes every step. This split is what lets
//!   one Clarabel solver live for the whole run with a fixed sparsity pattern.
//! * [`cost`]: least-squares stage costs, tracking (Eq. 32/35/37) and sliding
//!   surface (Eq. 39), as residuals with Jacobians for Gauss–Newton.
//! * [`settings`]: the SQP's settings with their defaults, and its result.
//! * [`sqp`]: multiple shooting, one RK4 step per interval, SQP with a
//!   Gauss–Newton or exact Hessian and merit backtracking, real-time-
//!   iteration or converged mode, in parts (formulation, QP data, Clarabel
//!   backend, active-set solves, globalization). Linearisation (preparation)
//!   and the QP solve with the new initial state (feedback) are separate phases.
//! * [`box_qp`]: a dense primal–dual active-set solver for condensed QPs
//!   whose only inequalities are input bounds; Clarabel takes over when it
//!   does not converge.
//! * [`newton`]: the dynamics' curvature for the exact-Hessian SQP, and the
//!   projection that keeps every QP convex.
//! * [`pattern`]: fixed CSC patterns with explicit structural zeros.

pub mod box_qp;
pub mod cost;
pub mod newton;
pub mod pattern;
pub mod problem;
pub mod settings;
pub mod sqp;

pub use cost::{SlidingCost, StageCost, TrackingCost};
pub use problem::{Bound, OcpData, OcpStructure, StateBox};
pub use sqp::{ColdStart, Globalization, Hessian, QpForm, QpSettings, SqpMemory, SqpMode, SqpResult, SqpSettings, SqpSolver, SqpStatus};
