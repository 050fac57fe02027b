//! The sparse symmetric positive-definite system `H δ = −g`, factorised with faer's sparse
//! Cholesky. The sparsity pattern is fixed when the system is built: the fill-reducing
//! ordering (AMD on the block graph) and the symbolic factorisation are computed once and
//! reused by every numeric factorisation. Values are stored already permuted, as the lower
//! triangle in compressed columns — the layout faer's supernodal factorisation works in — so
//! no factorisation copies or permutes `H`.
//!
//! Callers address entries and vectors in their own (unpermuted) numbering.

use super::supernodal::{Failure, RELATIVE_PIVOT};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltError;
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw,
    SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Accum, Conj, MatMut, Par, Side};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The process-wide thread count of the numeric factorisations (0: not chosen yet).
static THREADS: AtomicUsize = AtomicUsize::new(0);

/// Sets the number of threads the numeric factorisations may use, for every system built after
/// the call (0: automatic — `LOOPSIEVE_THREADS` if set, else the cores available). Results do not
/// depend on it: faer splits the dense kernels of each supernode over the threads without
/// changing any sum's order, so every factor is bit-for-bit the one-thread factor (tested).
pub fn set_threads(n: usize) {
    THREADS.store(if n == 0 { automatic_threads() } else { n }, Ordering::Relaxed);
}

thread_local! {
    /// This thread's own thread count ([`with_threads`]; 0: the process-wide one).
    static LOCAL_THREADS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Runs `f` with [`threads`] = `n` (≥ 1) for the systems this thread builds meanwhile: several
/// solves running side by side share the cores instead of each taking all of them (`cps+`'s
/// second opinions). Results do not depend on it.
pub fn with_threads<R>(n: usize, f: impl FnOnce() -> R) -> R {
    /// Restores the previous count also when `f` unwinds.
    struct Restore(usize);
    impl Drop for Restore {
        fn drop(&mut self) {
            LOCAL_THREADS.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(LOCAL_THREADS.with(|c| c.replace(n.max(1))));
    f()
}

/// The number of threads the numeric factorisations may use ([`set_threads`], or this thread's
/// own count inside [`with_threads`]).
pub fn threads() -> usize {
    let local = LOCAL_THREADS.with(|c| c.get());
    if local > 0 {
        return local;
    }
    match THREADS.load(Ordering::Relaxed) {
        0 => {
            let n = automatic_threads();
            THREADS.store(n, Ordering::Relaxed);
            n
        }
        n => n,
    }
}

/// `LOOPSIEVE_THREADS` when it is a whole number ≥ 1, else the cores available.
fn automatic_threads() -> usize {
    std::env::var("LOOPSIEVE_THREADS")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| n >= 1)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Estimated operations of one numeric factorisation ([`SparseSystem::flops`]) at or above which
/// it runs on [`threads`] threads. Below, faer's fork/join per supernode costs about what the
/// threads gain. Measured on 2 cores, medians of 15 alternating factorisations of one matrix,
/// 1 → 2 threads (2026-12-17, `examples/factorization.rs FILE 15 2`): 1.0e9
/// (manhattan, 30 % mixed outliers) 75 → 63 ms, 1.5e9 (30 % random) 104 → 108 ms, 8.0e9
/// (sphere2500, 20 % random) 337 → 265 ms, 9.1e9 (garage, 20 % random) 556 → 377 ms; earlier,
/// 1.3e11 (city10000 with 50 % mixed outliers, CPS stage B's first, full-fill steps) 3.3 → 2.4 s.
pub const PARALLEL_FLOPS: f64 = 3e9;

/// Estimated operations of one numeric factorisation at or above which faer's numeric
/// factorisation runs instead of ours: on the heavy fill of graphs with outliers
/// (1e9–1e10 operations: manhattan with 30 % mixed, garage and sphere2500 with 20 % random) ours
/// was 0.97–1.12× faer's time, below it 0.57–0.97× (`benchmarks/factorization.py`). Also below
/// [`PARALLEL_FLOPS`], so that the threads always run faer's.
pub const OURS_BELOW_FLOPS: f64 = 1e9;

/// Estimated operations of one numeric factorisation from which ours runs on a split of the
/// elimination tree ([`super::supernodal::Split`]) when [`threads`] > 1: below, a thread's start
/// costs more than half the factorisation gains.
pub const SPLIT_FLOPS: f64 = 1e7;

/// A split is used only when it predicts at most this fraction of the sequential time (the busiest
/// part plus the ancestors that follow it).
pub const SPLIT_GAIN: f64 = 0.8;

/// Which numeric factorisation a [`SparseSystem`] runs (by default chosen from its structure:
/// [`Numeric::Ours`] below [`OURS_BELOW_FLOPS`], [`Numeric::Faer`] from there on). Set it with
/// [`SparseSystem::set_numeric`] to compare the two on one matrix
/// (`cargo run --release --example factorization`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Numeric {
    /// Ours, sequential ([`super::supernodal`]).
    Ours,
    /// faer's, on [`SparseSystem::factor_threads`] threads.
    Faer,
}

/// How the entries of one block pair are stored (see [`SparseSystem::block_slots`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockSlots {
    Diagonal {
        start: u32,
    },
    OffDiagonal {
        col_start: u32,
        col_end: u32,
        offset: u32,
        transposed: bool,
    },
}

impl BlockSlots {
    /// Value index of entry `(i, j)` of the block pair (for a diagonal block, either
    /// triangle); `col_ptr` is the system's (see [`SparseSystem::values_mut`]).
    #[inline]
    pub fn index(&self, col_ptr: &[u32], i: usize, j: usize) -> usize {
        match *self {
            BlockSlots::Diagonal { start } => {
                let (r, c) = if i >= j { (i, j) } else { (j, i) };
                col_ptr[start as usize + c] as usize + (r - c)
            }
            BlockSlots::OffDiagonal {
                col_start,
                col_end,
                offset,
                transposed,
            } => {
                // stored entry: column col_start + jj of the lower block, row ii of the upper one
                let (ii, jj) = if transposed { (j, i) } else { (i, j) };
                let c = col_start as usize + jj;
                col_ptr[c] as usize + (col_end as usize - c) + offset as usize + ii
            }
        }
    }
}

/// Why a factorisation failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FactorError {
    /// The matrix is not numerically positive definite; the variable (column of the
    /// caller's ordering) where elimination broke down.
    NotPositiveDefinite { column: usize },
    /// faer could not allocate its workspace.
    OutOfMemory,
}

pub struct SparseSystem {
    n: usize,
    /// The caller's columns, `0..caller` of the `n` (all of them, unless [`SparseSystem::restrict`]
    /// left the rest as placeholders: decoupled, diagonal 1, right-hand side 0).
    caller: usize,
    /// Lower triangle of the permuted matrix, compressed columns.
    col_ptr: Vec<u32>,
    row_idx: Vec<u32>,
    /// Values of the stored entries (address them with [`SparseSystem::slot`]).
    pub values: Vec<f64>,
    /// Index into `values` of each diagonal entry, by caller column.
    diag: Vec<usize>,
    /// The undamped diagonal while a damped matrix is factorised.
    saved_diag: Vec<f64>,
    /// Per caller column, diagonal entries of the whole matrix that are not in `values` (empty:
    /// none): those of edges taken out of the factorised matrix entirely, which Marquardt's
    /// scaling `D` still counts ([`SparseSystem::lifted_diagonal_mut`]).
    lifted_diag: Vec<f64>,
    /// Caller column → permuted column, and back.
    to_perm: Vec<usize>,
    from_perm: Vec<usize>,
    /// Permuted block structure: starts, block of each permuted column, and per block column
    /// its off-diagonal row blocks `(row block, offset of its first row after the diagonal
    /// block's rows)`, ascending.
    block_starts: Vec<usize>,
    block_of: Vec<u32>,
    rows_ptr: Vec<u32>,
    col_rows: Vec<(u32, u32)>,
    /// Permuted right-hand sides (one column, or as many as the last multi-column solve).
    rhs: Vec<f64>,
    symbolic: SymbolicCholesky<u32>,
    l_values: Vec<f64>,
    /// Scratch of the factorisation and of one-column solves.
    buffer: MemBuffer,
    /// Scratch of the last multi-column solve, and its column count.
    many_buffer: Option<(usize, MemBuffer)>,
    /// Threads of the numeric factorisation, chosen when the system is built from
    /// [`threads`] and [`SparseSystem::flops`] (1: sequential).
    threads: usize,
    /// Estimated floating-point operations of one numeric factorisation.
    flops: f64,
    /// Per permuted column its supernode, and per supernode its parent in the elimination tree
    /// (`u32::MAX` for a root): the paths a sparse right-hand side's forward solve follows.
    supernode_of: Vec<u32>,
    /// Scratch of our numeric factorisation ([`super::supernodal`]), and of its parts on the
    /// other threads when it runs on a split of the elimination tree (`split`).
    numeric_work: super::supernodal::Workspace,
    split: Option<super::supernodal::Split>,
    split_work: Vec<super::supernodal::Workspace>,
    /// Whether the numeric factorisation is faer's (large systems, where its threads pay) rather
    /// than ours.
    faer_numeric: bool,
    parent: Vec<u32>,
    /// Scratch of [`SparseSystem::forward_sparse`]: `n × k` (zero outside a solve) and a mark per
    /// supernode.
    sparse_work: Vec<f64>,
    /// Scratch of the single right-hand-side solve (a supernode's rows below its diagonal block).
    solve_work: Vec<f64>,
    marked: Vec<bool>,
    /// The block pattern the structure was analysed for ([`SparseSystem::holds`]).
    pattern: BlockPattern,
}

/// A block sparsity pattern in canonical form: the blocks' first columns (`starts`, ascending,
/// first 0, last the dimension) and the coupled block pairs `(row, column)`, row < column, sorted
/// by (column, row), without duplicates. Its analysis ([`SparseSystem::from_pattern`]) is a
/// function of it alone, so two equal patterns have the same structure bit for bit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BlockPattern {
    pub starts: Vec<usize>,
    pub pairs: Vec<(u32, u32)>,
}

