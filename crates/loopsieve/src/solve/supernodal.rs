//! Numeric supernodal Cholesky factorisation on faer's symbolic structure: sequential, or on a
//! split of the elimination tree over threads ([`Split`]), bit for bit the same factor.
//!
//! Left-looking, supernode by supernode (the scheme of CHOLMOD's supernodal factorisation, Chen,
//! Davis, Hager & Rajamanickam, "Algorithm 887", ACM TOMS 35(3), 2008): a supernode's panel is
//! loaded from `A`, every descendant that reaches it subtracts its outer product (descendants are
//! kept in per-supernode lists and move on to the next supernode their rows reach), then the panel
//! is factorised densely. The values are written in faer's layout (per supernode column-major:
//! the diagonal block's rows, then the rows of its pattern), so that faer's and our solves read
//! them unchanged.
//!
//! Why not faer's own numeric factorisation: pose graphs' supernodes are mostly a few columns
//! (one or two poses) wide, where faer's general dense kernels and per-update dispatch cost more
//! than the arithmetic (city10000: 96 Mflop in 14 ms). Small blocks here are plain loops over
//! contiguous columns; wide ones go to faer's dense kernels.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::matmul::{matmul, triangular as tri};
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::{Accum, MatMut, MatRef, Par};

const NONE: u32 = u32::MAX;

/// Test counters of the update kinds taken: small (plain loops), dense in place, dense scattered.
#[cfg(test)]
pub(super) static UPDATE_KINDS: [std::sync::atomic::AtomicUsize; 3] =
    [const { std::sync::atomic::AtomicUsize::new(0) }; 3];

#[inline(always)]
fn count(_kind: usize) {
    #[cfg(test)]
    UPDATE_KINDS[_kind].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
}

/// A pivot `L_jj²` at or below this fraction of `|A_jj|` fails the factorisation: column `j` is
/// (numerically) a combination of the others, which the dense kernels need not flag.
pub const RELATIVE_PIVOT: f64 = 1e-13;

/// Why a factorisation failed.
#[derive(Debug, PartialEq, Eq)]
pub enum Failure {
    /// The pivot of this column (the factor's numbering) was not positive, not finite, or at or
    /// below [`RELATIVE_PIVOT`] of its diagonal entry.
    Pivot(usize),
    /// The dense kernels' scratch could not be allocated.
    OutOfMemory,
}

/// Products of at least this many multiply-adds (descendant columns × rows × target columns) go
/// to faer's matrix product; smaller ones are plain loops.
pub(super) const DENSE_UPDATE: usize = 4096;

/// Panels at least this many columns wide are factorised with faer's blocked dense Cholesky and
/// triangular solve; narrower ones column by column.
pub(super) const DENSE_PANEL: usize = 24;

/// Scratch of [`factorize`], kept between factorisations of one structure.
#[derive(Default)]
pub struct Workspace {
    /// Row → its row in the current supernode's panel.
    map: Vec<u32>,
    /// Per supernode the first descendant still to be applied to it, and per descendant the
    /// next one in the same list.
    head: Vec<u32>,
    next: Vec<u32>,
    /// Per supernode: its first pattern row not yet applied to an ancestor.
    pos: Vec<u32>,
    /// The current update's target rows in the panel, as runs of consecutive rows, and its dense
    /// product.
    runs: Vec<(u32, u32, u32)>,
    tmp: Vec<f64>,
    /// The current panel's diagonal entries of `A` (absolute values), for the pivot test.
    diag: Vec<f64>,
    /// faer's dense Cholesky scratch, and the widest panel it serves.
    dense: Option<(usize, MemBuffer)>,
}

