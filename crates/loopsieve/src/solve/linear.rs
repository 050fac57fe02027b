//! The sparse symmetric positive-definite system `H δ = −g`, factorised with faer's sparse
//! Cholesky. The sparsity pattern (upper triangle, compressed columns) is fixed when the
//! system is built; the fill-reducing ordering and the symbolic factorisation are computed
//! once and reused by every numeric factorisation.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltError;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw,
    SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// Why a factorisation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FactorError {
    /// The matrix is not numerically positive definite; the variable (column of the
    /// original ordering) where elimination broke down.
    NotPositiveDefinite { column: usize },
    /// faer could not allocate its workspace.
    OutOfMemory,
}

pub struct SparseSystem {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Values of the upper triangle, in compressed-column order.
    pub values: Vec<f64>,
    /// Index into `values` of each diagonal entry.
    diag: Vec<usize>,
    work: Vec<f64>,
    block_starts: Vec<usize>,
    block_of: Vec<u32>,
    /// Per block column: `(row block, offset of its first row within each column)`.
    col_rows: Vec<Vec<(usize, usize)>>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    buffer: MemBuffer,
}

impl SparseSystem {
    /// Builds the pattern from scalar upper-triangle entries `(row, col)` with `row ≤ col`
    /// (duplicates allowed; the diagonal is always included).
    pub fn new(n: usize, entries: Vec<(usize, usize)>) -> Result<SparseSystem, FactorError> {
        let blocks: Vec<usize> = (0..=n).collect();
        Self::from_blocks(&blocks, entries)
    }