impl BlockPattern {
    /// The canonical form of `block_pairs` (either order, duplicates and diagonal pairs
    /// allowed) over the blocks `starts`: two stable counting sorts, linear in the pairs.
    pub fn new(starts: &[usize], block_pairs: Vec<(usize, usize)>) -> BlockPattern {
        let nb = starts.len() - 1;
        let pairs: Vec<(usize, usize)> = block_pairs
            .into_iter()
            .filter(|(a, b)| a != b)
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        let mut pairs = sort_pairs(nb, &pairs);
        pairs.dedup();
        BlockPattern {
            starts: starts.to_vec(),
            pairs: pairs.into_iter().map(|(a, b)| (a as u32, b as u32)).collect(),
        }
    }

    /// Whether every pair of this pattern is one of `other`'s (both sorted by (column, row)).
    pub fn within(&self, other: &BlockPattern) -> bool {
        let key = |p: &(u32, u32)| (p.1, p.0);
        let mut theirs = other.pairs.iter().map(key).peekable();
        self.pairs.iter().map(key).all(|mine| {
            while theirs.next_if(|t| *t < mine).is_some() {}
            theirs.next_if_eq(&mine).is_some()
        })
    }
}

/// `Y = L⁻¹ P V` of a right-hand side `V` (`n × k`) with few non-zero rows, on its support
/// only ([`SparseSystem::forward_sparse`]): `L Lᵀ = P H Pᵀ` the factorisation, so
/// `Vᵀ H⁻¹ V = Yᵀ Y` with no backward solve.
#[derive(Clone, Debug, Default)]
pub struct HalfSolve {
    /// Permuted columns where `Y` may be non-zero, ascending (the elimination-tree paths from
    /// `V`'s rows to the roots).
    pub cols: Vec<u32>,
    /// `Y` on those rows, row by row: entry `(cols[i], c)` at `vals[i * k + c]`.
    pub vals: Vec<f64>,
    pub k: usize,
    /// The supernodes of the support, ascending, and where each one's rows start in `cols`
    /// (one more entry: the end): two half solves share whole supernodes.
    nodes: Vec<u32>,
    starts: Vec<u32>,
}

/// `out += aᵀ b` over rows of `KA` and `KB` values, each entry summed in row order (as one row
/// at a time would).
fn accumulate<const KA: usize, const KB: usize>(a: &[f64], b: &[f64], out: &mut [f64]) {
    let mut acc = [[0.0; KB]; KA];
    for (p, row) in acc.iter_mut().enumerate() {
        row.copy_from_slice(&out[p * KB..(p + 1) * KB]);
    }
    for (ra, rb) in a.chunks_exact(KA).zip(b.chunks_exact(KB)) {
        for (p, row) in acc.iter_mut().enumerate() {
            let x = ra[p];
            for (o, &y) in row.iter_mut().zip(rb) {
                *o += x * y;
            }
        }
    }
    for (p, row) in acc.iter().enumerate() {
        out[p * KB..(p + 1) * KB].copy_from_slice(row);
    }
}

/// [`accumulate`] for any row lengths.
fn accumulate_any(a: &[f64], b: &[f64], ka: usize, kb: usize, out: &mut [f64]) {
    for (ra, rb) in a.chunks_exact(ka).zip(b.chunks_exact(kb)) {
        for (p, &x) in ra.iter().enumerate() {
            for (q, &y) in rb.iter().enumerate() {
                out[p * kb + q] += x * y;
            }
        }
    }
}

impl HalfSolve {
    /// Zero on every row (`k` columns): the half solve of a system without variables.
    pub fn empty(k: usize) -> HalfSolve {
        HalfSolve {
            k,
            ..HalfSolve::default()
        }
    }

    /// `selfᵀ other` (`self.k × other.k`, row-major) over the rows both may be non-zero on (the
    /// supernodes both paths pass through).
    pub fn cross(&self, other: &HalfSolve, out: &mut [f64]) {
        let (ka, kb) = (self.k, other.k);
        debug_assert_eq!(out.len(), ka * kb);
        out.iter_mut().for_each(|o| *o = 0.0);
        let (mut i, mut j) = (0, 0);
        while i < self.nodes.len() && j < other.nodes.len() {
            match self.nodes[i].cmp(&other.nodes[j]) {
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
                std::cmp::Ordering::Equal => {
                    let (a0, a1) = (self.starts[i] as usize, self.starts[i + 1] as usize);
                    let b0 = other.starts[j] as usize;
                    let rows = a1 - a0;
                    let a = &self.vals[a0 * ka..a1 * ka];
                    let b = &other.vals[b0 * kb..(b0 + rows) * kb];
                    match (ka, kb) {
                        (3, 3) => accumulate::<3, 3>(a, b, out),
                        (6, 6) => accumulate::<6, 6>(a, b, out),
                        _ => accumulate_any(a, b, ka, kb, out),
                    }
                    i += 1;
                    j += 1;
                }
            }
        }
    }

    /// `z += Y f` on `Y`'s support (`z` permuted, dense, length `n`; `f` of length `k`).
    pub fn add_to(&self, f: &[f64], z: &mut [f64]) {
        let k = self.k;
        for (i, &c) in self.cols.iter().enumerate() {
            let row = &self.vals[i * k..(i + 1) * k];
            z[c as usize] += row.iter().zip(f).map(|(a, b)| a * b).sum::<f64>();
        }
    }
}