/// `L` with `L Lᵀ = A`, in faer's supernodal layout in `l`. `A` is given by its lower triangle in
/// compressed columns in the factor's numbering (the symbolic analysis was made with the
/// identity ordering), every entry inside the factor's structure; `supernode_of` maps a column to
/// its supernode.
///
/// With `split` (a [`Split`] and the scratch of its parts) the parts run at the same time on
/// threads, then their ancestors: the same factor bit for bit.
#[allow(clippy::too_many_arguments)] // the pieces of A, the factor and the scratch
pub fn factorize(
    sym: &SymbolicSupernodalCholesky<u32>,
    supernode_of: &[u32],
    a_ptr: &[u32],
    a_idx: &[u32],
    a_val: &[f64],
    l: &mut [f64],
    w: &mut Workspace,
    split: Option<(&Split, &mut Vec<Workspace>)>,
) -> Result<(), Failure> {
    if let Some((split, workers)) = split {
        return factorize_split(sym, supernode_of, (a_ptr, a_idx, a_val), l, w, workers, split);
    }
    // The loops below are compiled once more with the machine's vector instructions (AVX2 / FMA
    // where the CPU has them), chosen at run time: the crate itself targets baseline x86-64.
    pulp::Arch::new().dispatch(Factorize {
        sym,
        supernode_of,
        a: (a_ptr, a_idx, a_val),
        l,
        w,
    })
}

/// The arguments of [`factorize`], handed to pulp's dispatch.
struct Factorize<'a> {
    sym: &'a SymbolicSupernodalCholesky<u32>,
    supernode_of: &'a [u32],
    a: (&'a [u32], &'a [u32], &'a [f64]),
    l: &'a mut [f64],
    w: &'a mut Workspace,
}

impl pulp::WithSimd for Factorize<'_> {
    type Output = Result<(), Failure>;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
        factorize_with(self)
    }
}

#[inline(always)]
fn factorize_with(job: Factorize<'_>) -> Result<(), Failure> {
    let Factorize {
        sym,
        supernode_of,
        a,
        l,
        w,
    } = job;
    let ns = sym.n_supernodes();
    let val_ptr = sym.col_ptr_for_val();
    w.prepare(supernode_of.len(), ns);
    for s in 0..ns {
        let (done, rest) = l.split_at_mut(val_ptr[s] as usize);
        let panel = &mut rest[..(val_ptr[s + 1] - val_ptr[s]) as usize];
        let at = load(sym, a, s, panel, w);
        let mut d = w.head[s];
        while d != NONE {
            let du = d as usize;
            let following = w.next[du];
            let dvals = &done[val_ptr[du] as usize..val_ptr[du + 1] as usize];
            if let Some(t) = apply(sym, supernode_of, du, dvals, at, panel, w) {
                w.next[du] = w.head[t];
                w.head[t] = d;
            }
            d = following;
        }
        if let Some(t) = finish(sym, supernode_of, s, at, panel, w)? {
            w.next[s] = w.head[t];
            w.head[t] = s as u32;
        }
    }
    Ok(())
}

/// A split of the supernodal elimination tree for a factorisation on several threads: disjoint
/// subtrees, assigned to parts (one per thread) and factorised at the same time, then the rest —
/// the ancestors of the subtrees' roots — after them, in the calling thread.
///
/// **The same factor, bit for bit.** A panel's result depends only on the order in which its
/// descendants' updates are subtracted. The sequential loop walks a panel's list of descendants
/// most recent first, a descendant joining the list of `t` while supernode `u` is processed (the
/// `seq`-th push there): the order is descending `(u, seq)`. A subtree holds every descendant of its
/// supernodes, so a part's own lists are built exactly as the sequential loop builds them; a
/// descendant that moves on to a supernode outside its part is recorded with its `(u, seq)`, and
/// the rest's lists are sorted by it before each panel is processed.
#[derive(Clone, Debug, Default)]
pub struct Split {
    /// Per part its supernodes, ascending.
    pub(super) parts: Vec<Vec<u32>>,
    /// The supernodes of no part (every one an ancestor of a part's root), ascending.
    pub(super) top: Vec<u32>,
    /// Per supernode its part, [`NONE`] for the rest.
    pub(super) part_of: Vec<u32>,
    /// Per supernode its position in its part's list.
    index: Vec<u32>,
    /// The predicted time of the split factorisation (the busiest part, then the rest) as a
    /// fraction of the sequential one's, from `work`.
    pub predicted: f64,
}

impl Split {
    /// The number of parts (threads).
    pub fn parts(&self) -> usize {
        self.parts.len()
    }
}

/// Most subtrees expanded while [`split`] looks for a balanced split.
const SPLIT_STEPS: usize = 256;

