//! The condensed QP: the state steps eliminated through the linearised
//! dynamics (full condensing), with the Gauss–Newton or the exact Hessian,
//! and the choice of which one Clarabel sees. Clarabel's copy of the data
//! (`assemble_values`) is written only when a QP reaches Clarabel.

use super::*;

impl SqpSolver {
    /// Full condensing: Δq_k = S_k Δu + c_k with S_0 = 0, c_0 = d_0,
    /// S_{k+1} = A_k S_k + B_k E_k, c_{k+1} = A_k c_k + d_k; then
    /// H = Σ S_kᵀ H_k S_k + diag(R), g = Σ S_kᵀ (H_k c_k + g_k) + g_u.
    pub(super) fn condense(&mut self, data: &OcpData, d0: Vector3<f64>) {
        let n = self.structure.horizon;
        self.sens.as_mut_slice().fill(0.0);
        self.offsets[0] = d0;
        for k in 0..n {
            let l = self.lin[k];
            for c in 0..NU * k {
                let col = Vector3::new(self.sens[(NX * k, c)], self.sens[(NX * k + 1, c)], self.sens[(NX * k + 2, c)]);
                let nc = l.a * col;
                for r in 0..3 {
                    self.sens[(NX * (k + 1) + r, c)] = nc[r];
                }
            }
            for c in 0..2 {
                for r in 0..3 {
                    self.sens[(NX * (k + 1) + r, NU * k + c)] = l.b[(r, c)];
                }
            }
            self.offsets[k + 1] = l.a * self.offsets[k] + self.defects[k];
        }
        let exact = self.uses_exact_hessian();
        let (mut h, mut g) = (std::mem::replace(&mut self.hess, DMatrix::zeros(0, 0)), std::mem::replace(&mut self.grad, DVector::zeros(0)));
        self.accumulate(exact, &mut h, &mut g);
        (self.hess, self.grad) = (h, g);
        if exact {
            for i in 0..self.hess.nrows() {
                self.hess[(i, i)] += self.settings.hessian_floor;
            }
            // Which model Clarabel sees is decided when a QP reaches it.
            self.qp_model_chosen = false;
        } else {
            self.q.copy_from_slice(self.grad.as_slice());
        }
        let offsets = std::mem::take(&mut self.offsets);
        self.write_inequality_margins(data, &offsets);
        self.offsets = offsets;
    }

    /// The condensed Hessian and gradient over the stacked sensitivities:
    /// with `exact`, Σ M_kᵀ P_k M_k over the exact stage blocks P_k on
    /// (Δq_k, Δu_k), M_k = [S_k; E_k]; otherwise Gauss–Newton's,
    /// Σ S_kᵀ Q_k S_k + diag(R). The terminal stage adds S_Nᵀ Q_N S_N.
    /// S_k is zero beyond its first 2k columns (q_k depends on u_0..u_{k−1}
    /// only), so stage k costs O(k²); the upper triangle is summed and
    /// mirrored once.
    fn accumulate(&self, exact: bool, h: &mut DMatrix<f64>, g: &mut DVector<f64>) {
        let n = self.structure.horizon;
        h.as_mut_slice().fill(0.0);
        g.as_mut_slice().fill(0.0);
        let mut cols: Vec<Vector3<f64>> = Vec::with_capacity(NU * n);
        for k in 0..=n {
            let m = &self.models[k];
            let (pqq, puq, puu) = if exact && k < n {
                let p = &self.blocks[k];
                (p.fixed_view::<3, 3>(0, 0).into_owned(), p.fixed_view::<2, 3>(3, 0).into_owned(), p.fixed_view::<2, 2>(3, 3).into_owned())
            } else {
                (m.hxx, nalgebra::Matrix2x3::zeros(), nalgebra::Matrix2::from_diagonal(&m.huu))
            };
            cols.clear();
            cols.extend((0..NU * k).map(|c| self.sens.fixed_view::<3, 1>(NX * k, c).into_owned()));
            let c = self.offsets[k];
            let (gx, gu) = (pqq * c + m.gx, puq * c + m.gu);
            let dim = h.nrows();
            for (j, sj) in cols.iter().enumerate() {
                let t = pqq * sj;
                // Column j of h (column-major), rows 0..=j.
                let hj = &mut h.as_mut_slice()[j * dim..j * dim + j + 1];
                for (hij, si) in hj.iter_mut().zip(&cols[..=j]) {
                    *hij += si.dot(&t);
                }
                g[j] += sj.dot(&gx);
            }
            if k < n {
                let u = NU * k;
                for (j, sj) in cols.iter().enumerate() {
                    let w = puq * sj;
                    h[(j, u)] += w[0];
                    h[(j, u + 1)] += w[1];
                }
                h[(u, u)] += puu[(0, 0)];
                h[(u, u + 1)] += puu[(0, 1)];
                h[(u + 1, u + 1)] += puu[(1, 1)];
                g[u] += gu[0];
                g[u + 1] += gu[1];
            }
        }
        for j in 0..h.ncols() {
            for i in 0..j {
                h[(j, i)] = h[(i, j)];
            }
        }
    }

    /// Which model Clarabel solves, decided once per QP and only when the
    /// QP needs it: the exact condensed (reduced) Hessian when it is
    /// positive definite (a Cholesky factorisation decides), so the step is
    /// Newton's. Otherwise the Gauss–Newton QP, condensed into
    /// `hess_qp`/`grad_qp` only then, finds the active set: the polish then
    /// tries the exact model on that active set (it needs the exact Hessian
    /// positive definite only on the free inputs, and verifies the KKT
    /// conditions), and the Gauss–Newton step stands when it does not
    /// verify, as it does in a saddle region far from any minimum.
    /// `hessian_floor` is on both diagonals. Writes Clarabel's `q`.
    pub(super) fn choose_qp_model(&mut self) {
        if !self.uses_exact_hessian() || self.qp_model_chosen {
            return;
        }
        self.qp_model_chosen = true;
        self.qp_is_exact = self.hess.clone().cholesky().is_some();
        if self.qp_is_exact {
            self.hess_qp.copy_from(&self.hess);
            self.grad_qp.copy_from(&self.grad);
        } else {
            let dim = self.hess.nrows();
            let (mut h, mut g) = (std::mem::replace(&mut self.hess_qp, DMatrix::zeros(0, 0)), std::mem::replace(&mut self.grad_qp, DVector::zeros(0)));
            self.accumulate(false, &mut h, &mut g);
            for i in 0..dim {
                h[(i, i)] += self.settings.hessian_floor;
            }
            (self.hess_qp, self.grad_qp) = (h, g);
        }
        self.q.copy_from_slice(self.grad_qp.as_slice());
    }
}