/// FNV-1a over 64-bit words: a structure's fingerprint ([`SparseSystem::hash_structure`]).
pub(crate) struct Fnv(pub u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    pub fn add(&mut self, v: u64) {
        for b in v.to_le_bytes() {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }
}

impl SparseSystem {
    /// Feeds the ordering, the stored pattern, the block structure, the factor's size and its
    /// supernodal tree to `h`.
    pub(crate) fn hash_structure(&self, h: &mut Fnv) {
        let words = self.to_perm.iter().map(|&v| v as u64);
        let words = words.chain(self.col_ptr.iter().chain(&self.row_idx).map(|&v| v as u64));
        let words = words.chain(self.block_starts.iter().map(|&v| v as u64));
        let words = words.chain((0..self.block_starts.len() - 1).flat_map(|bc| {
            let r = self.rows_of(bc);
            std::iter::once(u64::MAX).chain(r.iter().flat_map(|&(b, o)| [b as u64, o as u64]))
        }));
        let words = words.chain(self.supernode_of.iter().chain(&self.parent).map(|&v| v as u64));
        for w in words.chain([
            self.l_values.len() as u64,
            self.flops.to_bits(),
            self.threads as u64,
        ]) {
            h.add(w);
        }
    }

    /// Builds the pattern from scalar entries `(row, col)` (either triangle, duplicates
    /// allowed; the diagonal is always included).
    pub fn new(n: usize, entries: Vec<(usize, usize)>) -> Result<SparseSystem, FactorError> {
        let blocks: Vec<usize> = (0..=n).collect();
        Self::from_blocks(&blocks, entries)
    }

    /// Builds the pattern from dense blocks: `block_starts` (ascending, first 0, last `n`)
    /// delimits groups of columns (a pose's tangent components, a switch), and
    /// `block_pairs` lists the coupled blocks (either order); every block's diagonal is
    /// included. The fill-reducing ordering is on the block graph ([`super::ordering`]: AMD, or a
    /// nested dissection where that is cheaper) — much cheaper than a scalar ordering, and it
    /// keeps each pose's columns together, which the supernodal factorisation turns into dense
    /// kernels.
    pub fn from_blocks(
        block_starts: &[usize],
        block_pairs: Vec<(usize, usize)>,
    ) -> Result<SparseSystem, FactorError> {
        let pattern = BlockPattern::new(block_starts, block_pairs);
        Self::from_pattern(pattern)
    }

    /// [`SparseSystem::from_blocks`] of a pattern already in its canonical form.
    pub fn from_pattern(blocks: BlockPattern) -> Result<SparseSystem, FactorError> {
        let block_starts = &blocks.starts[..];
        let nb = block_starts.len() - 1;
        let n = block_starts[nb];
        let size = |b: usize| block_starts[b + 1] - block_starts[b];
        let pairs: Vec<(usize, usize)> = (blocks.pairs.iter())
            .map(|&(a, b)| (a as usize, b as usize))
            .collect();
        // the fill-reducing block order, then the permuted block numbering
        let sizes: Vec<usize> = (0..nb).map(size).collect();
        let bperm = super::ordering::fill_reducing(nb, &sizes, &pairs)?;
        let mut binv = vec![0usize; nb];
        for (k, &b) in bperm.iter().enumerate() {
            binv[b] = k;
        }
        let mut pstarts = Vec::with_capacity(nb + 1);
        pstarts.push(0usize);
        for &b in &bperm {
            pstarts.push(pstarts.last().unwrap() + size(b));
        }
        let mut to_perm = vec![0usize; n];
        let mut from_perm = vec![0usize; n];
        for b in 0..nb {
            for (j, c) in (block_starts[b]..block_starts[b + 1]).enumerate() {
                to_perm[c] = pstarts[binv[b]] + j;
                from_perm[pstarts[binv[b]] + j] = c;
            }
        }
        let psize = |pb: usize| pstarts[pb + 1] - pstarts[pb];
        // lower pattern in permuted blocks (row block > column block), by (column, row): per
        // block column its row blocks and where each one's rows start below the diagonal block
        let lower: Vec<(usize, usize)> = pairs
            .iter()
            .map(|&(a, b)| {
                let (pa, pb) = (binv[a], binv[b]);
                (pa.max(pb), pa.min(pb))
            })
            .collect();
        let lower = sort_pairs(nb, &lower);
        let mut rows_ptr = vec![0u32; nb + 1];
        for &(_, bc) in &lower {
            rows_ptr[bc + 1] += 1;
        }
        for b in 0..nb {
            rows_ptr[b + 1] += rows_ptr[b];
        }
        let mut col_rows: Vec<(u32, u32)> = Vec::with_capacity(lower.len());
        // scalar entries below each block column's diagonal block
        let mut below = vec![0usize; nb];
        for &(br, bc) in &lower {
            col_rows.push((br as u32, below[bc] as u32));
            below[bc] += psize(br);
        }
        let mut block_of = vec![0u32; n];
        for pb in 0..nb {
            block_of[pstarts[pb]..pstarts[pb + 1]].fill(pb as u32);
        }
        let nnz: usize = (0..nb)
            .map(|b| {
                let s = psize(b);
                s * (s + 1) / 2 + s * below[b]
            })
            .sum();
        if nnz >= u32::MAX as usize {
            return Err(FactorError::OutOfMemory);
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        col_ptr.push(0u32);
        let mut row_idx: Vec<u32> = Vec::with_capacity(nnz);
        for bc in 0..nb {
            let rows = &col_rows[rows_ptr[bc] as usize..rows_ptr[bc + 1] as usize];
            for c in pstarts[bc]..pstarts[bc + 1] {
                // the diagonal block's rows from c down, then the coupled blocks below
                row_idx.extend(c as u32..pstarts[bc + 1] as u32);
                for &(br, _) in rows {
                    row_idx.extend(pstarts[br as usize] as u32..pstarts[br as usize + 1] as u32);
                }
                col_ptr.push(row_idx.len() as u32);
            }
        }
        let diag = (0..n).map(|c| col_ptr[to_perm[c]] as usize).collect();
        // faer's symbolic analysis with the identity ordering reads the upper triangle
        let (up_ptr, up_idx) = transpose_pattern(n, &col_ptr, &row_idx);
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, &up_ptr, None, &up_idx);
        // Measured on the bundled graphs: faer's automatic choice picks the simplicial
        // factorisation for most 2D and some 3D graphs, which is 1.4–4× slower here than the
        // supernodal one (dense kernels on the pose blocks). faer's default supernode
        // relaxation was the fastest of those tried, and its parallel factorisation (rayon,
        // 2 threads) was 1.3–2.6× slower than the sequential one on these sizes.
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Upper,
            SymmetricOrdering::Identity,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: faer::sparse::linalg::SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|_| FactorError::OutOfMemory)?;
        let flops = factor_flops(&symbolic);
        let threads = if flops >= PARALLEL_FLOPS { threads() } else { 1 };
        let buffer = factor_buffer(&symbolic, threads)?;
        let (supernode_of, parent) = elimination_paths(&symbolic, n);
        let n_supernodes = parent.len();
        let cores = self::threads();
        let split = if (SPLIT_FLOPS..OURS_BELOW_FLOPS).contains(&flops) && cores > 1 {
            split_for(&symbolic, &parent, cores).filter(|s| s.predicted <= SPLIT_GAIN)
        } else {
            None
        };
        Ok(SparseSystem {
            n,
            caller: n,
            l_values: vec![0.0; symbolic.len_val()],
            symbolic,
            col_ptr,
            row_idx,
            values: vec![0.0; nnz],
            saved_diag: vec![0.0; n],
            lifted_diag: Vec::new(),
            diag,
            to_perm,
            from_perm,
            block_starts: pstarts,
            block_of,
            rows_ptr,
            col_rows,
            rhs: vec![0.0; n],
            buffer,
            many_buffer: None,
            threads,
            flops,
            supernode_of,
            parent,
            sparse_work: Vec::new(),
            solve_work: Vec::new(),
            marked: vec![false; n_supernodes],
            numeric_work: Default::default(),
            split,
            split_work: Vec::new(),
            faer_numeric: flops >= OURS_BELOW_FLOPS,
            pattern: blocks,
        })
    }

    /// Whether this structure was analysed for a pattern holding `pattern` (the same blocks,
    /// every coupled pair of `pattern` among its own): the factorisation of a matrix with the
    /// pattern `pattern` then needs no new analysis — its other entries stay 0.
    pub fn holds(&self, pattern: &BlockPattern) -> bool {
        self.pattern.starts == pattern.starts && pattern.within(&self.pattern)
    }

    /// The canonical block pattern this structure was analysed for.
    pub fn pattern(&self) -> &BlockPattern {
        &self.pattern
    }

    /// Estimated floating-point operations of one numeric factorisation (from the factor's
    /// column counts: Σ_j c_j², c_j the entries of column j of L).
    pub fn flops(&self) -> f64 {
        self.flops
    }

    /// Threads the numeric factorisations of this system use (1: sequential).
    pub fn factor_threads(&self) -> usize {
        match (&self.split, self.faer_numeric) {
            (Some(split), false) => split.parts(),
            _ => self.threads,
        }
    }

    /// Makes the numeric factorisations of this system use `threads` threads (≥ 1) whatever its
    /// size (the tests of bit-for-bit equality, benchmarks).
    pub fn set_factor_threads(&mut self, threads: usize) -> Result<(), FactorError> {
        let threads = threads.max(1);
        self.buffer = factor_buffer(&self.symbolic, threads)?;
        self.threads = threads;
        self.split = (threads > 1)
            .then(|| split_for(&self.symbolic, &self.parent, threads))
            .flatten();
        Ok(())
    }

    /// Number of the caller's columns (see [`SparseSystem::restrict`]).
    pub fn dim(&self) -> usize {
        self.caller
    }

    /// Keeps this structure for a problem with the first `caller` of its columns (`≤` the
    /// system's): the others stay in the pattern as placeholders — every entry of their rows
    /// and columns left at the zero [`SparseSystem::clear`] writes, their diagonal 1 in each
    /// factorisation, their right-hand side 0 in each solve — so that the factorisation and the
    /// solves are those of the caller's matrix (its fill a subset of the pattern's). The
    /// structure of a bigger problem then serves a smaller one without a new analysis (CPS's
    /// final least squares on stage B's: `pipeline::cps`).
    pub fn restrict(&mut self, caller: usize) {
        debug_assert!(caller <= self.n);
        self.caller = caller.min(self.n);
    }

    /// Columns of the structure beyond the caller's (placeholders, [`SparseSystem::restrict`]).
    pub fn placeholders(&self) -> usize {
        self.n - self.caller
    }

    /// Whether caller columns `col..col + size` are one block of the structure, in order.
    pub fn is_block(&self, col: usize, size: usize) -> bool {
        let Some(&first) = self.to_perm.get(col) else {
            return false;
        };
        let b = self.block_of[first] as usize;
        self.block_starts[b] == first
            && self.block_starts[b + 1] - first == size
            && (0..size).all(|j| self.to_perm.get(col + j) == Some(&(first + j)))
    }

    /// Number of stored entries of `H` (lower triangle plus the upper part of diagonal blocks).
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Number of stored entries of the Cholesky factor.
    pub fn factor_nnz(&self) -> usize {
        self.l_values.len()
    }

    /// Index into [`SparseSystem::values`] of entry `(row, col)` (caller numbering, either
    /// triangle; an entry and its transpose share one slot), `None` when the blocks of `row`
    /// and `col` are not coupled.
    #[inline]
    pub fn slot(&self, row: usize, col: usize) -> Option<usize> {
        let (a, b) = (self.to_perm[row], self.to_perm[col]);
        let (r, c) = if a >= b { (a, b) } else { (b, a) };
        let (br, bc) = (self.block_of[r] as usize, self.block_of[c] as usize);
        let base = self.col_ptr[c] as usize;
        if br == bc {
            return Some(base + (r - c));
        }
        let rows = self.rows_of(bc);
        let k = rows.binary_search_by_key(&(br as u32), |&(b, _)| b).ok()?;
        Some(base + (self.block_starts[bc + 1] - c) + rows[k].1 as usize + (r - self.block_starts[br]))
    }

    /// The off-diagonal row blocks of permuted block column `bc` and the offsets of their first
    /// rows after the diagonal block's, ascending.
    fn rows_of(&self, bc: usize) -> &[(u32, u32)] {
        &self.col_rows[self.rows_ptr[bc] as usize..self.rows_ptr[bc + 1] as usize]
    }

    /// Slot addressing of the block pair whose first caller columns are `row` and `col`
    /// (both first columns of their blocks); `None` when the blocks are not coupled.
    pub fn block_slots(&self, row: usize, col: usize) -> Option<BlockSlots> {
        let (pr, pc) = (self.to_perm[row], self.to_perm[col]);
        let (br, bc) = (self.block_of[pr] as usize, self.block_of[pc] as usize);
        if br == bc {
            return Some(BlockSlots::Diagonal { start: pr as u32 });
        }
        let (lo_b, hi_b, transposed) = if br > bc { (bc, br, false) } else { (br, bc, true) };
        let rows = self.rows_of(lo_b);
        let k = rows.binary_search_by_key(&(hi_b as u32), |&(b, _)| b).ok()?;
        Some(BlockSlots::OffDiagonal {
            col_start: self.block_starts[lo_b] as u32,
            col_end: self.block_starts[lo_b + 1] as u32,
            offset: rows[k].1,
            transposed,
        })
    }

    /// Value index of entry `(i, j)` of a block pair found by [`SparseSystem::block_slots`].
    #[inline]
    pub fn block_slot(&self, b: &BlockSlots, i: usize, j: usize) -> usize {
        b.index(&self.col_ptr, i, j)
    }

    /// The column pointers (for [`BlockSlots::index`]) and the values, borrowed together.
    pub fn values_mut(&mut self) -> (&[u32], &mut [f64]) {
        (&self.col_ptr, &mut self.values)
    }

    /// [`SparseSystem::values_mut`] and [`SparseSystem::lifted_diagonal_mut`] together.
    pub fn values_and_lifted_mut(&mut self) -> (&[u32], &mut [f64], &mut [f64]) {
        self.lifted_diagonal_mut();
        (&self.col_ptr, &mut self.values, &mut self.lifted_diag)
    }

    /// Zeroes every off-diagonal entry in the rows and columns of the caller columns `cols`, so
    /// that those variables decouple (their step is then `−g_k / H_kk`; callers zero `g_k` to hold
    /// a variable fixed, e.g. a switch at its bound).
    pub fn isolate(&mut self, cols: &[usize]) {
        if cols.is_empty() {
            return;
        }
        let mut hit = vec![false; self.n];
        for &c in cols {
            hit[self.to_perm[c]] = true;
        }
        for c in 0..self.n {
            let (lo, hi) = (self.col_ptr[c] as usize, self.col_ptr[c + 1] as usize);
            for idx in lo..hi {
                let r = self.row_idx[idx] as usize;
                if r != c && (hit[r] || hit[c]) {
                    self.values[idx] = 0.0;
                }
            }
        }
    }

    pub fn clear(&mut self) {
        self.values.iter_mut().for_each(|v| *v = 0.0);
        self.lifted_diag.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Diagonal entry of caller column `k` of the whole matrix (the lifted entries included,
    /// [`SparseSystem::lifted_diagonal_mut`]).
    pub fn diagonal(&self, k: usize) -> f64 {
        self.values[self.diag[k]] + self.lifted_diag.get(k).copied().unwrap_or(0.0)
    }

    /// Per caller column, the diagonal entries of the whole matrix `H` that the caller keeps out
    /// of the stored values (sized `dim` on first use, zeros): the factorised matrix is then
    /// `H` without them, and only Marquardt's scaling `D = diag(max(H_kk, floor))` of
    /// [`SparseSystem::factorize`] and [`SparseSystem::multiply`] counts them, so that the
    /// damped matrix is the whole one's minus what was left out. [`SparseSystem::clear`] zeroes
    /// them.
    pub fn lifted_diagonal_mut(&mut self) -> &mut [f64] {
        if self.lifted_diag.is_empty() {
            self.lifted_diag = vec![0.0; self.n];
        }
        &mut self.lifted_diag
    }

    /// Factorises `H + λ·D` with `D = diag(max(H_kk, floor))` (Marquardt's scaling; λ = 0
    /// is plain Gauss–Newton). Call [`SparseSystem::solve_in_place`] next.
    pub fn factorize(&mut self, lambda: f64, floor: f64) -> Result<(), FactorError> {
        for c in self.caller..self.n {
            self.values[self.diag[c]] = 1.0;
        }
        // damping goes onto the diagonal in place and comes off again afterwards (restored
        // from a saved copy, so the undamped values come back bit for bit)
        if lambda > 0.0 {
            for k in 0..self.n {
                let (d, whole) = (self.diag[k], self.diagonal(k));
                self.saved_diag[k] = self.values[d];
                self.values[d] += lambda * whole.max(floor);
            }
        }
        let out = self.factorize_numeric();
        if lambda > 0.0 {
            for (k, &d) in self.diag.iter().enumerate() {
                self.values[d] = self.saved_diag[k];
            }
        }
        out
    }

    /// The numeric factorisation this system runs.
    pub fn numeric(&self) -> Numeric {
        if self.faer_numeric {
            Numeric::Faer
        } else {
            Numeric::Ours
        }
    }

    /// Chooses the numeric factorisation (for comparisons; the default is chosen from the
    /// structure, see [`Numeric`]). Both give the same factor to rounding.
    pub fn set_numeric(&mut self, numeric: Numeric) {
        self.faer_numeric = numeric == Numeric::Faer;
    }

    /// The numeric factorisation of `values` as they are: ours ([`super::supernodal`]) below
    /// [`OURS_BELOW_FLOPS`], faer's (on 1 or N threads, bit for bit the same) from there on — a
    /// choice made from the structure alone, so the thread count never changes a result.
    fn factorize_numeric(&mut self) -> Result<(), FactorError> {
        if let (SymbolicCholeskyRaw::Supernodal(sym), false) = (self.symbolic.raw(), self.faer_numeric) {
            let done = super::supernodal::factorize(
                sym,
                &self.supernode_of,
                &self.col_ptr,
                &self.row_idx,
                &self.values,
                &mut self.l_values,
                &mut self.numeric_work,
                self.split.as_ref().map(|s| (s, &mut self.split_work)),
            );
            return match done {
                Ok(()) => Ok(()),
                Err(Failure::Pivot(index)) => Err(FactorError::NotPositiveDefinite {
                    column: self.from_perm[index.min(self.n.saturating_sub(1))],
                }),
                Err(Failure::OutOfMemory) => Err(FactorError::OutOfMemory),
            };
        }
        let a = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx),
            &self.values,
        );
        let stack = MemStack::new(&mut self.buffer);
        let res = self.symbolic.factorize_numeric_llt(
            &mut self.l_values,
            a,
            Side::Lower,
            Default::default(),
            par(self.threads),
            stack,
            Default::default(),
        );
        match res {
            Ok(_) => self.check_pivots(),
            Err(LltError::NonPositivePivot { index }) => {
                // faer's simplicial factorisation reports the pivot 1-based, the supernodal
                // one 0-based (in the permuted order, which is ours: the ordering is Identity).
                let index = match self.symbolic.raw() {
                    SymbolicCholeskyRaw::Simplicial(_) => index.saturating_sub(1),
                    SymbolicCholeskyRaw::Supernodal(_) => index,
                }
                .min(self.n.saturating_sub(1));
                Err(FactorError::NotPositiveDefinite {
                    column: self.from_perm[index],
                })
            }
        }
    }

    /// Rejects a factorisation whose pivots collapsed to rounding noise (faer's factorisation;
    /// ours tests each pivot as it goes): a pivot `L_jj²` at or below [`RELATIVE_PIVOT`]` · |A_jj|`
    /// means column `j` is (numerically) a combination of the others, which dense kernels may not
    /// flag as a non-positive pivot.
    fn check_pivots(&self) -> Result<(), FactorError> {
        let SymbolicCholeskyRaw::Supernodal(sym) = self.symbolic.raw() else {
            return Ok(());
        };
        let llt = faer::sparse::linalg::cholesky::supernodal::SupernodalLltRef::new(sym, &self.l_values);
        for s in 0..sym.n_supernodes() {
            let node = llt.supernode(s);
            let start = node.start();
            let val = node.val();
            for j in 0..val.ncols() {
                let col = self.from_perm[start + j];
                let pivot = val[(j, j)] * val[(j, j)];
                let a = self.values[self.diag[col]];
                if pivot.is_nan() || pivot <= RELATIVE_PIVOT * a.abs() {
                    return Err(FactorError::NotPositiveDefinite { column: col });
                }
            }
        }
        Ok(())
    }

    /// `y = (H + λ·D) x` (caller numbering) with `D = diag(max(H_kk, floor))`, the matrix
    /// [`SparseSystem::factorize`] factorises.
    pub fn multiply(&self, x: &[f64], y: &mut [f64], lambda: f64, floor: f64) {
        let mut xp = vec![0.0; self.n];
        for (c, &v) in x.iter().enumerate() {
            xp[self.to_perm[c]] = v;
        }
        let mut yp = vec![0.0; self.n];
        for c in 0..self.n {
            let (lo, hi) = (self.col_ptr[c] as usize, self.col_ptr[c + 1] as usize);
            let xc = xp[c];
            let mut acc = 0.0;
            for idx in lo..hi {
                let r = self.row_idx[idx] as usize;
                let v = self.values[idx];
                yp[r] += v * xc;
                if r != c {
                    acc += v * xp[r];
                }
            }
            yp[c] += acc;
        }
        for (k, v) in y.iter_mut().enumerate() {
            let mut w = yp[self.to_perm[k]];
            if lambda > 0.0 {
                w += lambda * self.diagonal(k).max(floor) * x[k];
            }
            *v = w;
        }
    }

    /// The supernodes on the elimination-tree paths from caller columns `cols` to the roots,
    /// ascending (a child before its parent).
    fn paths(&mut self, cols: impl Iterator<Item = usize>) -> Vec<u32> {
        let mut path: Vec<u32> = Vec::new();
        for c in cols {
            let mut s = self.supernode_of[self.to_perm[c]];
            while s != u32::MAX && !self.marked[s as usize] {
                self.marked[s as usize] = true;
                path.push(s);
                s = self.parent[s as usize];
            }
        }
        path.sort_unstable();
        for &s in &path {
            self.marked[s as usize] = false;
        }
        path
    }

    /// `Y = L⁻¹ P V` on its support, for `V` (`n × k`, caller numbering) given by its non-zero
    /// rows `(column, k values)`: the supernodes on the elimination-tree paths from those rows to
    /// the roots are visited, nothing else (a marginal covariance `Vᵀ H⁻¹ V = Yᵀ Y` at the cost
    /// of those paths instead of two passes over the whole factor). Uses the last factorisation.
    /// `None` when the factorisation is not supernodal (it always is: the analysis forces it).
    pub fn forward_sparse(&mut self, rows: &[(usize, &[f64])], k: usize) -> Option<HalfSolve> {
        let n = self.n;
        if !matches!(self.symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_)) {
            return None;
        }
        let path = self.paths(rows.iter().map(|&(c, _)| c));
        let SymbolicCholeskyRaw::Supernodal(sym) = self.symbolic.raw() else {
            return None;
        };
        if self.sparse_work.len() < n * k {
            self.sparse_work.resize(n * k, 0.0);
        }
        let work = &mut self.sparse_work[..n * k];
        for &(c, v) in rows {
            let p = self.to_perm[c];
            for (j, &x) in v.iter().enumerate().take(k) {
                work[j * n + p] += x;
            }
        }
        let llt = faer::sparse::linalg::cholesky::supernodal::SupernodalLltRef::new(sym, &self.l_values);
        let mut tmp: Vec<f64> = Vec::new();
        for &s in &path {
            let node = llt.supernode(s as usize);
            let (start, pattern, val) = (node.start(), node.pattern(), node.val());
            let size = val.ncols();
            let (top, bottom) = val.split_at_row(size);
            {
                let mut x = MatMut::from_column_major_slice_with_stride_mut(&mut *work, n, k, n);
                let mut x_top = x.as_mut().subrows_mut(start, size);
                faer::linalg::triangular_solve::solve_lower_triangular_in_place(
                    top,
                    x_top.as_mut(),
                    Par::Seq,
                );
                if pattern.is_empty() {
                    continue;
                }
                // (Accum::Replace overwrites it: no zeroing)
                tmp.resize(pattern.len() * k, 0.0);
                let t = MatMut::from_column_major_slice_mut(&mut tmp, pattern.len(), k);
                faer::linalg::matmul::matmul(t, Accum::Replace, bottom, x_top.as_ref(), 1.0, Par::Seq);
            }
            for j in 0..k {
                for (idx, &i) in pattern.iter().enumerate() {
                    work[j * n + i as usize] -= tmp[j * pattern.len() + idx];
                }
            }
        }
        // gather the support row by row, and leave the scratch zero again
        let begin = sym.supernode_begin();
        let end = sym.supernode_end();
        let mut out = HalfSolve {
            k,
            ..HalfSolve::default()
        };
        for &s in &path {
            out.nodes.push(s);
            out.starts.push(out.cols.len() as u32);
            for c in begin[s as usize] as usize..end[s as usize] as usize {
                out.cols.push(c as u32);
                for j in 0..k {
                    out.vals.push(std::mem::take(&mut work[j * n + c]));
                }
            }
        }
        out.starts.push(out.cols.len() as u32);
        Some(out)
    }

    /// Solves `Lᵀ P x = z` for `x` (caller numbering), `z` permuted (as [`HalfSolve`]'s rows):
    /// with `z = Y f`, `x = H⁻¹ V f` — the second half of a solve whose first is
    /// [`SparseSystem::forward_sparse`]. `z` is overwritten.
    /// False (nothing written) when the factorisation is not supernodal (see
    /// [`SparseSystem::forward_sparse`]).
    pub fn backward(&mut self, z: &mut [f64], x: &mut [f64]) -> bool {
        let n = self.n;
        debug_assert!(z.len() == n && x.len() == self.caller);
        if n == 0 {
            return true;
        }
        let SymbolicCholeskyRaw::Supernodal(sym) = self.symbolic.raw() else {
            return false;
        };
        supernodal_backward(sym, &self.l_values, z, &mut self.solve_work);
        for (c, v) in x.iter_mut().enumerate() {
            *v = z[self.to_perm[c]];
        }
        true
    }

    /// Entries `cols` (caller numbering) of the solution `x` of `Lᵀ P x = z` (`z` permuted, as
    /// [`SparseSystem::backward`]'s, not modified), written to `out`: only the supernodes on the
    /// elimination-tree paths from those columns to the roots are solved (an entry of `x` depends
    /// on `z` and on the entries of its ancestors alone). Each entry is the one
    /// [`SparseSystem::backward`] computes, bit for bit. False (nothing written) when the
    /// factorisation is not supernodal.
    pub fn backward_sparse(&mut self, z: &[f64], cols: &[usize], out: &mut [f64]) -> bool {
        let n = self.n;
        debug_assert!(z.len() == n && out.len() == cols.len());
        if n == 0 {
            return true;
        }
        if !matches!(self.symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_)) {
            return false;
        }
        let path = self.paths(cols.iter().copied());
        let SymbolicCholeskyRaw::Supernodal(sym) = self.symbolic.raw() else {
            return false;
        };
        if self.sparse_work.len() < n {
            self.sparse_work.resize(n, 0.0);
        }
        let (begin, end) = (sym.supernode_begin(), sym.supernode_end());
        let work = &mut self.sparse_work[..n];
        for &s in path.iter().rev() {
            let range = begin[s as usize] as usize..end[s as usize] as usize;
            work[range.clone()].copy_from_slice(&z[range]);
            backward_node(sym, &self.l_values, s as usize, work, &mut self.solve_work);
        }
        for (o, &c) in out.iter_mut().zip(cols) {
            *o = work[self.to_perm[c]];
        }
        // leave the scratch zero again
        for &s in &path {
            work[begin[s as usize] as usize..end[s as usize] as usize].fill(0.0);
        }
        true
    }

    /// Solves for `k` right-hand sides at once (`rhs` column-major, `n × k`, caller numbering),
    /// overwriting them with the solutions: one blocked pass over the factor instead of `k`.
    pub fn solve_many_in_place(&mut self, rhs: &mut [f64], k: usize) -> Result<(), FactorError> {
        if k > 1 && self.many_buffer.as_ref().is_none_or(|(cols, _)| *cols != k) {
            let req = self.symbolic.solve_in_place_scratch::<f64>(k, Par::Seq);
            let buffer = MemBuffer::try_new(req).map_err(|_| FactorError::OutOfMemory)?;
            self.many_buffer = Some((k, buffer));
        }
        self.solve_columns(rhs, k);
        Ok(())
    }

    /// Solves with the last factorisation, overwriting `rhs` (caller numbering) with the solution.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        self.solve_columns(rhs, 1);
    }

    /// The solve of `k` columns: permuted into `self.rhs`, solved with the scratch for `k` columns
    /// (`buffer` for one, `many_buffer` otherwise, prepared by the caller), permuted back.
    fn solve_columns(&mut self, rhs: &mut [f64], k: usize) {
        let (n, m) = (self.n, self.caller);
        debug_assert_eq!(rhs.len(), m * k);
        if m == 0 {
            return;
        }
        self.rhs.resize(n * k, 0.0);
        for (col, perm) in rhs.chunks_exact(m).zip(self.rhs.chunks_exact_mut(n)) {
            if m < n {
                perm.fill(0.0);
            }
            for (c, &v) in col.iter().enumerate() {
                perm[self.to_perm[c]] = v;
            }
        }
        match self.symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sym) if k == 1 => {
                supernodal_forward(sym, &self.l_values, &mut self.rhs, &mut self.solve_work);
                supernodal_backward(sym, &self.l_values, &mut self.rhs, &mut self.solve_work);
            }
            _ => {
                let buffer = match &mut self.many_buffer {
                    Some((cols, b)) if k > 1 && *cols == k => b,
                    _ => &mut self.buffer,
                };
                let llt = faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.l_values);
                let m = MatMut::from_column_major_slice_mut(&mut self.rhs, n, k);
                llt.solve_in_place_with_conj(Conj::No, m, Par::Seq, MemStack::new(buffer));
            }
        }
        for (col, perm) in rhs.chunks_exact_mut(m).zip(self.rhs.chunks_exact(n)) {
            for (c, v) in col.iter_mut().enumerate() {
                *v = perm[self.to_perm[c]];
            }
        }
    }
}