/// Splits the elimination tree (`parent` per supernode, `NONE` at a root; parents after their
/// children) for `threads` parts, `work` the estimated cost of each supernode: subtrees are
/// expanded into their children, largest first, and after each expansion the candidate subtrees are
/// dealt to the parts largest first (each to the least loaded); the split with the lowest predicted
/// time (the busiest part plus the expanded ancestors) is kept. Deterministic (ties by index).
pub fn split(parent: &[u32], work: &[f64], threads: usize) -> Split {
    let ns = parent.len();
    let mut sub = work.to_vec();
    let mut children: Vec<Vec<u32>> = vec![Vec::new(); ns];
    let mut cand: Vec<u32> = Vec::new();
    for s in 0..ns {
        match parent[s] {
            NONE => cand.push(s as u32),
            p => {
                sub[p as usize] += sub[s];
                children[p as usize].push(s as u32);
            }
        }
    }
    let total: f64 = work.iter().sum();
    // candidates largest subtree first, ties by index: a total order
    let order = |x: u32, y: u32| sub[y as usize].total_cmp(&sub[x as usize]).then(x.cmp(&y));
    let deal = |c: &[u32]| -> (f64, Vec<Vec<u32>>) {
        let mut load = vec![0.0f64; threads.max(1)];
        let mut roots = vec![Vec::new(); load.len()];
        for &r in c {
            let i = (0..load.len()).fold(0, |b, i| if load[i] < load[b] { i } else { b });
            load[i] += sub[r as usize];
            roots[i].push(r);
        }
        (load.iter().copied().fold(0.0, f64::max), roots)
    };
    // the candidates stay in that order: each expansion's children go in at their places (the
    // order of a full sort, which the total order makes unique)
    let (mut top_work, mut best) = (0.0, (f64::INFINITY, Vec::new()));
    cand.sort_by(|&x, &y| order(x, y));
    let parts = threads.max(1) as f64;
    for _ in 0..SPLIT_STEPS {
        // a part holds at least the largest candidate's subtree and the mean of the rest: a
        // deal that cannot beat the best is skipped, and once the top plus that mean (which
        // only grows as the top does) reaches the best, no later step can — the same split
        // (the bound with a margin for the sums' rounding)
        let bound = |x: f64| (top_work + x) * (1.0 - 1e-9);
        let mean = (total - top_work) / parts;
        if bound(mean) >= best.0 {
            break;
        }
        let largest = cand.first().map_or(0.0, |&c| sub[c as usize]);
        if bound(largest.max(mean)) < best.0 {
            let (busiest, roots) = deal(&cand);
            if top_work + busiest < best.0 {
                best = (top_work + busiest, roots);
            }
        }
        let Some(&c) = cand.first() else { break };
        cand.remove(0);
        top_work += work[c as usize];
        for &x in &children[c as usize] {
            let at = cand.partition_point(|&y| order(y, x).is_lt());
            cand.insert(at, x);
        }
    }
    let mut part_of = vec![NONE; ns];
    let mut parts = Vec::with_capacity(best.1.len());
    for (i, roots) in best.1.iter().enumerate() {
        let mut members = Vec::new();
        let mut stack = roots.clone();
        while let Some(x) = stack.pop() {
            part_of[x as usize] = i as u32;
            members.push(x);
            stack.extend(children[x as usize].iter().copied());
        }
        members.sort_unstable();
        parts.push(members);
    }
    let top = (0..ns as u32).filter(|&x| part_of[x as usize] == NONE).collect();
    let mut index = vec![0u32; ns];
    for members in &parts {
        for (i, &x) in members.iter().enumerate() {
            index[x as usize] = i as u32;
        }
    }
    Split {
        parts,
        top,
        part_of,
        index,
        predicted: if total > 0.0 { best.0 / total } else { 1.0 },
    }
}

/// A descendant `d` that moved on to supernode `t` of the rest while `u` was processed, as the
/// `seq`-th descendant walked there (`u32::MAX`: `u` itself, after its panel).
#[derive(Clone, Copy)]
struct Arrival {
    t: u32,
    u: u32,
    seq: u32,
    d: u32,
}