    /// Builds the pattern from dense blocks: `block_starts` (ascending, first 0, last `n`)
    /// delimits groups of columns (a pose's tangent components, a switch), and
    /// `block_pairs` lists the coupled blocks `(row block ≤ column block)`; every block's
    /// diagonal is included. The fill-reducing ordering is AMD on the block graph — much
    /// cheaper than scalar AMD, and it keeps each pose's columns together, which the
    /// supernodal factorisation turns into dense kernels.
    pub fn from_blocks(
        block_starts: &[usize],
        mut block_pairs: Vec<(usize, usize)>,
    ) -> Result<SparseSystem, FactorError> {
        let nb = block_starts.len() - 1;
        let n = block_starts[nb];
        block_pairs.extend((0..nb).map(|b| (b, b)));
        block_pairs.sort_unstable_by_key(|&(r, c)| (c, r));
        block_pairs.dedup();
        let size = |b: usize| block_starts[b + 1] - block_starts[b];
        let mut block_of = vec![0u32; n];
        for b in 0..nb {
            block_of[block_starts[b]..block_starts[b + 1]].fill(b as u32);
        }
        // rows of block column bc: its row blocks in ascending order; the diagonal is last
        let mut col_rows: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nb];
        for &(br, bc) in &block_pairs {
            debug_assert!(br <= bc);
            let offset = col_rows[bc].iter().map(|&(b, _)| size(b)).sum();
            col_rows[bc].push((br, offset));
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        col_ptr.push(0usize);
        let mut row_idx = Vec::new();
        for (bc, rows) in col_rows.iter().enumerate() {
            for c in block_starts[bc]..block_starts[bc + 1] {
                for &(br, _) in rows {
                    let end = if br == bc { c + 1 } else { block_starts[br + 1] };
                    row_idx.extend(block_starts[br]..end);
                }
                col_ptr.push(row_idx.len());
            }
        }
        let diag = (0..n).map(|c| col_ptr[c + 1] - 1).collect();
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let (fwd, inv) = block_ordering(block_starts, &block_pairs)?;
        let perm = faer::perm::PermRef::new_checked(&fwd, &inv, n);
        // Measured on the bundled graphs: faer's automatic choice picks the simplicial
        // factorisation for most 2D and some 3D graphs, which is 1.4–4× slower here than the
        // supernodal one (dense kernels on the pose blocks). faer's default supernode
        // relaxation was the fastest of those tried, and its parallel factorisation (rayon,
        // 2 threads) was 1.3–2.6× slower than the sequential one on these sizes.
        let threshold = faer::sparse::linalg::SupernodalThreshold::FORCE_SUPERNODAL;

        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Upper,
            SymmetricOrdering::Custom(perm),
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: threshold,
                ..Default::default()
            },
        )
        .map_err(|_| FactorError::OutOfMemory)?;
        let req = symbolic
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        let buffer = MemBuffer::try_new(req).map_err(|_| FactorError::OutOfMemory)?;
        let nnz = row_idx.len();
        Ok(SparseSystem {
            n,
            l_values: vec![0.0; symbolic.len_val()],
            symbolic,
            col_ptr,
            row_idx,
            values: vec![0.0; nnz],
            work: vec![0.0; nnz],
            diag,
            buffer,
            block_starts: block_starts.to_vec(),
            block_of,
            col_rows,
        })
    }

    /// Index into [`SparseSystem::values`] of entry `(row, col)` (either triangle) when
    /// the blocks of `row` and `col` are coupled in the pattern.
    #[inline]
    pub fn slot(&self, row: usize, col: usize) -> Option<usize> {
        let (r, c) = if row <= col { (row, col) } else { (col, row) };
        let (br, bc) = (self.block_of[r] as usize, self.block_of[c] as usize);
        let rows = &self.col_rows[bc];
        let k = rows.binary_search_by_key(&br, |&(b, _)| b).ok()?;
        Some(self.col_ptr[c] + rows[k].1 + (r - self.block_starts[br]))
    }

    pub fn dim(&self) -> usize {
        self.n
    }

    /// Number of stored entries of the upper triangle of `H`.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Number of stored entries of the Cholesky factor.
    pub fn factor_nnz(&self) -> usize {
        self.l_values.len()
    }

    /// Index into [`SparseSystem::values`] of entry `(row, col)`, `row ≤ col`; `None` when
    /// it is not in the pattern.
    pub fn index(&self, row: usize, col: usize) -> Option<usize> {
        let (r, c) = if row <= col { (row, col) } else { (col, row) };
        let lo = self.col_ptr[c];
        let hi = self.col_ptr[c + 1];
        self.row_idx[lo..hi].binary_search(&r).ok().map(|k| lo + k)
    }

    pub fn clear(&mut self) {
        self.values.iter_mut().for_each(|v| *v = 0.0);
    }

    pub fn diagonal(&self, k: usize) -> f64 {
        self.values[self.diag[k]]
    }

    /// Factorises `H + λ·D` with `D = diag(max(H_kk, floor))` (Marquardt's scaling; λ = 0
    /// is plain Gauss–Newton). Call [`SparseSystem::solve_in_place`] next.
    pub fn factorize(&mut self, lambda: f64, floor: f64) -> Result<(), FactorError> {
        self.work.copy_from_slice(&self.values);
        if lambda > 0.0 {
            for &d in &self.diag {
                self.work[d] += lambda * self.values[d].max(floor);
            }
        }
        let a = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx),
            &self.work,
        );
        let stack = MemStack::new(&mut self.buffer);
        let res = self.symbolic.factorize_numeric_llt(
            &mut self.l_values,
            a,
            Side::Upper,
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        );
        match res {
            Ok(_) => self.check_pivots(),
            Err(LltError::NonPositivePivot { index }) => {
                // faer's simplicial factorisation reports the pivot 1-based, the
                // supernodal one 0-based (both in the permuted order).
                let index = match self.symbolic.raw() {
                    SymbolicCholeskyRaw::Simplicial(_) => index.saturating_sub(1),
                    SymbolicCholeskyRaw::Supernodal(_) => index,
                }
                .min(self.n.saturating_sub(1));
                let column = match self.symbolic.perm() {
                    Some(p) => p.arrays().0.get(index).copied().unwrap_or(index),
                    None => index,
                };
                Err(FactorError::NotPositiveDefinite { column })
            }
        }
    }

    /// Rejects a factorisation whose pivots collapsed to rounding noise: a pivot `L_jj²`
    /// below `1e-13 · A_jj` means column `j` is (numerically) a combination of the others,
    /// which dense kernels may not flag as a non-positive pivot.
    fn check_pivots(&self) -> Result<(), FactorError> {
        const RELATIVE_PIVOT: f64 = 1e-13;
        let SymbolicCholeskyRaw::Supernodal(sym) = self.symbolic.raw() else {
            return Ok(());
        };
        let fwd = self.symbolic.perm().map(|p| p.arrays().0.to_vec());
        let llt = faer::sparse::linalg::cholesky::supernodal::SupernodalLltRef::new(sym, &self.l_values);
        for s in 0..sym.n_supernodes() {
            let node = llt.supernode(s);
            let start = node.start();
            let val = node.val();
            for j in 0..val.ncols() {
                let col = fwd.as_ref().map_or(start + j, |f| f[start + j]);
                let pivot = val[(j, j)] * val[(j, j)];
                let a = self.work[self.diag[col]];
                if pivot.is_nan() || pivot <= RELATIVE_PIVOT * a.abs() {
                    return Err(FactorError::NotPositiveDefinite { column: col });
                }
            }
        }
        Ok(())
    }

    /// Solves with the last factorisation, overwriting `rhs` with the solution.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let llt = faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.l_values);
        let stack = MemStack::new(&mut self.buffer);
        let m = MatMut::from_column_major_slice_mut(rhs, self.n, 1);
        llt.solve_in_place_with_conj(Conj::No, m, Par::Seq, stack);
    }
}