/// Supernode `s` of a supernodal factor: its first column, its column count, the rows below its
/// diagonal block, and its values (column-major: the diagonal block's rows, then those rows).
fn supernode<'a>(
    sym: &'a SymbolicSupernodalCholesky<u32>,
    l: &'a [f64],
    s: usize,
) -> (usize, usize, &'a [u32], &'a [f64]) {
    let (begin, end) = (sym.supernode_begin(), sym.supernode_end());
    let (start, size) = (begin[s] as usize, (end[s] - begin[s]) as usize);
    let ptr = sym.col_ptr_for_row_idx();
    let pattern = &sym.row_idx()[ptr[s] as usize..ptr[s + 1] as usize];
    let vals = sym.col_ptr_for_val();
    (start, size, pattern, &l[vals[s] as usize..vals[s + 1] as usize])
}

/// Supernodes of at least this many columns are solved with faer's dense kernels, smaller ones
/// with plain loops (measured on the bundled graphs).
const DENSE_SUPERNODE: usize = 16;

/// `x ← L⁻¹ x` (permuted numbering), supernode by supernode in ascending order, column by column:
/// plain loops over the dense blocks. Pose graphs' supernodes are a few to a few hundred columns,
/// where faer's general kernels (a triangular solve and a product per supernode) spend more on
/// dispatch than on arithmetic.
fn supernodal_forward(sym: &SymbolicSupernodalCholesky<u32>, l: &[f64], x: &mut [f64], tmp: &mut Vec<f64>) {
    for s in 0..sym.n_supernodes() {
        let (start, size, pattern, v) = supernode(sym, l, s);
        let rows = size + pattern.len();
        if size >= DENSE_SUPERNODE {
            let node = faer::MatRef::from_column_major_slice(v, rows, size);
            let (top, bottom) = node.split_at_row(size);
            let mut xt = MatMut::from_column_major_slice_mut(&mut x[start..start + size], size, 1);
            faer::linalg::triangular_solve::solve_lower_triangular_in_place(top, xt.as_mut(), Par::Seq);
            tmp.resize(pattern.len(), 0.0);
            let t = MatMut::from_column_major_slice_mut(&mut tmp[..], pattern.len(), 1);
            faer::linalg::matmul::matmul(t, Accum::Replace, bottom, xt.as_ref(), 1.0, Par::Seq);
            for (&r, &u) in pattern.iter().zip(tmp.iter()) {
                x[r as usize] -= u;
            }
            continue;
        }
        // the rows below the diagonal block gathered once, updated column after column in
        // the order of the one-column loop (so bit for bit its result), scattered once
        tmp.clear();
        tmp.extend(pattern.iter().map(|&r| x[r as usize]));
        for j in 0..size {
            let col = &v[j * rows..(j + 1) * rows];
            let xj = x[start + j] / col[j];
            x[start + j] = xj;
            for i in j + 1..size {
                x[start + i] -= col[i] * xj;
            }
            for (t, &a) in tmp.iter_mut().zip(&col[size..]) {
                *t -= a * xj;
            }
        }
        for (&r, &t) in pattern.iter().zip(tmp.iter()) {
            x[r as usize] = t;
        }
    }
}

