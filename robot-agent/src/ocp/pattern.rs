//! A fixed sparsity pattern for Clarabel's CSC matrices.
//!
//! Clarabel's data-update API only accepts values for the pattern given at
//! setup, and `CscMatrix::from` drops zeros, which would change the pattern
//! whenever a Jacobian entry such as −T·v·sin θ happens to be 0. Here the
//! pattern is recorded once from an ordered list of `(row, col)` entries, and
//! values arrive later in that same order, to be permuted into CSC order.

use clarabel::algebra::CscMatrix;

/// An ordered list of structural entries and its CSC layout.
#[derive(Debug, Clone)]
pub struct Pattern {
    m: usize,
    n: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    /// `slot_to_nz[i]` is where the i-th emitted entry lands in `nzval`.
    slot_to_nz: Vec<usize>,
}

impl Pattern {
    /// Builds the pattern from entries in emission order. Panics on duplicates
    /// (a programming error: the assembly routines emit each entry once).
    pub fn new(m: usize, n: usize, entries: &[(usize, usize)]) -> Self {
        let mut order: Vec<usize> = (0..entries.len()).collect();
        order.sort_by_key(|&i| (entries[i].1, entries[i].0));
        let mut colptr = vec![0usize; n + 1];
        let mut rowval = Vec::with_capacity(entries.len());
        let mut slot_to_nz = vec![0usize; entries.len()];
        for (nz, &slot) in order.iter().enumerate() {
            let (r, c) = entries[slot];
            assert!(r < m && c < n, "entry ({r},{c}) outside {m}x{n}");
            if nz > 0 {
                assert!(entries[order[nz - 1]] != (r, c), "duplicate entry ({r},{c})");
            }
            colptr[c + 1] += 1;
            rowval.push(r);
            slot_to_nz[slot] = nz;
        }
        for c in 0..n {
            colptr[c + 1] += colptr[c];
        }
        Self { m, n, colptr, rowval, slot_to_nz }
    }

    pub fn nnz(&self) -> usize {
        self.rowval.len()
    }

    /// Scatters values given in emission order into CSC order.
    pub fn scatter(&self, values: &[f64], nzval: &mut Vec<f64>) {
        nzval.clear();
        nzval.resize(self.nnz(), 0.0);
        for (slot, &v) in values.iter().enumerate() {
            nzval[self.slot_to_nz[slot]] = v;
        }
    }

    /// A CSC matrix with this pattern and the given CSC-ordered values.
    pub fn matrix(&self, nzval: Vec<f64>) -> CscMatrix<f64> {
        CscMatrix::new(self.m, self.n, self.colptr.clone(), self.rowval.clone(), nzval)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeros_stay_structural_and_values_land_in_place() {
        let p = Pattern::new(2, 2, &[(1, 1), (0, 0), (1, 0)]);
        let mut nz = Vec::new();
        p.scatter(&[3.0, 0.0, 2.0], &mut nz);
        let m = p.matrix(nz);
        assert_eq!(m.colptr, vec![0, 2, 3]);
        assert_eq!(m.rowval, vec![0, 1, 1]);
        assert_eq!(m.nzval, vec![0.0, 2.0, 3.0]);
    }
}
