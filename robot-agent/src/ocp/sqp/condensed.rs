//! The condensed QP: the state steps eliminated through the linearised
//! dynamics (full condensing), with the Gauss–Newton or the exact Hessian,
//! and the choice of which one Clarabel sees.

use super::*;

impl SqpSolver {
    /// Full condensing: Δq_k = S_k Δu + c_k with S_0 = 0, c_0 = d_0,
    /// S_{k+1} = A_k S_k + B_k E_k, c_{k+1} = A_k c_k + d_k; then
    /// H = Σ S_kᵀ H_k S_k + diag(R), g = Σ S_kᵀ (H_k c_k + g_k) + g_u.
    pub(super) fn condense(&mut self, data: &OcpData, d0: Vector3<f64>) {
        let n = self.structure.horizon;
        self.sens.fill(0.0);
        self.offsets[0] = d0;
        for k in 0..n {
            let l = self.lin[k];
            for c in 0..2 * k {
                let col = Vector3::new(self.sens[(3 * k, c)], self.sens[(3 * k + 1, c)], self.sens[(3 * k + 2, c)]);
                let nc = l.a * col;
                for r in 0..3 {
                    self.sens[(3 * k + 3 + r, c)] = nc[r];
                }
            }
            for c in 0..2 {
                for r in 0..3 {
                    self.sens[(3 * k + 3 + r, 2 * k + c)] = l.b[(r, c)];
                }
            }
            self.offsets[k + 1] = l.a * self.offsets[k] + self.defects[k];
        }
        self.hess.fill(0.0);
        self.grad.fill(0.0);
        let exact = self.uses_exact_hessian();
        if exact {
            self.hess_qp.fill(0.0);
            self.grad_qp.fill(0.0);
        }
        for k in 0..n {
            let m = &self.models[k];
            if exact {
                // Stage k's block over (Δq_k, Δu_k) = M_k Δu + (c_k, 0), M_k = [S_k; E_k].
                let cols = 2 * k + 2;
                let mut mk = DMatrix::<f64>::zeros(5, cols);
                mk.view_mut((0, 0), (3, cols)).copy_from(&self.sens.view((3 * k, 0), (3, cols)));
                (mk[(3, 2 * k)], mk[(4, 2 * k + 1)]) = (1.0, 1.0);
                let p = self.blocks[k];
                let pm = p * &mk;
                let mut hv = self.hess.view_mut((0, 0), (cols, cols));
                hv.gemm_tr(1.0, &mk, &pm, 1.0);
                let c = self.offsets[k];
                let c5 = nalgebra::Vector5::new(c[0], c[1], c[2], 0.0, 0.0);
                let g5 = nalgebra::Vector5::new(m.gx[0], m.gx[1], m.gx[2], m.gu[0], m.gu[1]);
                let mut gv = self.grad.rows_mut(0, cols);
                gv.gemv_tr(1.0, &mk, &(p * c5 + g5), 1.0);
                // The Gauss–Newton model alongside, for when the exact one is not convex.
                let mut gn = Matrix5::zeros();
                gn.fixed_view_mut::<3, 3>(0, 0).copy_from(&m.hxx);
                (gn[(3, 3)], gn[(4, 4)]) = (m.huu[0], m.huu[1]);
                let gm = gn * &mk;
                let mut hv = self.hess_qp.view_mut((0, 0), (cols, cols));
                hv.gemm_tr(1.0, &mk, &gm, 1.0);
                let mut gv = self.grad_qp.rows_mut(0, cols);
                gv.gemv_tr(1.0, &mk, &(gn * c5 + g5), 1.0);
            } else {
                for i in 0..2 {
                    self.hess[(2 * k + i, 2 * k + i)] += m.huu[i];
                    self.grad[2 * k + i] += m.gu[i];
                }
            }
        }
        for k in (if exact { n } else { 1 })..=n {
            let m = &self.models[k];
            let cols = 2 * k;
            let sk = self.sens.view((3 * k, 0), (3, cols));
            let hs = m.hxx * sk;
            let mut hv = self.hess.view_mut((0, 0), (cols, cols));
            hv.gemm_tr(1.0, &sk, &hs, 1.0);
            let gk = m.hxx * self.offsets[k] + m.gx;
            let mut gv = self.grad.rows_mut(0, cols);
            gv.gemv_tr(1.0, &sk, &gk, 1.0);
            if exact {
                let mut hv = self.hess_qp.view_mut((0, 0), (cols, cols));
                hv.gemm_tr(1.0, &sk, &hs, 1.0);
                let mut gv = self.grad_qp.rows_mut(0, cols);
                gv.gemv_tr(1.0, &sk, &gk, 1.0);
            }
        }
        if exact {
            self.choose_qp_model();
            self.q.copy_from_slice(self.grad_qp.as_slice());
        } else {
            self.q.copy_from_slice(self.grad.as_slice());
        }
        let offsets = std::mem::take(&mut self.offsets);
        self.write_inequality_margins(data, &offsets);
        self.offsets = offsets;
        self.assemble_values();
    }

    /// Which model Clarabel solves. The exact condensed (reduced) Hessian
    /// when it is positive definite (a Cholesky factorisation decides), so
    /// the step is Newton's. Otherwise the Gauss–Newton QP, already in
    /// `hess_qp`/`grad_qp`, finds the active set: the polish then tries the
    /// exact model on that active set (it needs the exact Hessian positive
    /// definite only on the free inputs, and verifies the KKT conditions),
    /// and the Gauss–Newton step stands when it does not verify, as it
    /// does in a saddle region far from any minimum. `hessian_floor` is
    /// added to both diagonals.
    pub(super) fn choose_qp_model(&mut self) {
        let dim = self.hess.nrows();
        for i in 0..dim {
            self.hess[(i, i)] += self.settings.hessian_floor;
            self.hess_qp[(i, i)] += self.settings.hessian_floor;
        }
        self.qp_is_exact = self.hess.clone().cholesky().is_some();
        if self.qp_is_exact {
            self.hess_qp.copy_from(&self.hess);
            self.grad_qp.copy_from(&self.grad);
        }
    }
}