/// `x ← L⁻ᵀ x` (permuted numbering), supernode by supernode in descending order (the counterpart
/// of [`supernodal_forward`]).
fn supernodal_backward(sym: &SymbolicSupernodalCholesky<u32>, l: &[f64], x: &mut [f64], tmp: &mut Vec<f64>) {
    for s in (0..sym.n_supernodes()).rev() {
        backward_node(sym, l, s, x, tmp);
    }
}

/// Supernode `s`'s part of `x ← L⁻ᵀ x`: its rows of `x` from themselves and the rows below its
/// diagonal block (its ancestors', already solved).
fn backward_node(
    sym: &SymbolicSupernodalCholesky<u32>,
    l: &[f64],
    s: usize,
    x: &mut [f64],
    tmp: &mut Vec<f64>,
) {
    let (start, size, pattern, v) = supernode(sym, l, s);
    let rows = size + pattern.len();
    if size >= DENSE_SUPERNODE {
        let node = faer::MatRef::from_column_major_slice(v, rows, size);
        let (top, bottom) = node.split_at_row(size);
        tmp.clear();
        tmp.extend(pattern.iter().map(|&r| x[r as usize]));
        let t = faer::MatRef::from_column_major_slice(&tmp[..], pattern.len(), 1);
        let mut xt = MatMut::from_column_major_slice_mut(&mut x[start..start + size], size, 1);
        faer::linalg::matmul::matmul(xt.as_mut(), Accum::Add, bottom.transpose(), t, -1.0, Par::Seq);
        faer::linalg::triangular_solve::solve_upper_triangular_in_place(top.transpose(), xt, Par::Seq);
        return;
    }
    // the solved rows below the diagonal block gathered once (the sums' order is the plain loop's)
    tmp.clear();
    tmp.extend(pattern.iter().map(|&r| x[r as usize]));
    for j in (0..size).rev() {
        let col = &v[j * rows..(j + 1) * rows];
        let mut t = x[start + j];
        for i in j + 1..size {
            t -= col[i] * x[start + i];
        }
        for (&u, &a) in tmp.iter().zip(&col[size..]) {
            t -= a * u;
        }
        x[start + j] = t / col[j];
    }
}