/// [`factorize`] on the parts of `split` at the same time (one scoped thread each but the last,
/// which runs in the calling thread, as the rest does after them), `workers` the parts' scratch:
/// the same factor bit for bit (see [`Split`]). A failure is the lowest failing column of the
/// parts, or the rest's.
fn factorize_split(
    sym: &SymbolicSupernodalCholesky<u32>,
    supernode_of: &[u32],
    a: (&[u32], &[u32], &[f64]),
    l: &mut [f64],
    w: &mut Workspace,
    workers: &mut Vec<Workspace>,
    split: &Split,
) -> Result<(), Failure> {
    let ns = sym.n_supernodes();
    let val_ptr = sym.col_ptr_for_val();
    // every panel as its own slice, then each part's panels (ascending) handed to its thread
    let mut slots: Vec<Option<&mut [f64]>> = Vec::with_capacity(ns);
    let mut rest = l;
    for x in 0..ns {
        let (panel, after) = std::mem::take(&mut rest).split_at_mut((val_ptr[x + 1] - val_ptr[x]) as usize);
        slots.push(Some(panel));
        rest = after;
    }
    let mut owned: Vec<Vec<&mut [f64]>> = split
        .parts
        .iter()
        .map(|members| {
            members
                .iter()
                .map(|&x| slots[x as usize].take().expect("parts are disjoint"))
                .collect()
        })
        .collect();
    workers.resize_with(split.parts.len(), Workspace::default);
    let n = supernode_of.len();
    let run = |p: usize, panels: &mut Vec<&mut [f64]>, pw: &mut Workspace| {
        pulp::Arch::new().dispatch(|| run_part(sym, supernode_of, a, split, p, panels, pw, n))
    };
    let results: Vec<Result<Vec<Arrival>, Failure>> = std::thread::scope(|scope| {
        let mut jobs = owned.iter_mut().zip(workers.iter_mut()).enumerate();
        let last = jobs.next_back();
        let handles: Vec<_> = jobs
            .map(|(p, (panels, pw))| scope.spawn(move || run(p, panels, pw)))
            .collect();
        let mut out: Vec<_> = Vec::with_capacity(split.parts.len());
        let mine = last.map(|(p, (panels, pw))| run(p, panels, pw));
        for h in handles {
            out.push(h.join().unwrap_or(Err(Failure::OutOfMemory)));
        }
        out.extend(mine);
        out
    });
    let mut arrivals = Vec::new();
    let mut failed: Option<Failure> = None;
    for r in results {
        match r {
            Ok(v) => arrivals.extend(v),
            Err(f) => {
                failed = Some(match (failed, f) {
                    (Some(Failure::Pivot(x)), Failure::Pivot(y)) => Failure::Pivot(x.min(y)),
                    (Some(Failure::OutOfMemory), _) | (_, Failure::OutOfMemory) => Failure::OutOfMemory,
                    (None, f) => f,
                })
            }
        }
    }
    if let Some(f) = failed {
        return Err(f);
    }
    for (members, panels) in split.parts.iter().zip(owned) {
        for (&x, panel) in members.iter().zip(panels) {
            slots[x as usize] = Some(panel);
        }
    }
    let mut panels: Vec<&mut [f64]> = slots.into_iter().map(|o| o.expect("every panel")).collect();
    w.prepare(n, ns);
    for (members, pw) in split.parts.iter().zip(workers.iter()) {
        for &x in members {
            w.pos[x as usize] = pw.pos[x as usize];
        }
    }
    pulp::Arch::new().dispatch(|| run_top(sym, supernode_of, a, split, &mut panels, w, arrivals))
}

