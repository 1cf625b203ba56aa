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

    /// The condensed Hessian and gradient: with `exact`, Σ M_kᵀ P_k M_k over
    /// the exact stage blocks P_k on (Δq_k, Δu_k), M_k = [S_k; E_k];
    /// otherwise Gauss–Newton's, Σ S_kᵀ Q_k S_k + diag(R). The terminal
    /// stage adds S_Nᵀ Q_N S_N.
    ///
    /// In O(N²) (Andersson et al. 2013's condensing): with the cost-to-go
    /// W_N = Q_N, W_k = Q_k + A_kᵀ W_{k+1} A_k and, for i ≥ j,
    /// S_{k,j} = A_{k−1}⋯A_{i+1} S_{i+1,j}, the block of inputs i > j is
    /// H_ij = (W_{i+1} B_i)ᵀ S_{i+1,j} + P_uq,i S_{i,j}, the diagonal block
    /// H_ii = B_iᵀ W_{i+1} B_i + P_uu,i, and the gradient
    /// g_i = B_iᵀ w_{i+1} + P_uq,i c_i + g_u,i with
    /// w_k = Q_k c_k + g_x,k + A_kᵀ w_{k+1}.
    fn accumulate(&self, exact: bool, h: &mut DMatrix<f64>, g: &mut DVector<f64>) {
        let n = self.structure.horizon;
        h.as_mut_slice().fill(0.0);
        g.as_mut_slice().fill(0.0);
        // Stage k's blocks over (Δq_k, Δu_k): P_qq, P_uq, P_uu.
        let stage = |k: usize| {
            let m = &self.models[k];
            if exact && k < n {
                let p = &self.blocks[k];
                (p.fixed_view::<3, 3>(0, 0).into_owned(), p.fixed_view::<2, 3>(3, 0).into_owned(), p.fixed_view::<2, 2>(3, 3).into_owned())
            } else {
                (m.hxx, nalgebra::Matrix2x3::zeros(), nalgebra::Matrix2::from_diagonal(&m.huu))
            }
        };
        let s_block = |k: usize, j: usize| self.sens.fixed_view::<NX, NU>(NX * k, NU * j).into_owned();
        let (qn, _, _) = stage(n);
        let mut w_mat = qn;
        let mut w_vec = qn * self.offsets[n] + self.models[n].gx;
        let mut wb = vec![Matrix3x2::zeros(); n];
        let mut puqs = vec![nalgebra::Matrix2x3::zeros(); n];
        for i in (0..n).rev() {
            // Here w_mat = W_{i+1}, w_vec = w_{i+1}.
            let (a, b) = (self.lin[i].a, self.lin[i].b);
            let (pqq, puq, puu) = stage(i);
            let c = self.offsets[i];
            wb[i] = w_mat * b;
            puqs[i] = puq;
            let diag = b.transpose() * wb[i] + puu;
            let grad = b.transpose() * w_vec + puq * c + self.models[i].gu;
            let u = NU * i;
            for r in 0..NU {
                g[u + r] = grad[r];
                for col in 0..NU {
                    h[(u + r, u + col)] = diag[(r, col)];
                }
            }
            if i >= 1 {
                w_vec = pqq * c + self.models[i].gx + a.transpose() * w_vec;
                w_mat = pqq + a.transpose() * w_mat * a;
            }
        }
        for i in 1..n {
            for j in 0..i {
                let block = wb[i].transpose() * s_block(i + 1, j) + puqs[i] * s_block(i, j);
                for r in 0..NU {
                    for col in 0..NU {
                        h[(NU * i + r, NU * j + col)] = block[(r, col)];
                        h[(NU * j + col, NU * i + r)] = block[(r, col)];
                    }
                }
            }
        }
        // The diagonal blocks are symmetric up to rounding; make them exactly so.
        for i in 0..n {
            let u = NU * i;
            let m = 0.5 * (h[(u, u + 1)] + h[(u + 1, u)]);
            (h[(u, u + 1)], h[(u + 1, u)]) = (m, m);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ocp::{ColdStart, StageCost, TrackingCost};
    use nalgebra::Matrix2x3;

    /// The oracle: the state steps of the linearised dynamics for the input
    /// step `du`, simulated forward (no sensitivity matrices), and the
    /// quadratic model ½ΔᵀPΔ + gᵀΔ summed over the stages, in Δu alone.
    fn model_value(s: &SqpSolver, exact: bool, d0: Vector3<f64>, du: &DVector<f64>) -> f64 {
        let n = s.structure.horizon;
        let mut dq = d0;
        let mut value = 0.0;
        for k in 0..=n {
            let m = &s.models[k];
            let (pqq, puq, puu) = if exact && k < n {
                let p = &s.blocks[k];
                (p.fixed_view::<3, 3>(0, 0).into_owned(), p.fixed_view::<2, 3>(3, 0).into_owned(), p.fixed_view::<2, 2>(3, 3).into_owned())
            } else {
                (m.hxx, Matrix2x3::zeros(), nalgebra::Matrix2::from_diagonal(&m.huu))
            };
            value += 0.5 * dq.dot(&(pqq * dq)) + m.gx.dot(&dq);
            if k < n {
                let u = Vector2::new(du[NU * k], du[NU * k + 1]);
                value += 0.5 * u.dot(&(puu * u)) + u.dot(&(puq * dq)) + m.gu.dot(&u);
                dq = s.lin[k].a * dq + s.lin[k].b * u + s.defects[k];
            }
        }
        value
    }

    /// The O(N²) condensing gives the Hessian and gradient of the stage-wise
    /// quadratic model, for both Hessians, with cross terms and curvature.
    #[test]
    fn condensing_matches_the_stagewise_model() {
        for (n, exact) in [(1, false), (4, true), (10, false), (20, true)] {
            let structure = OcpStructure {
                horizon: n,
                dt: 0.2,
                cost: StageCost::Tracking(TrackingCost { q: Vector3::new(1.0, 2.0, 1.3), r: Vector2::new(0.5, 0.7), p: Vector3::new(3.0, 1.0, 2.0) }),
                state_box: None,
                terminal_box: None,
            };
            let settings = SqpSettings { hessian: if exact { crate::ocp::Hessian::Exact } else { crate::ocp::Hessian::GaussNewton }, ..Default::default() };
            let xr: Vec<_> = (0..=n).map(|k| Vector3::new(0.3 * k as f64, 0.1 * k as f64, 0.05 * k as f64)).collect();
            let ur = vec![Vector2::new(0.5, 0.2); n];
            let data = OcpData::new(&structure, Vector3::new(0.4, -1.0, 2.5), xr, ur, Vector2::new(1.0, 1.0));
            let mut s = SqpSolver::new(structure, settings);
            s.initialize_with(&data, ColdStart::Turn(1));
            // A defect in every stage, and multipliers for the curvature.
            for k in 1..=n {
                s.xs[k] += Vector3::new(0.01 * k as f64, -0.02, 0.03);
                s.lambdas[k] = Vector3::new(0.3, -0.2 * k as f64, 0.1);
            }
            s.has_multipliers = exact;
            s.prepare(&data);
            let d0 = data.x0 - s.xs[0] + Vector3::new(0.1, 0.0, -0.2);
            s.condense(&data, d0);
            let floor = if exact { s.settings.hessian_floor } else { 0.0 };
            let dim = NU * n;
            // Gradient and Hessian of the model by exact finite differences
            // (it is quadratic, so central differences are exact to rounding).
            let f = |du: &DVector<f64>| model_value(&s, exact, d0, du);
            let z = DVector::zeros(dim);
            let e = |i: usize| DVector::from_fn(dim, |r, _| if r == i { 1.0 } else { 0.0 });
            let f0 = f(&z);
            for i in 0..dim {
                let g = 0.5 * (f(&e(i)) - f(&-e(i)));
                assert!((s.grad[i] - g).abs() < 1e-8 * (1.0 + g.abs()), "N {n} exact {exact}: g[{i}] {} vs {g}", s.grad[i]);
                for j in 0..dim {
                    let hij = if i == j {
                        f(&e(i)) + f(&-e(i)) - 2.0 * f0
                    } else {
                        0.5 * (f(&(e(i) + e(j))) - f(&(e(i) - e(j))) - f(&(e(j) - e(i))) + f(&(-e(i) - e(j)))) * 0.5
                    };
                    let mine = s.hess[(i, j)] - if i == j { floor } else { 0.0 };
                    assert!((mine - hij).abs() < 1e-7 * (1.0 + hij.abs()), "N {n} exact {exact}: H[{i},{j}] {mine} vs {hij}");
                    assert_eq!(s.hess[(i, j)], s.hess[(j, i)], "H symmetric");
                }
            }
        }
    }
}