/// Per permuted column its supernode, and per supernode its parent: the supernode of the first
/// row below its diagonal block (`u32::MAX` when there is none, a root).
fn elimination_paths(symbolic: &SymbolicCholesky<u32>, n: usize) -> (Vec<u32>, Vec<u32>) {
    let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
        return (vec![u32::MAX; n], Vec::new());
    };
    let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
    let mut of = vec![u32::MAX; n];
    for s in 0..sn.n_supernodes() {
        of[begin[s] as usize..end[s] as usize].fill(s as u32);
    }
    let parent = (0..sn.n_supernodes())
        .map(|s| {
            sn.supernode(s)
                .pattern()
                .iter()
                .min()
                .map_or(u32::MAX, |&r| of[r as usize])
        })
        .collect();
    (of, parent)
}

/// The pattern of the transpose (compressed columns in, compressed columns out; sorted rows).
fn transpose_pattern(n: usize, col_ptr: &[u32], row_idx: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let mut ptr = vec![0u32; n + 1];
    for &r in row_idx {
        ptr[r as usize + 1] += 1;
    }
    for k in 0..n {
        ptr[k + 1] += ptr[k];
    }
    let mut next = ptr.clone();
    let mut idx = vec![0u32; row_idx.len()];
    for c in 0..n {
        for &r in &row_idx[col_ptr[c] as usize..col_ptr[c + 1] as usize] {
            idx[next[r as usize] as usize] = c as u32;
            next[r as usize] += 1;
        }
    }
    (ptr, idx)
}

/// `pairs` `(row, column)` of blocks below `nb` sorted by (column, row), duplicates kept: two
/// stable counting sorts (by row, then by column).
fn sort_pairs(nb: usize, pairs: &[(usize, usize)]) -> Vec<(usize, usize)> {
    let by = |src: &[(usize, usize)], key: fn(&(usize, usize)) -> usize| {
        let mut start = vec![0usize; nb + 1];
        for p in src {
            start[key(p) + 1] += 1;
        }
        for k in 0..nb {
            start[k + 1] += start[k];
        }
        let mut out = vec![(0usize, 0usize); src.len()];
        for p in src {
            let k = key(p);
            out[start[k]] = *p;
            start[k] += 1;
        }
        out
    };
    by(&by(pairs, |p| p.0), |p| p.1)
}

/// Per supernode, the estimated operations of its columns (Σ c_j² over them, see
/// [`SparseSystem::flops`]).
fn supernode_flops(sn: &SymbolicSupernodalCholesky<u32>) -> Vec<f64> {
    let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
    let rows = sn.col_ptr_for_row_idx();
    (0..sn.n_supernodes())
        .map(|s| {
            let cols = (end[s] - begin[s]) as f64;
            let below = (rows[s + 1] - rows[s]) as f64;
            // column k (0-based) of the supernode holds cols − k + below entries
            (0..cols as usize)
                .map(|k| {
                    let c = cols - k as f64 + below;
                    c * c
                })
                .sum::<f64>()
        })
        .collect()
}

/// The split of a supernodal structure's elimination tree for `threads` parts (`None` for a
/// simplicial one).
fn split_for(
    symbolic: &SymbolicCholesky<u32>,
    parent: &[u32],
    threads: usize,
) -> Option<super::supernodal::Split> {
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) => {
            Some(super::supernodal::split(parent, &supernode_flops(sn), threads))
        }
        SymbolicCholeskyRaw::Simplicial(_) => None,
    }
}

/// Scratch for a numeric factorisation on `threads` threads and a one-column solve.
fn factor_buffer(symbolic: &SymbolicCholesky<u32>, threads: usize) -> Result<MemBuffer, FactorError> {
    let req = symbolic
        .factorize_numeric_llt_scratch::<f64>(par(threads), Default::default())
        .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
    MemBuffer::try_new(req).map_err(|_| FactorError::OutOfMemory)
}

/// faer's parallelism for `threads` threads.
fn par(threads: usize) -> Par {
    if threads > 1 {
        Par::rayon(threads)
    } else {
        Par::Seq
    }
}

/// Σ_j c_j² over the stored factor's columns, c_j the entries of column j of L (diagonal and
/// the relaxed supernodes' explicit zeros included): the multiply-adds of the numeric
/// factorisation, up to a constant.
fn factor_flops(symbolic: &SymbolicCholesky<u32>) -> f64 {
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) => supernode_flops(sn).iter().sum(),
        SymbolicCholeskyRaw::Simplicial(sm) => {
            let ptr = sm.col_ptr();
            (0..ptr.len().saturating_sub(1))
                .map(|j| {
                    let c = (ptr[j + 1] - ptr[j]) as f64;
                    c * c
                })
                .sum()
        }
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // dense reference loops read clearest with indices
mod tests {
    use super::*;

    /// The half solve of a sparse right-hand side: `Yᵀ Y = Vᵀ H⁻¹ V` and `Pᵀ L⁻ᵀ (Y f) = H⁻¹ V f`
    /// as the full solve gives them, on a support smaller than the system, twice in a row (the
    /// scratch is left clean); the backward solve's entries on their paths alone equal the full
    /// one's.
    #[test]
    fn half_solves_of_sparse_right_hand_sides_match_the_full_solve() {
        // 60 blocks of 3 in a chain, with a few long couplings: a factor of many supernodes
        let nb = 60;
        let starts: Vec<usize> = (0..=nb).map(|b| 3 * b).collect();
        let mut pairs: Vec<(usize, usize)> = (1..nb).map(|b| (b - 1, b)).collect();
        pairs.extend([(0, 30), (10, 50), (20, 59)]);
        let mut s = SparseSystem::from_blocks(&starts, pairs).unwrap();
        let n = s.dim();
        let mut h = vec![vec![0.0; n]; n];
        for r in 0..n {
            for c in 0..r {
                if s.slot(r, c).is_some() {
                    let v = 0.3 * (((r * 13 + c * 7) % 11) as f64 / 11.0 - 0.5);
                    h[r][c] = v;
                    h[c][r] = v;
                }
            }
            h[r][r] = 4.0 + (r % 5) as f64;
        }
        for r in 0..n {
            for c in 0..=r {
                if let Some(k) = s.slot(r, c) {
                    s.values[k] = h[r][c];
                }
            }
        }
        s.factorize(0.0, 0.0).unwrap();
        let k = 3;
        // V: rows of blocks 7 and 41 (k columns)
        let rows: Vec<(usize, Vec<f64>)> = (21..24)
            .chain(123..126)
            .map(|r| (r, (0..k).map(|c| ((r * 3 + c * 5) % 7) as f64 - 3.0).collect()))
            .collect();
        let refs: Vec<(usize, &[f64])> = rows.iter().map(|(r, v)| (*r, &v[..])).collect();
        let mut full = vec![0.0; n * k];
        for (r, v) in &rows {
            for c in 0..k {
                full[c * n + r] = v[c];
            }
        }
        let mut hinv_v = full.clone();
        s.solve_many_in_place(&mut hinv_v, k).unwrap();
        for round in 0..2 {
            let y = s.forward_sparse(&refs, k).unwrap();
            assert!(y.cols.len() < n, "round {round}: support {} of {n}", y.cols.len());
            let mut yty = vec![0.0; k * k];
            y.cross(&y, &mut yty);
            for a in 0..k {
                for b in 0..k {
                    let want: f64 = (0..n).map(|r| full[a * n + r] * hinv_v[b * n + r]).sum();
                    assert!((yty[a * k + b] - want).abs() < 1e-12, "round {round}: ({a}, {b})");
                }
            }
            let f = [0.5, -1.25, 2.0];
            let mut z = vec![0.0; n];
            y.add_to(&f, &mut z);
            let kept = z.clone();
            let mut x = vec![0.0; n];
            assert!(s.backward(&mut z, &mut x));
            // the entries of a few columns on their paths alone: the full solve's, bit for bit
            let cols = [0, 2, 61, 100, 179, 150];
            let mut at = vec![0.0; cols.len()];
            assert!(s.backward_sparse(&kept, &cols, &mut at));
            for (&c, &v) in cols.iter().zip(&at) {
                assert_eq!(v.to_bits(), x[c].to_bits(), "round {round}: column {c}");
            }
            for r in 0..n {
                let want: f64 = (0..k).map(|c| hinv_v[c * n + r] * f[c]).sum();
                assert!(
                    (x[r] - want).abs() < 1e-12,
                    "round {round}: row {r}: {} vs {want}",
                    x[r]
                );
            }
        }
    }