/// A part of [`factorize_split`]: its supernodes in ascending order with its own lists; the
/// descendants that move on to the rest, returned.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn run_part(
    sym: &SymbolicSupernodalCholesky<u32>,
    supernode_of: &[u32],
    a: (&[u32], &[u32], &[f64]),
    split: &Split,
    p: usize,
    panels: &mut [&mut [f64]],
    w: &mut Workspace,
    n: usize,
) -> Result<Vec<Arrival>, Failure> {
    w.prepare(n, sym.n_supernodes());
    let members = &split.parts[p];
    let mut out = Vec::new();
    let push = |w: &mut Workspace, out: &mut Vec<Arrival>, t: usize, u: usize, seq: u32, d: u32| {
        if split.part_of[t] == p as u32 {
            w.next[d as usize] = w.head[t];
            w.head[t] = d;
        } else {
            out.push(Arrival {
                t: t as u32,
                u: u as u32,
                seq,
                d,
            });
        }
    };
    for (i, &x) in members.iter().enumerate() {
        let s = x as usize;
        let (done, after) = panels.split_at_mut(i);
        let panel = &mut *after[0];
        let at = load(sym, a, s, panel, w);
        let (mut d, mut seq) = (w.head[s], 0u32);
        while d != NONE {
            let du = d as usize;
            let following = w.next[du];
            let dvals = &*done[split.index[du] as usize];
            if let Some(t) = apply(sym, supernode_of, du, dvals, at, panel, w) {
                push(w, &mut out, t, s, seq, d);
            }
            seq += 1;
            d = following;
        }
        if let Some(t) = finish(sym, supernode_of, s, at, panel, w)? {
            push(w, &mut out, t, s, u32::MAX, x);
        }
    }
    Ok(out)
}

/// The rest of [`factorize_split`], after the parts: each panel's descendants in the sequential
/// loop's order (descending `(u, seq)`).
#[inline(always)]
fn run_top(
    sym: &SymbolicSupernodalCholesky<u32>,
    supernode_of: &[u32],
    a: (&[u32], &[u32], &[f64]),
    split: &Split,
    panels: &mut [&mut [f64]],
    w: &mut Workspace,
    arrivals: Vec<Arrival>,
) -> Result<(), Failure> {
    let mut lists: Vec<Vec<(u32, u32, u32)>> = vec![Vec::new(); sym.n_supernodes()];
    for r in arrivals {
        lists[r.t as usize].push((r.u, r.seq, r.d));
    }
    for &x in &split.top {
        let s = x as usize;
        let (done, after) = panels.split_at_mut(s);
        let panel = &mut *after[0];
        let at = load(sym, a, s, panel, w);
        let mut list = std::mem::take(&mut lists[s]);
        list.sort_unstable_by_key(|y| std::cmp::Reverse((y.0, y.1)));
        for (seq, &(_, _, d)) in list.iter().enumerate() {
            let du = d as usize;
            if let Some(t) = apply(sym, supernode_of, du, &*done[du], at, panel, w) {
                lists[t].push((x, seq as u32, d));
            }
        }
        if let Some(t) = finish(sym, supernode_of, s, at, panel, w)? {
            lists[t].push((x, u32::MAX, x));
        }
    }
    Ok(())
}

/// Where a panel sits: its first column, the end of its columns, its width and its height.
#[derive(Clone, Copy)]
struct At {
    b: usize,
    e: usize,
    k: usize,
    m: usize,
}

impl Workspace {
    /// Sizes the scratch for `n` columns and `ns` supernodes; every list empty.
    fn prepare(&mut self, n: usize, ns: usize) {
        self.map.resize(n, 0);
        self.head.clear();
        self.head.resize(ns, NONE);
        self.next.resize(ns, NONE);
        self.pos.resize(ns, 0);
    }
}

/// Loads supernode `s`'s panel from `A` (zeros elsewhere), its rows into `w.map` and its
/// diagonal into `w.diag`.
#[inline(always)]
fn load(
    sym: &SymbolicSupernodalCholesky<u32>,
    (a_ptr, a_idx, a_val): (&[u32], &[u32], &[f64]),
    s: usize,
    panel: &mut [f64],
    w: &mut Workspace,
) -> At {
    let (b, e) = (sym.supernode_begin()[s] as usize, sym.supernode_end()[s] as usize);
    let (row_ptr, row_idx) = (sym.col_ptr_for_row_idx(), sym.row_idx());
    let k = e - b;
    let pattern = &row_idx[row_ptr[s] as usize..row_ptr[s + 1] as usize];
    let m = k + pattern.len();
    for i in 0..k {
        w.map[b + i] = i as u32;
    }
    for (t, &r) in pattern.iter().enumerate() {
        w.map[r as usize] = (k + t) as u32;
    }
    panel.fill(0.0);
    w.diag.clear();
    for j in 0..k {
        let c = b + j;
        let col = &mut panel[j * m..(j + 1) * m];
        for p in a_ptr[c] as usize..a_ptr[c + 1] as usize {
            col[w.map[a_idx[p] as usize] as usize] = a_val[p];
        }
        w.diag.push(col[j].abs());
    }
    At { b, e, k, m }
}

