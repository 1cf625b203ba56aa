//! The QP's data in Clarabel's form, for both formulations: the fixed
//! sparsity patterns of P and A (built once), their values in pattern
//! order, and the inequality margins.

use super::*;

impl SqpSolver {
    /// Writes the inequality part of b. `offsets[k]` is the part of Δq_k
    /// that does not depend on the QP variables (zero in the sparse form).
    pub(super) fn write_inequality_margins(&mut self, data: &OcpData, offsets: &[Vector3<f64>]) {
        let n = self.structure.horizon;
        let mut r = self.m_eq;
        for k in 0..n {
            let (lo, hi) = data.input_bounds[k];
            for i in 0..2 {
                self.b[r] = hi[i] - self.us[k][i];
                self.b[r + 1] = self.us[k][i] - lo[i];
                r += 2;
            }
        }
        if !self.path_rows.is_empty() {
            for (k, bound) in data.state_bounds.iter().enumerate().map(|(i, b)| (i + 1, b)) {
                let (lo, hi) = bound.vectors();
                let x = self.xs[k] + offsets[k];
                for &(i, upper) in &self.path_rows {
                    self.b[r] = margin(upper, x[i], lo[i], hi[i]);
                    r += 1;
                }
            }
        }
        if let Some(tb) = data.terminal_bound.filter(|_| !self.term_rows.is_empty()) {
            let (lo, hi) = tb.vectors();
            let x = self.xs[n] + offsets[n];
            for &(i, upper) in &self.term_rows {
                self.b[r] = margin(upper, x[i], lo[i], hi[i]);
                r += 1;
            }
        }
        debug_assert_eq!(r, self.m_eq + self.m_ineq);
    }

    /// Emits P and A values in pattern order and scatters them into CSC order.
    pub(super) fn assemble_values(&mut self) {
        self.build_patterns();
        let mut vals = std::mem::take(&mut self.vals);
        vals.clear();
        self.emit_p(&mut |_, _, v| vals.push(v));
        self.p_pattern.scatter(&vals, &mut self.p_nz);
        vals.clear();
        self.emit_a(&mut |_, _, v| vals.push(v));
        self.a_pattern.scatter(&vals, &mut self.a_nz);
        self.vals = vals;
    }

    /// Emits P's upper-triangular entries in a fixed order, with the current
    /// values (placeholders while the pattern is built).
    pub(super) fn emit_p(&self, emit: &mut impl FnMut(usize, usize, f64)) {
        let n = self.structure.horizon;
        if self.settings.qp_form == QpForm::Condensed {
            for c in 0..NU * n {
                for r in 0..=c {
                    emit(r, c, if self.uses_exact_hessian() { self.hess_qp[(r, c)] } else { self.hess[(r, c)] });
                }
            }
            return;
        }
        let dense = self.structure.cost.dense_state_hessian();
        for k in 0..=n {
            let m = &self.models[k];
            let xi = OcpStructure::x_index(k);
            for c in 0..3 {
                if dense {
                    for r in 0..=c {
                        emit(xi + r, xi + c, m.hxx[(r, c)]);
                    }
                } else {
                    emit(xi + c, xi + c, m.hxx[(c, c)]);
                }
            }
            if k < n {
                let ui = OcpStructure::u_index(k);
                for i in 0..2 {
                    emit(ui + i, ui + i, m.huu[i]);
                }
            }
        }
    }

    /// Emits A's entries in a fixed order. Sparse rows: initial state,
    /// dynamics, input box, path box, terminal box. Condensed rows: input
    /// box, path box and terminal box, the state rows dense in Δu through S.
    pub(super) fn emit_a(&self, emit: &mut impl FnMut(usize, usize, f64)) {
        let n = self.structure.horizon;
        let sparse = self.settings.qp_form == QpForm::Sparse;
        let u_col = |k: usize| {
            if sparse {
                OcpStructure::u_index(k)
            } else {
                NU * k
            }
        };
        if sparse {
            for i in 0..3 {
                emit(i, i, 1.0);
            }
            for k in 0..n {
                let row = NX * (k + 1);
                let (xi, ui, xn) = (OcpStructure::x_index(k), OcpStructure::u_index(k), OcpStructure::x_index(k + 1));
                let l = &self.lin[k];
                for c in 0..3 {
                    for r in 0..3 {
                        emit(row + r, xi + c, -l.a[(r, c)]);
                    }
                }
                for c in 0..2 {
                    for r in 0..3 {
                        emit(row + r, ui + c, -l.b[(r, c)]);
                    }
                }
                for i in 0..3 {
                    emit(row + i, xn + i, 1.0);
                }
            }
        }
        let mut r = self.m_eq;
        for k in 0..n {
            for i in 0..2 {
                emit(r, u_col(k) + i, 1.0);
                emit(r + 1, u_col(k) + i, -1.0);
                r += 2;
            }
        }
        let mut state_row = |r: &mut usize, k: usize, i: usize, upper: bool| {
            let sgn = if upper { 1.0 } else { -1.0 };
            if sparse {
                emit(*r, OcpStructure::x_index(k) + i, sgn);
            } else {
                for c in 0..NU * k {
                    emit(*r, c, sgn * self.sens[(NX * k + i, c)]);
                }
            }
            *r += 1;
        };
        for k in 1..=n {
            for &(i, upper) in &self.path_rows {
                state_row(&mut r, k, i, upper);
            }
        }
        for &(i, upper) in &self.term_rows {
            state_row(&mut r, n, i, upper);
        }
    }
}