    /// Dense `H` from the stored values (caller numbering).
    fn dense(s: &SparseSystem) -> Vec<Vec<f64>> {
        let n = s.dim();
        let mut m = vec![vec![0.0; n]; n];
        for r in 0..n {
            for c in 0..n {
                if let Some(k) = s.slot(r, c) {
                    m[r][c] = s.values[k];
                }
            }
        }
        m
    }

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
                let d = s.slot(k, k).unwrap();
                s.values[d] = 2.0 * scale;
                if k + 1 < n {
                    let o = s.slot(k + 1, k).unwrap();
                    assert_eq!(Some(o), s.slot(k, k + 1));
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
        assert_eq!(s.slot(0, 2), None);
    }

    #[test]
    fn a_structure_holds_the_patterns_within_its_own() {
        let starts = [0, 3, 4, 6, 9];
        let s = SparseSystem::from_blocks(&starts, vec![(1, 0), (2, 1), (0, 2), (3, 2), (1, 1)]).unwrap();
        assert_eq!(
            s.pattern().pairs,
            vec![(0, 1), (0, 2), (1, 2), (2, 3)],
            "canonical"
        );
        let sub = BlockPattern::new(&starts, vec![(2, 3), (1, 0), (0, 1)]);
        assert!(s.holds(&sub) && s.holds(s.pattern()));
        assert!(
            !s.holds(&BlockPattern::new(&starts, vec![(0, 3)])),
            "a coupling it lacks"
        );
        assert!(
            !s.holds(&BlockPattern::new(&[0, 3, 4, 6], vec![(0, 1)])),
            "other blocks"
        );
        assert!(!s.pattern().within(&sub), "not the other way round");
    }

    #[test]
    fn block_pattern_solves_like_a_dense_matrix() {
        // blocks of sizes 3, 1, 2: columns 0-2, 3, 4-5; couple (0,2) and (1,2)
        let mut s = SparseSystem::from_blocks(&[0, 3, 4, 6], vec![(2, 0), (1, 2)]).unwrap();
        assert_eq!(s.dim(), 6);
        assert!(s.slot(0, 3).is_none() && s.slot(4, 5).is_some() && s.slot(1, 4).is_some());
        // an SPD matrix with that pattern: diagonally dominant
        let coupled = |r: usize, c: usize| s.slot(r, c).is_some();
        let mut h = vec![vec![0.0; 6]; 6];
        for r in 0..6 {
            for c in 0..6 {
                if r != c && coupled(r, c) {
                    h[r][c] = 0.1 * ((r * 7 + c * 7) % 5) as f64 - 0.2;
                }
            }
            h[r][r] = 3.0 + r as f64;
        }
        for r in 0..6 {
            for c in 0..=r {
                if let Some(k) = s.slot(r, c) {
                    s.values[k] = h[r][c];
                }
            }
        }
        assert_eq!(dense(&s), h);
        // block addressing agrees with entry addressing
        for (r0, rn) in [(0, 3), (3, 1), (4, 2)] {
            for (c0, cn) in [(0, 3), (3, 1), (4, 2)] {
                match s.block_slots(r0, c0) {
                    Some(b) => {
                        for i in 0..rn {
                            for j in 0..cn {
                                assert_eq!(Some(s.block_slot(&b, i, j)), s.slot(r0 + i, c0 + j));
                            }
                        }
                    }
                    None => assert_eq!(s.slot(r0, c0), None),
                }
            }
        }
        s.factorize(0.0, 0.0).unwrap();
        let x: Vec<f64> = (0..6).map(|k| k as f64 - 2.5).collect();
        let mut b: Vec<f64> = (0..6).map(|r| (0..6).map(|c| h[r][c] * x[c]).sum()).collect();
        s.solve_in_place(&mut b);
        for k in 0..6 {
            assert!((b[k] - x[k]).abs() < 1e-12, "{k}: {} vs {}", b[k], x[k]);
        }
    }

    /// The operation estimate is Σ_j c_j² of the stored factor's column counts: exact on a dense
    /// matrix; on a tridiagonal one at least the exact count (faer's relaxed supernodes store
    /// some zeros) and far below the dense one.
    #[test]
    fn factor_flops_count_the_column_counts() {
        let n = 40;
        let all: Vec<_> = (0..n).flat_map(|r| (0..r).map(move |c| (r, c))).collect();
        let dense = SparseSystem::new(n, all).unwrap();
        assert_eq!(dense.flops(), (n * (n + 1) * (2 * n + 1) / 6) as f64);
        let chain = SparseSystem::new(n, (0..n - 1).map(|k| (k, k + 1)).collect()).unwrap();
        assert!(chain.flops() >= (4 * (n - 1) + 1) as f64 && chain.flops() < dense.flops() / 4.0);
        assert_eq!(chain.factor_threads(), 1, "small systems factorise on one thread");
    }

    /// Every slot of the pattern (lower triangle) set: `diagonal(r)` on the diagonal, `off(r, c)`
    /// below it.
    fn fill_pattern(
        s: &mut SparseSystem,
        diagonal: impl Fn(usize) -> f64,
        off: impl Fn(usize, usize) -> f64,
    ) {
        for r in 0..s.dim() {
            for c in 0..=r {
                if let Some(k) = s.slot(r, c) {
                    s.values[k] = if r == c { diagonal(r) } else { off(r, c) };
                }
            }
        }
    }

