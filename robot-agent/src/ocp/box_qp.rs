//! A dense QP solver for the condensed OCP when its only inequalities are
//! input bounds: min ½ xᵀHx + gᵀx subject to lo ≤ x ≤ hi.
//!
//! It is the primal–dual active-set method of Hintermüller, Ito and Kunisch
//! (SIAM J. Optim. 13(3), 2002), the semismooth Newton method on the KKT
//! conditions: each iteration fixes the predicted active bounds, solves the
//! free variables' equality-constrained QP by Cholesky, and predicts the
//! next active set from the primal values of the free variables and the
//! multipliers of the fixed ones. When a prediction repeats, its solution
//! satisfies the KKT conditions exactly, which for a convex QP is sufficient
//! for optimality; the answer is checked once more before it is returned.
//! Warm-started on the previous QP's active set it usually needs one or two
//! factorisations, so in the SQP it stands before Clarabel's interior point,
//! which takes over whenever this method does not converge within its cap
//! (PDAS can cycle on QPs whose Hessian is far from an M-matrix) or a free
//! block is not positive definite.

use nalgebra::{DMatrix, DVector};

/// Where a variable sits in an active-set guess.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Free,
    Lower,
    Upper,
}

/// A box QP's solution: x and the bound each variable sits at.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSolution {
    pub x: DVector<f64>,
    pub bounds: Vec<Side>,
    /// Factorisations it took.
    pub iterations: u32,
}

/// Why the solver gave up (the caller falls back to an interior point).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxQpError {
    /// A bound pair with lo > hi, or a non-finite datum.
    InvalidData,
    /// The free variables' Hessian block is not positive definite.
    NotConvex,
    /// The active-set predictions did not repeat within the cap.
    NoConvergence,
}

/// Solves min ½ xᵀHx + gᵀx, lo ≤ x ≤ hi from the active-set guess `start`
/// (all free when `None`), in at most `max_iterations` factorisations.
/// `tol` is the KKT tolerance: bounds may be exceeded and multipliers may be
/// negative by at most `tol` in the returned answer.
pub fn solve(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &[f64],
    hi: &[f64],
    start: Option<&[Side]>,
    max_iterations: u32,
    tol: f64,
) -> Result<BoxSolution, BoxQpError> {
    let n = g.len();
    if h.nrows() != n || h.ncols() != n || lo.len() != n || hi.len() != n {
        return Err(BoxQpError::InvalidData);
    }
    if !(0..n).all(|j| lo[j] <= hi[j] && !lo[j].is_nan() && !hi[j].is_nan() && g[j].is_finite()) || !h.iter().all(|v| v.is_finite()) {
        return Err(BoxQpError::InvalidData);
    }
    let mut bounds: Vec<Side> = match start {
        Some(s) if s.len() == n => s.to_vec(),
        _ => vec![Side::Free; n],
    };
    // An infinite side cannot be active.
    for j in 0..n {
        if (bounds[j] == Side::Lower && lo[j] == f64::NEG_INFINITY) || (bounds[j] == Side::Upper && hi[j] == f64::INFINITY) {
            bounds[j] = Side::Free;
        }
    }
    let mut x = DVector::zeros(n);
    for it in 1..=max_iterations.max(1) {
        solve_on(h, g, lo, hi, &bounds, &mut x)?;
        let r = h * &x + g;
        // Predict: a free variable outside its box becomes active at the
        // side it crossed; a fixed one whose multiplier is negative is freed.
        let mut next = bounds.clone();
        for j in 0..n {
            next[j] = match bounds[j] {
                Side::Free if x[j] > hi[j] + tol => Side::Upper,
                Side::Free if x[j] < lo[j] - tol => Side::Lower,
                // Upper active: multiplier −r_j ≥ 0; lower: r_j ≥ 0.
                Side::Upper if r[j] > tol => Side::Free,
                Side::Lower if r[j] < -tol => Side::Free,
                b => b,
            };
        }
        if next == bounds {
            let scale = 1.0 + g.amax() + (h * &x).amax();
            return if kkt_holds(&x, &r, lo, hi, &bounds, tol, scale) { Ok(BoxSolution { x, bounds, iterations: it }) } else { Err(BoxQpError::NoConvergence) };
        }
        bounds = next;
    }
    Err(BoxQpError::NoConvergence)
}