/// Subtracts descendant `du`'s update (its factored panel `dvals`) from the loaded panel `at`,
/// moves its position past the panel's rows and returns the supernode its next row belongs to.
#[inline(always)]
fn apply(
    sym: &SymbolicSupernodalCholesky<u32>,
    supernode_of: &[u32],
    du: usize,
    dvals: &[f64],
    at: At,
    panel: &mut [f64],
    w: &mut Workspace,
) -> Option<usize> {
    let (row_ptr, row_idx) = (sym.col_ptr_for_row_idx(), sym.row_idx());
    let kd = (sym.supernode_end()[du] - sym.supernode_begin()[du]) as usize;
    let dpattern = &row_idx[row_ptr[du] as usize..row_ptr[du + 1] as usize];
    let md = kd + dpattern.len();
    let p = w.pos[du] as usize;
    let rows = &dpattern[p..];
    let q = rows.iter().take_while(|&&r| (r as usize) < at.e).count();
    runs_of(rows.iter().map(|&r| w.map[r as usize]), &mut w.runs);
    subtract_update(
        panel,
        at.m,
        at.b,
        rows,
        q,
        dvals,
        md,
        kd + p,
        kd,
        &w.runs,
        &mut w.tmp,
    );
    w.pos[du] = (p + q) as u32;
    (p + q < dpattern.len()).then(|| supernode_of[dpattern[p + q] as usize] as usize)
}

/// Factorises the updated panel of `s` and returns the supernode its first row below the
/// diagonal block belongs to (where its own updates start).
#[inline(always)]
fn finish(
    sym: &SymbolicSupernodalCholesky<u32>,
    supernode_of: &[u32],
    s: usize,
    at: At,
    panel: &mut [f64],
    w: &mut Workspace,
) -> Result<Option<usize>, Failure> {
    factor_panel(panel, at.m, at.k, &w.diag, &mut w.dense).map_err(|f| match f {
        Failure::Pivot(j) => Failure::Pivot(at.b + j),
        other => other,
    })?;
    let row_ptr = sym.col_ptr_for_row_idx();
    let first = sym.row_idx()[row_ptr[s] as usize..row_ptr[s + 1] as usize].first();
    Ok(first.map(|&r| {
        w.pos[s] = 0;
        supernode_of[r as usize] as usize
    }))
}

/// `panel[rel[i], rows[j] − b] −= Σ_c L_d[off + i, c] · L_d[off + j, c]` for `i ≥ j`, `j < q`:
/// the update of a descendant `d` (`kd` columns of height `md` in `dvals`, its rows `rows` from
/// row `off` of its panel) on the panel (height `m`, first column `b`).
#[allow(clippy::too_many_arguments)] // one call site, the pieces of two panels
#[inline(always)]
fn subtract_update(
    panel: &mut [f64],
    m: usize,
    b: usize,
    rows: &[u32],
    q: usize,
    dvals: &[f64],
    md: usize,
    off: usize,
    kd: usize,
    runs: &[(u32, u32, u32)],
    tmp: &mut Vec<f64>,
) {
    let r = rows.len();
    if kd * r * q >= DENSE_UPDATE {
        // C = L_d[off.., :] · L_d[off..off + q, :]ᵀ: its top q × q block is needed on and below the
        // diagonal only, the r − q rows below in full
        let ld = MatRef::from_column_major_slice(dvals, md, kd);
        let (top, bottom) = (ld.subrows(off, q), ld.subrows(off + q, r - q));
        let first = rows[0] as usize - b;
        if runs.len() == 1 && rows[q - 1] as usize - rows[0] as usize == q - 1 {
            // the rows land on consecutive rows of the panel, and the columns on consecutive
            // columns (then the first row is the first column): subtracted in place
            count(1);
            let width = panel.len() / m;
            let target =
                MatMut::from_column_major_slice_mut(panel, m, width).submatrix_mut(first, first, r, q);
            lower_product(target, top, bottom, Accum::Add, -1.0);
            return;
        }
        count(2);
        if tmp.len() < r * q {
            tmp.resize(r * q, 0.0);
        }
        let c = MatMut::from_column_major_slice_mut(&mut tmp[..r * q], r, q);
        lower_product(c, top, bottom, Accum::Replace, 1.0);
        for j in 0..q {
            let target = &mut panel[(rows[j] as usize - b) * m..(rows[j] as usize - b + 1) * m];
            scatter_subtract(target, &tmp[j * r..(j + 1) * r], j, runs);
        }
        return;
    }
    count(0);
    tmp.clear();
    tmp.resize(r, 0.0);
    for j in 0..q {
        let acc = &mut tmp[j..r];
        acc.fill(0.0);
        for c in 0..kd {
            let col = &dvals[c * md + off..c * md + off + r];
            let f = col[j];
            for (a, &x) in acc.iter_mut().zip(&col[j..]) {
                *a += x * f;
            }
        }
        let target = &mut panel[(rows[j] as usize - b) * m..(rows[j] as usize - b + 1) * m];
        scatter_subtract(target, &tmp[..r], j, runs);
    }
}