    /// Block pairs of a chain of `nb` blocks and `couplings` random pairs (a fixed generator
    /// seeded with `seed`; a pair may repeat or be a block with itself, which the pattern ignores).
    fn chain_with_couplings(nb: usize, couplings: usize, seed: u64) -> Vec<(usize, usize)> {
        let mut seed = seed;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as usize
        };
        let mut pairs: Vec<(usize, usize)> = (0..nb - 1).map(|b| (b, b + 1)).collect();
        pairs.extend((0..couplings).map(|_| (next() % nb, next() % nb)));
        pairs
    }

    /// Our factorisation on a split of the elimination tree (2, 3 and 4 parts at the same time,
    /// then their ancestors) gives the sequential one's factor and solution bit for bit: a 2D
    /// trajectory with loop closures (3×3 blocks), a chain with random long couplings (6×6) and a
    /// mesh (6×6). The parts are disjoint, each closed under descendants, and the rest holds only
    /// their ancestors; a matrix that is not positive definite fails on both.
    #[test]
    fn a_split_factorisation_is_the_sequential_one_bit_for_bit() {
        // (blocks, block size, block pairs)
        type Case = (usize, usize, Vec<(usize, usize)>);
        let cases: Vec<Case> = vec![
            (1500, 3, chain_with_couplings(1500, 120, 7)),
            (500, 6, chain_with_couplings(500, 60, 99)),
            (900, 6, crate::solve::testutil::grid_pairs(30, 30)),
        ];
        for (nb, d, pairs) in cases {
            let starts: Vec<usize> = (0..=nb).map(|b| d * b).collect();
            let build = || {
                let mut s = SparseSystem::from_blocks(&starts, pairs.clone()).unwrap();
                s.set_numeric(Numeric::Ours);
                fill_pattern(
                    &mut s,
                    |r| 50.0 + (r % 5) as f64,
                    |r, c| ((r * 13 + c * 7) % 9) as f64 * 0.01 - 0.04,
                );
                s
            };
            let mut one = build();
            one.set_factor_threads(1).unwrap();
            assert!(one.split.is_none());
            one.factorize(1e-4, 1e-6).unwrap();
            let b: Vec<f64> = (0..one.dim()).map(|k| (k % 11) as f64 - 5.0).collect();
            let mut x1 = b.clone();
            one.solve_in_place(&mut x1);
            for threads in [2, 3, 4] {
                let mut many = build();
                many.set_factor_threads(threads).unwrap();
                let split = many.split.clone().expect("a split");
                assert_eq!(many.factor_threads(), threads);
                assert!(
                    split.predicted < 1.0 && !split.top.is_empty(),
                    "{nb} blocks: {}",
                    split.predicted
                );
                let ns = many.parent.len();
                let mut seen = vec![false; ns];
                for (p, members) in split.parts.iter().enumerate() {
                    assert!(!members.is_empty());
                    for &x in members {
                        assert!(!seen[x as usize], "a supernode in two parts");
                        seen[x as usize] = true;
                        // a part's parent is in the part, or in the rest (then its ancestors too)
                        let mut a = many.parent[x as usize];
                        while a != u32::MAX && split.part_of[a as usize] == p as u32 {
                            a = many.parent[a as usize];
                        }
                        while a != u32::MAX {
                            assert_eq!(split.part_of[a as usize], u32::MAX, "an ancestor in another part");
                            a = many.parent[a as usize];
                        }
                    }
                }
                assert_eq!(seen.iter().filter(|&&x| !x).count(), split.top.len());
                many.factorize(1e-4, 1e-6).unwrap();
                assert!(
                    many.l_values == one.l_values,
                    "{nb} blocks, {threads} parts: another factor"
                );
                let mut x = b.clone();
                many.solve_in_place(&mut x);
                assert!(x == x1, "{nb} blocks, {threads} parts: another solution");
            }
            // indefinite: a negative diagonal entry in the last block
            let mut bad = build();
            bad.set_factor_threads(2).unwrap();
            let last = bad.slot(bad.dim() - 1, bad.dim() - 1).unwrap();
            bad.values[last] = -1.0;
            let mut bad1 = build();
            bad1.set_factor_threads(1).unwrap();
            bad1.values[last] = -1.0;
            assert!(bad.factorize_numeric().is_err() && bad1.factorize_numeric().is_err());
        }
    }

    /// A pose-graph-like system filled by long couplings (600 6×6 blocks on a chain, 200 random
    /// pairs): its factor, and the solve with it, are the same bit for bit on 1, 2 and 3 threads.
    #[test]
    fn threads_give_the_one_thread_factor_bit_for_bit() {
        let nb = 600;
        let starts: Vec<usize> = (0..=nb).map(|b| 6 * b).collect();
        let pairs = chain_with_couplings(nb, 200, 12345);
        let build = || SparseSystem::from_blocks(&starts, pairs.clone()).unwrap();
        let fill = |s: &mut SparseSystem| {
            fill_pattern(
                s,
                |r| 100.0 + (r % 7) as f64,
                |r, c| ((r * 31 + c * 17) % 11) as f64 * 0.01 - 0.05,
            )
        };
        let mut one = build();
        fill(&mut one);
        // faer's factorisation, the one that uses threads (ours is sequential)
        one.faer_numeric = true;
        one.set_factor_threads(1).unwrap();
        one.factorize(1e-3, 1e-6).unwrap();
        assert!(one.flops() > 1e7, "filled: {:.3e}", one.flops());
        let b: Vec<f64> = (0..one.dim()).map(|k| (k % 13) as f64 - 6.0).collect();
        let mut x1 = b.clone();
        one.solve_in_place(&mut x1);
        for threads in [2, 3] {
            let mut many = build();
            fill(&mut many);
            many.faer_numeric = true;
            many.set_factor_threads(threads).unwrap();
            assert_eq!(many.factor_threads(), threads);
            many.factorize(1e-3, 1e-6).unwrap();
            assert!(many.l_values == one.l_values, "{threads} threads: another factor");
            let mut x = b.clone();
            many.solve_in_place(&mut x);
            assert!(x == x1, "{threads} threads: another solution");
        }
    }

    /// The single right-hand-side solve (plain loops on small supernodes, dense kernels on large
    /// ones) agrees with faer's blocked supernodal solve to rounding, on a filled system with
    /// supernodes of both kinds, and its residual is as small.
    #[test]
    fn the_single_column_solve_agrees_with_the_blocked_one() {
        let nb = 400;
        let starts: Vec<usize> = (0..=nb).map(|b| 3 * b).collect();
        let mut pairs: Vec<(usize, usize)> = (0..nb - 1).map(|b| (b, b + 1)).collect();
        pairs.extend((0..nb / 7).map(|b| (7 * b, (7 * b * 13 + 5) % nb)));
        let mut s = SparseSystem::from_blocks(&starts, pairs).unwrap();
        let n = s.dim();
        fill_pattern(
            &mut s,
            |r| 10.0 + (r % 5) as f64,
            |r, c| ((r * 13 + c * 7) % 9) as f64 * 0.1 - 0.4,
        );
        s.factorize(0.0, 0.0).unwrap();
        let SymbolicCholeskyRaw::Supernodal(sym) = s.symbolic.raw() else {
            panic!("forced supernodal")
        };
        let sizes: Vec<u32> = (0..sym.n_supernodes())
            .map(|j| sym.supernode_end()[j] - sym.supernode_begin()[j])
            .collect();
        assert!(sizes.iter().any(|&c| c as usize >= DENSE_SUPERNODE) && sizes.iter().any(|&c| c < 6));
        let b: Vec<f64> = (0..n).map(|k| ((k * 5) % 11) as f64 - 5.0).collect();
        let mut one = b.clone();
        s.solve_in_place(&mut one);
        let mut two: Vec<f64> = b.iter().chain(&b).copied().collect();
        s.solve_many_in_place(&mut two, 2).unwrap();
        let scale = one.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for k in 0..n {
            assert!(
                (one[k] - two[k]).abs() <= 1e-13 * scale,
                "{k}: {} vs {}",
                one[k],
                two[k]
            );
        }
        let residual = |x: &[f64]| {
            let mut y = vec![0.0; n];
            s.multiply(x, &mut y, 0.0, 0.0);
            y.iter()
                .zip(&b)
                .map(|(a, c)| (a - c).abs())
                .fold(0.0f64, f64::max)
        };
        assert!(
            residual(&one) <= 2.0 * residual(&two[..n]) + 1e-14,
            "{} vs {}",
            residual(&one),
            residual(&two[..n])
        );
    }

    #[test]
    fn reports_the_column_that_is_not_positive_definite() {
        let mut s = SparseSystem::new(3, vec![(0, 1)]).unwrap();
        for (r, c, v) in [(0, 0, 1.0), (1, 1, 1.0), (0, 1, 0.0)] {
            let k = s.slot(r, c).unwrap();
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

    /// Our numeric factorisation against faer's on the same structure and values: 3×3 blocks
    /// (2D poses) and 6×6 blocks (3D) on a chain with long couplings, so that the factor has
    /// narrow supernodes (plain loops), wide ones (faer's dense panel) and updates of both kinds.
    /// The factors agree to rounding, entry by entry, and so do the solutions.
    #[test]
    fn our_factorisation_is_faers_to_rounding() {
        use super::super::supernodal::{DENSE_PANEL, UPDATE_KINDS};
        use std::sync::atomic::Ordering::Relaxed;
        let kinds = || UPDATE_KINDS.iter().map(|k| k.load(Relaxed)).collect::<Vec<_>>();
        let before = kinds();
        // (block size, blocks, random couplings, grid width): a chain with random couplings, or a
        // grid of `width` columns (its separators give updates that land on consecutive rows)
        let cases = [
            (3usize, 500usize, 120usize, 0usize),
            (6, 300, 90, 0),
            (1, 400, 900, 0),
            (6, 400, 0, 20),
        ];
        for (block, nb, couplings, width) in cases {
            let starts: Vec<usize> = (0..=nb).map(|b| block * b).collect();
            let mut pairs = chain_with_couplings(nb, couplings, 99 + block as u64);
            if width > 0 {
                pairs.extend((0..nb - width).map(|b| (b, b + width)));
            }
            let fill = |s: &mut SparseSystem| {
                fill_pattern(
                    s,
                    |r| 50.0 + (r % 7) as f64,
                    |r, c| ((r * 31 + c * 17) % 11) as f64 * 0.05 - 0.25,
                )
            };
            let mut ours = SparseSystem::from_blocks(&starts, pairs.clone()).unwrap();
            fill(&mut ours);
            assert!(!ours.faer_numeric);
            let mut theirs = SparseSystem::from_blocks(&starts, pairs).unwrap();
            fill(&mut theirs);
            theirs.faer_numeric = true;
            ours.factorize(1e-3, 1e-6).unwrap();
            theirs.factorize(1e-3, 1e-6).unwrap();
            let SymbolicCholeskyRaw::Supernodal(sym) = ours.symbolic.raw() else {
                panic!("forced supernodal")
            };
            let widths: Vec<usize> = (0..sym.n_supernodes())
                .map(|j| (sym.supernode_end()[j] - sym.supernode_begin()[j]) as usize)
                .collect();
            assert!(
                widths.iter().any(|&w| w >= DENSE_PANEL) && widths.iter().any(|&w| w < DENSE_PANEL),
                "block {block}: widths {widths:?}"
            );
            let largest = theirs.l_values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let mut compared = 0;
            for s in 0..sym.n_supernodes() {
                let (_, size, pattern, a) = supernode(sym, &ours.l_values, s);
                let (_, _, _, b) = supernode(sym, &theirs.l_values, s);
                let rows = size + pattern.len();
                for j in 0..size {
                    for i in j..rows {
                        let (x, y) = (a[j * rows + i], b[j * rows + i]);
                        assert!(
                            (x - y).abs() <= 1e-12 * largest,
                            "block {block}, node {s}: {x} vs {y}"
                        );
                        compared += 1;
                    }
                }
            }
            assert!(compared > 10_000, "block {block}: {compared} entries");
            let rhs: Vec<f64> = (0..ours.dim()).map(|k| (k % 13) as f64 - 6.0).collect();
            let (mut x, mut y) = (rhs.clone(), rhs);
            ours.solve_in_place(&mut x);
            theirs.solve_in_place(&mut y);
            let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (a, b) in x.iter().zip(&y) {
                assert!((a - b).abs() <= 1e-11 * scale, "block {block}: {a} vs {b}");
            }
        }
        // every kind of update was taken: plain loops, dense in place, dense scattered
        let after = kinds();
        assert!((0..3).all(|k| after[k] > before[k]), "{before:?} -> {after:?}");
    }

    /// A pivot that collapses to rounding noise fails our factorisation at its column, in a narrow
    /// supernode (column loops) and in a wide one (faer's dense panel): two equal columns, the
    /// second with a relative perturbation below the threshold.
    #[test]
    fn our_factorisation_rejects_a_pivot_at_rounding_level() {
        use super::super::supernodal::DENSE_PANEL;
        for n in [4usize, DENSE_PANEL + 6] {
            let all: Vec<(usize, usize)> = (0..n).flat_map(|r| (0..r).map(move |c| (r, c))).collect();
            let mut s = SparseSystem::new(n, all).unwrap();
            // A = vvᵀ + I on all columns but the last two, which are copies: a singular matrix
            // up to a relative 1e-15 on the last diagonal
            let v = |k: usize| if k >= n - 2 { 1.0 } else { 0.1 * (k + 1) as f64 };
            let val = |r: usize, c: usize| {
                let eye = if r == c && r < n - 2 { 1.0 } else { 0.0 };
                let tweak = if r == c && r == n - 1 { 1e-15 } else { 0.0 };
                v(r) * v(c) + eye + if r >= n - 2 && c >= n - 2 { 1.0 } else { 0.0 } + tweak
            };
            for r in 0..n {
                for c in 0..=r {
                    let k = s.slot(r, c).unwrap();
                    s.values[k] = val(r, c);
                }
            }
            let SymbolicCholeskyRaw::Supernodal(sym) = s.symbolic.raw() else {
                panic!("forced supernodal")
            };
            assert_eq!(sym.n_supernodes(), 1, "a dense matrix is one supernode");
            match s.factorize(0.0, 0.0) {
                Err(FactorError::NotPositiveDefinite { column }) => {
                    assert!(column >= n - 2, "n {n}: column {column}")
                }
                other => panic!("n {n}: expected failure, got {other:?}"),
            }
            // a clear difference between the copies passes
            let k = s.slot(n - 1, n - 1).unwrap();
            s.values[k] += 1e-6;
            assert!(s.factorize(0.0, 0.0).is_ok(), "n {n}");
        }
    }
}