/// AMD on the block graph, expanded to a scalar permutation `(forward, inverse)`.
fn block_ordering(
    block_starts: &[usize],
    block_pairs: &[(usize, usize)],
) -> Result<(Vec<usize>, Vec<usize>), FactorError> {
    let nb = block_starts.len() - 1;
    let n = block_starts[nb];
    // block_pairs are sorted by (column, row); keep the strictly upper ones
    let mut col_ptr = vec![0usize; nb + 1];
    let mut row_idx = Vec::with_capacity(block_pairs.len());
    for &(r, c) in block_pairs.iter().filter(|(r, c)| r != c) {
        col_ptr[c + 1] += 1;
        row_idx.push(r);
    }
    for c in 0..nb {
        col_ptr[c + 1] += col_ptr[c];
    }
    let block_pattern = SymbolicSparseColMatRef::new_checked(nb, nb, &col_ptr, None, &row_idx);
    let mut bfwd = vec![0usize; nb];
    let mut binv = vec![0usize; nb];
    let mut mem = MemBuffer::try_new(faer::sparse::linalg::amd::order_scratch::<usize>(
        nb,
        row_idx.len(),
    ))
    .map_err(|_| FactorError::OutOfMemory)?;
    faer::sparse::linalg::amd::order(
        &mut bfwd,
        &mut binv,
        block_pattern,
        Default::default(),
        MemStack::new(&mut mem),
    )
    .map_err(|_| FactorError::OutOfMemory)?;
    let mut fwd = Vec::with_capacity(n);
    for &b in &bfwd {
        fwd.extend(block_starts[b]..block_starts[b + 1]);
    }
    let mut inv = vec![0usize; n];
    for (k, &c) in fwd.iter().enumerate() {
        inv[c] = k;
    }
    Ok((fwd, inv))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_spd_system_and_reuses_the_symbolic_factorisation() {
        // tridiagonal 2 −1 matrix, n = 5
        let n = 5;
        let entries: Vec<_> = (0..n - 1).map(|k| (k, k + 1)).collect();
        let mut s = SparseSystem::new(n, entries).unwrap();
        for round in 0..2 {
            s.clear();
            let scale = 1.0 + round as f64;
            for k in 0..n {
                let d = s.index(k, k).unwrap();
                s.values[d] = 2.0 * scale;
                if k + 1 < n {
                    let o = s.index(k, k + 1).unwrap();
                    s.values[o] = -scale;
                }
            }
            s.factorize(0.0, 0.0).unwrap();
            let x_true = [1.0, -2.0, 3.0, 0.5, 4.0];
            let mut b = vec![0.0; n];
            for i in 0..n {
                b[i] = 2.0 * scale * x_true[i];
                if i > 0 {
                    b[i] -= scale * x_true[i - 1];
                }
                if i + 1 < n {
                    b[i] -= scale * x_true[i + 1];
                }
            }
            s.solve_in_place(&mut b);
            for i in 0..n {
                assert!((b[i] - x_true[i]).abs() < 1e-12);
            }
        }
        assert_eq!(s.index(0, 2), None);
        assert_eq!(s.slot(0, 2), None);
        assert_eq!(s.slot(1, 0), s.index(0, 1));
    }

    #[test]
    fn block_pattern_slots_agree_with_the_scalar_pattern() {
        // blocks of sizes 3, 1, 2: columns 0-2, 3, 4-5; couple (0,2) and (1,2)
        let s = SparseSystem::from_blocks(&[0, 3, 4, 6], vec![(0, 2), (1, 2)]).unwrap();
        assert_eq!(s.dim(), 6);
        for c in 0..6 {
            for r in 0..=c {
                assert_eq!(s.slot(r, c), s.index(r, c), "({r}, {c})");
            }
        }
        assert!(s.slot(0, 3).is_none() && s.slot(4, 5).is_some() && s.slot(1, 4).is_some());
        // 3·4/2 + 1 + 2·3/2 diagonal entries + 3·2 + 1·2 coupling entries
        assert_eq!(s.nnz(), 6 + 1 + 3 + 6 + 2);
    }

    #[test]
    fn reports_the_column_that_is_not_positive_definite() {
        let mut s = SparseSystem::new(3, vec![(0, 1)]).unwrap();
        for (r, c, v) in [(0, 0, 1.0), (1, 1, 1.0), (0, 1, 0.0)] {
            let k = s.index(r, c).unwrap();
            s.values[k] = v;
        }
        // column 2 left at zero
        match s.factorize(0.0, 0.0) {
            Err(FactorError::NotPositiveDefinite { column }) => assert_eq!(column, 2),
            other => panic!("expected failure, got {other:?}"),
        }
        // damping with a floor makes it definite
        assert!(s.factorize(1e-3, 1.0).is_ok());
    }
}