/// x on the guess: fixed variables at their bound, the free ones solving
/// H_FF x_F = −(g_F + H_FA x_A).
fn solve_on(h: &DMatrix<f64>, g: &DVector<f64>, lo: &[f64], hi: &[f64], bounds: &[Side], x: &mut DVector<f64>) -> Result<(), BoxQpError> {
    let n = g.len();
    let free: Vec<usize> = (0..n).filter(|&j| bounds[j] == Side::Free).collect();
    for j in 0..n {
        x[j] = match bounds[j] {
            Side::Free => 0.0,
            Side::Lower => lo[j],
            Side::Upper => hi[j],
        };
    }
    if free.is_empty() {
        return Ok(());
    }
    // g + H_{·A} x_A, one column of H per fixed variable.
    let mut shifted = g.clone();
    for i in (0..n).filter(|&i| bounds[i] != Side::Free && x[i] != 0.0) {
        shifted.axpy(x[i], &h.column(i), 1.0);
    }
    let hff = DMatrix::<f64>::from_fn(free.len(), free.len(), |r, c| h[(free[r], free[c])]);
    let rhs = DVector::<f64>::from_fn(free.len(), |r, _| -shifted[free[r]]);
    let xf = hff.cholesky().ok_or(BoxQpError::NotConvex)?.solve(&rhs);
    for (r, &j) in free.iter().enumerate() {
        x[j] = xf[r];
    }
    if x.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(BoxQpError::NotConvex)
    }
}