/// `C ← α [T; B] Tᵀ` (or `C += …`) for `C` of `q` columns: its top `q × q` block on and below the
/// diagonal only (faer's triangular product), the rows below in full.
#[inline(always)]
fn lower_product(
    c: MatMut<'_, f64>,
    top: MatRef<'_, f64>,
    bottom: MatRef<'_, f64>,
    accum: Accum,
    alpha: f64,
) {
    let (c_top, c_bottom) = c.split_at_row_mut(top.nrows());
    tri::matmul(
        c_top,
        tri::BlockStructure::TriangularLower,
        accum,
        top,
        tri::BlockStructure::Rectangular,
        top.transpose(),
        tri::BlockStructure::Rectangular,
        alpha,
        Par::Seq,
    );
    matmul(c_bottom, accum, bottom, top.transpose(), alpha, Par::Seq);
}

/// `target[rel[i]] −= c[i]` for `i ≥ j`, with `rel` given as runs of consecutive rows
/// `(first i, first rel, length)`: pose blocks are consecutive rows in both panels, so each run is
/// one contiguous subtraction.
#[inline(always)]
fn scatter_subtract(target: &mut [f64], c: &[f64], j: usize, runs: &[(u32, u32, u32)]) {
    for &(i0, r0, len) in runs {
        let (i0, r0, len) = (i0 as usize, r0 as usize, len as usize);
        if i0 + len <= j {
            continue;
        }
        let skip = j.saturating_sub(i0);
        let (from, to) = (&c[i0 + skip..i0 + len], &mut target[r0 + skip..r0 + len]);
        for (t, &u) in to.iter_mut().zip(from) {
            *t -= u;
        }
    }
}

/// The runs of consecutive values in `rel`: `(index of the first, its value, length)`.
#[inline(always)]
fn runs_of(rel: impl Iterator<Item = u32>, runs: &mut Vec<(u32, u32, u32)>) {
    runs.clear();
    for (i, x) in rel.enumerate() {
        match runs.last_mut() {
            Some((_, r0, len)) if *r0 + *len == x => *len += 1,
            _ => runs.push((i as u32, x, 1)),
        }
    }
}

/// Dense Cholesky of an `m × k` panel in place (column-major): its top `k × k` block becomes `L₁₁`,
/// the rows below `A₂₁ L₁₁⁻ᵀ`. `a_diag`: `|A_jj|` of the panel's columns, for the pivot test.
#[inline(always)]
fn factor_panel(
    panel: &mut [f64],
    m: usize,
    k: usize,
    a_diag: &[f64],
    dense: &mut Option<(usize, MemBuffer)>,
) -> Result<(), Failure> {
    if k >= DENSE_PANEL {
        return factor_panel_dense(panel, m, k, a_diag, dense);
    }
    for j in 0..k {
        let (left, right) = panel.split_at_mut(j * m);
        let col = &mut right[j..m];
        for t in 0..j {
            let prev = &left[t * m + j..(t + 1) * m];
            let f = prev[0];
            if f != 0.0 {
                for (a, &x) in col.iter_mut().zip(prev) {
                    *a -= x * f;
                }
            }
        }
        let d = col[0];
        if !(d > RELATIVE_PIVOT * a_diag[j] && d.is_finite()) {
            return Err(Failure::Pivot(j));
        }
        let d = d.sqrt();
        col[0] = d;
        let inv = 1.0 / d;
        for a in &mut col[1..] {
            *a *= inv;
        }
    }
    Ok(())
}

