//! The active-set solves: a QP answered exactly on a guessed active set
//! (the hot start) or on Clarabel's (the polish), kept only when its KKT
//! conditions verify.

use super::*;
use crate::ocp::box_qp::{self, BoxQpError, Side};

impl SqpSolver {
    /// The active set of Clarabel's last solution (rows with z > s), kept for
    /// the hot start, and the verified step on it, if it verifies.
    pub(super) fn polish_solution(&mut self) -> Option<DVector<f64>> {
        let active = self.solution_active_set()?;
        let du = self.solve_on_active_set(&active);
        self.active = Some(active);
        du
    }

    /// The condensed QP solved as the equality-constrained QP of the
    /// inequality rows `active`: `[H Aₐᵀ; Aₐ 0][Δu; z] = [−g; bₐ]`, solved
    /// densely. Returns Δu only when it is the QP's exact solution: z ≥ 0 and
    /// every other row satisfied. These KKT conditions are sufficient, the QP
    /// being convex, so a returned step is the QP's optimum whatever produced
    /// the active set; anything else returns None.
    pub(super) fn solve_on_active_set(&self, active: &[usize]) -> Option<DVector<f64>> {
        if self.path_rows.is_empty() && self.term_rows.is_empty() {
            return self.solve_on_active_bounds(active);
        }
        let nv = self.n_qp;
        let mut a = DMatrix::<f64>::zeros(self.m_ineq, nv);
        self.emit_a(&mut |r, c, v| a[(r, c)] = v);
        let na = active.len();
        let mut kkt = DMatrix::<f64>::zeros(nv + na, nv + na);
        kkt.view_mut((0, 0), (nv, nv)).copy_from(&self.hess);
        let mut rhs = DVector::<f64>::zeros(nv + na);
        rhs.rows_mut(0, nv).copy_from(&(-&self.grad));
        for (j, &i) in active.iter().enumerate() {
            for c in 0..nv {
                kkt[(nv + j, c)] = a[(i, c)];
                kkt[(c, nv + j)] = a[(i, c)];
            }
            rhs[nv + j] = self.b[i];
        }
        let sol_kkt = kkt.lu().solve(&rhs)?;
        let du = sol_kkt.rows(0, nv).into_owned();
        let tol = self.settings.polish_tolerance;
        let duals_ok = sol_kkt.rows(nv, na).iter().all(|&z| z >= -tol);
        let ax = &a * &du;
        let primal_ok = (0..self.m_ineq).all(|i| ax[i] <= self.b[i] + tol);
        (duals_ok && primal_ok && du.iter().all(|v| v.is_finite())).then_some(du)
    }

    /// [`Self::solve_on_active_set`] when every inequality is an input bound
    /// (no state boxes): row 2j is Δu_j ≤ b_2j, row 2j+1 is −Δu_j ≤ b_2j+1.
    /// Active bounds fix their variables; the free ones solve
    /// H_FF Δu_F = −(g_F + H_FA Δu_A) by Cholesky; the multiplier of an
    /// active bound is ∓(HΔu + g)_j and must be ≥ 0. Same answer as the
    /// general KKT solve, a fraction of its cost.
    pub(super) fn solve_on_active_bounds(&self, active: &[usize]) -> Option<DVector<f64>> {
        let nv = self.n_qp;
        let mut fixed: Vec<Option<f64>> = vec![None; nv];
        for &row in active {
            let j = row / 2;
            let v = if row % 2 == 0 { self.b[row] } else { -self.b[row] };
            if fixed[j].replace(v).is_some() {
                return None; // both bounds of one input: degenerate, leave it to Clarabel
            }
        }
        let free: Vec<usize> = (0..nv).filter(|&j| fixed[j].is_none()).collect();
        let mut du = DVector::<f64>::from_iterator(nv, fixed.iter().map(|f| f.unwrap_or(0.0)));
        if !free.is_empty() {
            let hff = DMatrix::<f64>::from_fn(free.len(), free.len(), |r, c| self.hess[(free[r], free[c])]);
            let rhs = DVector::<f64>::from_fn(free.len(), |r, _| {
                let j = free[r];
                -(self.grad[j] + (0..nv).filter(|&i| fixed[i].is_some()).map(|i| self.hess[(j, i)] * du[i]).sum::<f64>())
            });
            let x = hff.cholesky()?.solve(&rhs);
            for (r, &j) in free.iter().enumerate() {
                du[j] = x[r];
            }
        }
        let tol = self.settings.polish_tolerance;
        let residual = &self.hess * &du + &self.grad;
        for j in 0..nv {
            let ok = match fixed[j] {
                // Upper bound active: z = −r ≥ 0; lower: z = r ≥ 0.
                Some(_) if active.contains(&(2 * j)) => residual[j] <= tol,
                Some(_) => residual[j] >= -tol,
                None => du[j] <= self.b[2 * j] + tol && -du[j] <= self.b[2 * j + 1] + tol,
            };
            if !ok || !du[j].is_finite() {
                return None;
            }
        }
        Some(du)
    }

    /// Step 2 of the fallback chain: the condensed QP with input bounds only,
    /// solved by the primal–dual active-set box solver from the previous
    /// QP's active set, on the model Clarabel would see (`hess_qp` when the
    /// exact Hessian is not convex: then its active set is tried on the
    /// exact model, as the polish tries Clarabel's). Sets the active set
    /// for the next hot start; None sends the QP on to Clarabel.
    pub(super) fn solve_box_qp(&mut self) -> Option<DVector<f64>> {
        let nv = self.n_qp;
        let (lo, hi): (Vec<f64>, Vec<f64>) = (0..nv).map(|j| (-self.b[2 * j + 1], self.b[2 * j])).unzip();
        let start = self.active.as_deref().map(|rows| {
            let mut sides = vec![Side::Free; nv];
            for &row in rows {
                sides[row / 2] = if row % 2 == 0 { Side::Upper } else { Side::Lower };
            }
            sides
        });
        let (iterations, tol) = (self.settings.box_qp_iterations, self.settings.polish_tolerance);
        let rows_of = |bounds: &[Side]| -> Vec<usize> {
            (0..nv)
                .filter_map(|j| match bounds[j] {
                    Side::Free => None,
                    Side::Upper => Some(2 * j),
                    Side::Lower => Some(2 * j + 1),
                })
                .collect()
        };
        // The QP's own model first (the exact one, or Gauss–Newton's).
        match box_qp::solve(&self.hess, &self.grad, &lo, &hi, start.as_deref(), iterations, tol) {
            Ok(sol) => {
                self.active = Some(rows_of(&sol.bounds));
                self.step_is_exact = true;
                return Some(sol.x);
            }
            Err(BoxQpError::NotConvex) if self.uses_exact_hessian() => {}
            Err(_) => return None,
        }
        // The exact model is not convex on some free set: the Gauss–Newton
        // model finds the active set, and the exact step on it is taken
        // when it verifies.
        self.choose_qp_model();
        if self.qp_is_exact {
            return None;
        }
        let sol = box_qp::solve(&self.hess_qp, &self.grad_qp, &lo, &hi, start.as_deref(), iterations, tol).ok()?;
        let rows = rows_of(&sol.bounds);
        let on_exact = self.solve_on_active_bounds(&rows);
        self.active = Some(rows);
        self.step_is_exact = on_exact.is_some();
        Some(on_exact.unwrap_or(sol.x))
    }
}
