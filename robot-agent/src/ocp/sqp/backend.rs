//! The Clarabel backend of the SQP: one `DefaultSolver` for the run,
//! created on the first QP and updated in place after, loose or exact
//! settings, re-solves, and the active set of a solution.

use super::*;

impl SqpSolver {
    pub(super) fn usable(status: SolverStatus) -> bool {
        matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved)
    }

    /// Rows of Clarabel's last solution whose multiplier exceeds their slack.
    pub(super) fn solution_active_set(&self) -> Option<Vec<usize>> {
        let sol = &self.solver.as_ref()?.solution;
        if sol.z.len() != self.m_ineq || !sol.x.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some((0..self.m_ineq).filter(|&i| sol.z[i] > sol.s[i]).collect())
    }

    /// Polished answers: condensed form with polish on.
    pub(super) fn polishes(&self) -> bool {
        self.settings.polish && self.settings.qp_form == QpForm::Condensed
    }

    /// Clarabel's regular settings: loose when the answer is polished, exact
    /// otherwise ([`QpSettings`]).
    pub(super) fn clarabel_settings(&self) -> DefaultSettings<f64> {
        if self.polishes() {
            self.settings.qp.clarabel()
        } else {
            self.settings.qp.exact().clarabel()
        }
    }

    /// Solves the QP already loaded into Clarabel again with `qp`'s
    /// tolerances, then restores the regular settings.
    pub(super) fn resolve_with(&mut self, qp: QpSettings) -> Result<(SolverStatus, u32), ()> {
        let regular = self.clarabel_settings();
        let solver = self.solver.as_mut().ok_or(())?;
        solver.update_settings(qp.clarabel()).map_err(|_| ())?;
        solver.solve();
        let out = (solver.solution.status, solver.solution.iterations);
        solver.update_settings(regular).map_err(|_| ())?;
        Ok(out)
    }

    /// Creates the Clarabel solver on first use, otherwise updates its data,
    /// then solves.
    pub(super) fn solve_qp(&mut self) -> Result<(SolverStatus, u32), ()> {
        let solver = match self.solver.as_mut() {
            Some(s) => {
                s.update_P(&self.p_nz).map_err(|_| ())?;
                s.update_A(&self.a_nz).map_err(|_| ())?;
                s.update_q(&self.q).map_err(|_| ())?;
                s.update_b(&self.b).map_err(|_| ())?;
                s
            }
            None => {
                let p: CscMatrix<f64> = self.p_pattern.matrix(self.p_nz.clone());
                let a: CscMatrix<f64> = self.a_pattern.matrix(self.a_nz.clone());
                let mut cones: Vec<SupportedConeT<f64>> = Vec::with_capacity(2);
                if self.m_eq > 0 {
                    cones.push(ZeroConeT(self.m_eq));
                }
                cones.push(NonnegativeConeT(self.m_ineq));
                let s = DefaultSolver::new(&p, &self.q, &a, &self.b, &cones, self.clarabel_settings()).map_err(|_| ())?;
                self.solver.insert(s)
            }
        };
        solver.solve();
        Ok((solver.solution.status, solver.solution.iterations))
    }
}