/// [`factor_panel`] with faer's blocked dense Cholesky and triangular solve (wide panels).
fn factor_panel_dense(
    panel: &mut [f64],
    m: usize,
    k: usize,
    a_diag: &[f64],
    dense: &mut Option<(usize, MemBuffer)>,
) -> Result<(), Failure> {
    use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
    if dense.as_ref().is_none_or(|(width, _)| *width < k) {
        let req = cholesky_in_place_scratch::<f64>(k, Par::Seq, Default::default());
        *dense = Some((k, MemBuffer::try_new(req).map_err(|_| Failure::OutOfMemory)?));
    }
    let Some((_, buffer)) = dense.as_mut() else {
        return Err(Failure::OutOfMemory);
    };
    let mut node = MatMut::from_column_major_slice_mut(panel, m, k);
    let (mut top, bottom) = node.as_mut().split_at_row_mut(k);
    let res = cholesky_in_place(
        top.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(buffer),
        Default::default(),
    );
    if let Err(LltError::NonPositivePivot { index }) = res {
        return Err(Failure::Pivot(index.min(k - 1)));
    }
    for j in 0..k {
        let l = top[(j, j)];
        if !(l * l > RELATIVE_PIVOT * a_diag[j] && l.is_finite()) {
            return Err(Failure::Pivot(j));
        }
    }
    // L₂₁ = A₂₁ L₁₁⁻ᵀ, i.e. L₂₁ᵀ = L₁₁⁻¹ A₂₁ᵀ
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        top.as_ref(),
        bottom.transpose_mut(),
        Par::Seq,
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{split, NONE, SPLIT_STEPS};

    /// The split's candidates kept in order as they are expanded give the split of sorting them
    /// afresh before every deal (the plain computation), on random forests and 1–3 parts.
    #[test]
    fn the_split_is_the_one_of_sorting_every_step() {
        let mut rng = crate::geometry::testutil::Rng(11);
        let mut next = move |m: u64| rng.next_u64() % m;
        for n in [1usize, 7, 60, 400, 3000] {
            // parents after their children; a few roots
            let parent: Vec<u32> = (0..n)
                .map(|s| {
                    if s + 1 == n || next(20) == 0 {
                        NONE
                    } else {
                        (s as u64 + 1 + next((n - s - 1) as u64)) as u32
                    }
                })
                .collect();
            let work: Vec<f64> = (0..n).map(|_| (1 + next(50)) as f64).collect();
            let mut sub = work.clone();
            let mut children: Vec<Vec<u32>> = vec![Vec::new(); n];
            for s in 0..n {
                if parent[s] != NONE {
                    sub[parent[s] as usize] += sub[s];
                    children[parent[s] as usize].push(s as u32);
                }
            }
            for threads in 1..=3 {
                // the plain computation: every step sorts the candidates, deals them, expands the first
                let mut cand: Vec<u32> = (0..n as u32).filter(|&s| parent[s as usize] == NONE).collect();
                let (mut top, mut best) = (0.0f64, f64::INFINITY);
                for _ in 0..SPLIT_STEPS {
                    cand.sort_by(|&x, &y| sub[y as usize].total_cmp(&sub[x as usize]).then(x.cmp(&y)));
                    let mut load = vec![0.0f64; threads];
                    for &r in &cand {
                        let i = (0..threads).fold(0, |b, i| if load[i] < load[b] { i } else { b });
                        load[i] += sub[r as usize];
                    }
                    best = best.min(top + load.iter().copied().fold(0.0, f64::max));
                    if cand.is_empty() {
                        break;
                    }
                    let c = cand.remove(0);
                    top += work[c as usize];
                    cand.extend(&children[c as usize]);
                }
                let s = split(&parent, &work, threads);
                let total: f64 = work.iter().sum();
                assert_eq!(s.predicted, best / total, "{n} supernodes, {threads} parts");
                assert_eq!(s.parts.len(), threads);
            }
        }
    }
}