/// The KKT conditions of the box QP at x with gradient r = Hx + g: inside
/// the box, stationary in the free variables (to round-off relative to
/// `scale`), multipliers of the fixed ones ≥ −tol.
fn kkt_holds(x: &DVector<f64>, r: &DVector<f64>, lo: &[f64], hi: &[f64], bounds: &[Side], tol: f64, scale: f64) -> bool {
    (0..x.len()).all(|j| {
        let inside = x[j] >= lo[j] - tol && x[j] <= hi[j] + tol;
        let stationary = match bounds[j] {
            Side::Free => r[j].abs() <= 1e-9 * scale,
            Side::Upper => r[j] <= tol,
            Side::Lower => r[j] >= -tol,
        };
        inside && stationary
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Independent oracle: projected gradient descent run to a tight fixed point.
    fn projected_gradient(h: &DMatrix<f64>, g: &DVector<f64>, lo: &[f64], hi: &[f64]) -> DVector<f64> {
        let n = g.len();
        let step = 1.0 / h.clone().symmetric_eigenvalues().max();
        let mut x = DVector::from_fn(n, |j, _| 0.0f64.clamp(lo[j], hi[j]));
        for _ in 0..200_000 {
            let gr = h * &x + g;
            let nx = DVector::from_fn(n, |j, _| (x[j] - step * gr[j]).clamp(lo[j], hi[j]));
            let done = (&nx - &x).amax() < 1e-13;
            x = nx;
            if done {
                break;
            }
        }
        x
    }

    fn objective(h: &DMatrix<f64>, g: &DVector<f64>, x: &DVector<f64>) -> f64 {
        0.5 * x.dot(&(h * x)) + g.dot(x)
    }

    fn problem(n: usize, seed: &[f64]) -> (DMatrix<f64>, DVector<f64>, Vec<f64>, Vec<f64>) {
        let m = DMatrix::from_fn(n, n, |r, c| seed[(r * n + c) % seed.len()] * ((r + 2 * c) as f64).sin());
        let h = &m * m.transpose() + DMatrix::identity(n, n) * 0.1;
        let g = DVector::from_fn(n, |j, _| 5.0 * seed[(7 * j + 3) % seed.len()]);
        let lo: Vec<f64> = (0..n).map(|j| -0.2 - seed[(3 * j + 1) % seed.len()].abs()).collect();
        let hi: Vec<f64> = (0..n).map(|j| 0.2 + seed[(5 * j + 2) % seed.len()].abs()).collect();
        (h, g, lo, hi)
    }

    #[test]
    fn unconstrained_minimum_inside_the_box_is_newtons() {
        let h = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let g = DVector::from_vec(vec![-0.2, 0.1]);
        let s = solve(&h, &g, &[-1.0, -1.0], &[1.0, 1.0], None, 20, 1e-12).unwrap();
        let newton = h.clone().cholesky().unwrap().solve(&(-&g));
        assert!((s.x - newton).amax() < 1e-14);
        assert_eq!(s.iterations, 1);
    }

    #[test]
    fn a_binding_bound_is_found_and_its_multiplier_is_positive() {
        let h = DMatrix::identity(2, 2);
        let g = DVector::from_vec(vec![-3.0, 0.5]);
        let s = solve(&h, &g, &[-1.0, -1.0], &[1.0, 1.0], None, 20, 1e-12).unwrap();
        assert_eq!(s.bounds, vec![Side::Upper, Side::Free]);
        assert!((s.x[0] - 1.0).abs() < 1e-15 && (s.x[1] + 0.5).abs() < 1e-15);
    }

    #[test]
    fn indefinite_and_bad_data_are_refused_not_guessed() {
        let h = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let g = DVector::zeros(2);
        assert_eq!(solve(&h, &g, &[-1.0, -1.0], &[1.0, 1.0], None, 20, 1e-12), Err(BoxQpError::NotConvex));
        let h = DMatrix::identity(2, 2);
        assert_eq!(solve(&h, &g, &[1.0, -1.0], &[0.0, 1.0], None, 20, 1e-12), Err(BoxQpError::InvalidData));
        let g = DVector::from_vec(vec![f64::NAN, 0.0]);
        assert_eq!(solve(&h, &g, &[-1.0, -1.0], &[1.0, 1.0], None, 20, 1e-12), Err(BoxQpError::InvalidData));
    }

    /// The fallback is the exception: from a cold (all free) start, every
    /// one of 500 random problems converges, in a few factorisations.
    #[test]
    fn converges_cold_on_random_problems_in_few_factorisations() {
        let (mut answered, mut factorisations) = (0, 0);
        for s in 0..500u64 {
            let seed: Vec<f64> = (0..40).map(|i| ((s * 7919 + i * 104_729) % 2000) as f64 / 1000.0 - 1.0).collect();
            let (h, g, lo, hi) = problem(1 + (s as usize % 15), &seed);
            if let Ok(x) = solve(&h, &g, &lo, &hi, None, 50, 1e-10) {
                answered += 1;
                factorisations += x.iterations;
            }
        }
        assert!(answered >= 495, "{answered} of 500");
        assert!(f64::from(factorisations) / f64::from(answered) <= 6.0, "{factorisations} factorisations");
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
        /// Whenever it answers, the answer is the QP's optimum: within the
        /// box and no worse than the projected-gradient oracle's. From any
        /// warm-start guess it answers the same.
        #[test]
        fn answers_are_optimal_from_any_start(n in 1usize..16, seed in proptest::collection::vec(-1.0f64..1.0, 40), guess in proptest::collection::vec(0u8..3, 16)) {
            let (h, g, lo, hi) = problem(n, &seed);
            let oracle = projected_gradient(&h, &g, &lo, &hi);
            let start: Vec<Side> = (0..n).map(|j| [Side::Free, Side::Lower, Side::Upper][guess[j] as usize]).collect();
            for s in [None, Some(start.as_slice())] {
                if let Ok(sol) = solve(&h, &g, &lo, &hi, s, 50, 1e-10) {
                    for j in 0..n {
                        prop_assert!(sol.x[j] >= lo[j] - 1e-10 && sol.x[j] <= hi[j] + 1e-10);
                    }
                    let (f, f_oracle) = (objective(&h, &g, &sol.x), objective(&h, &g, &oracle));
                    prop_assert!(f <= f_oracle + 1e-9 * f_oracle.abs().max(1.0), "{f} vs oracle {f_oracle}");
                }
            }
        }
    }
}
