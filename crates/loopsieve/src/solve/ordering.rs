//! Fill-reducing orderings of the block graph (one node per pose or scalar block): AMD, a
//! nested dissection by breadth-first level sets, and the choice between them by the
//! multiply-adds of the factorisation each one gives.
//!
//! AMD is the better ordering of most pose graphs (a trajectory with loop closures: long
//! chains, few wide separators). On mesh-like graphs — sphere2500's rings of poses, each tied to
//! the next — a nested dissection, which eliminates each half before the ring between them,
//! needs fewer (sphere2500: 3.3e8 against AMD's 4.0e8 multiply-adds). The dissection is computed
//! only where AMD's factorisation is expensive for the graph's size ([`DISSECT_ABOVE`]) and kept
//! where it is cheaper ([`KEEP_BELOW`]); the counts are the block factor's (a symbolic
//! factorisation on the block graph, |L| / block² entries), far cheaper than a scalar analysis.

use super::linear::FactorError;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd::FlopCount;
use faer::sparse::SymbolicSparseColMatRef;

/// Parts of at most this many blocks are ordered by AMD instead of being dissected further.
const LEAF: usize = 64;

/// Graphs below this many blocks are ordered by AMD alone (a dissection saves nothing there).
const DISSECT_FROM: usize = 512;

/// A dissection is tried when AMD's factorisation needs at least this many multiply-adds per
/// block-graph entry (block or coupled pair). Computing it costs about one AMD and some 15
/// breadth-first passes over the graph (city10000: ~7 ms), which one factorisation repays only
/// above ~10⁴ per entry at a 20 % saving; below are the trajectory-like graphs where AMD's
/// order is the better one anyway (every bundled 2D graph, garage: 60–3,000 per entry), above
/// the meshes (sphere2500: 5·10⁴, torus3d: 10⁵).
const DISSECT_ABOVE: f64 = 1e4;

/// A dissection is kept when its factorisation needs at most this fraction of AMD's
/// multiply-adds (below, AMD: the counts ignore the supernodes' padding).
const KEEP_BELOW: f64 = 0.9;

/// The fill-reducing block order (position → block) for `nb` blocks of `sizes` coupled by
/// `pairs` (strictly upper `(row, column)`, sorted by `(column, row)`, no duplicates): AMD, or a
/// nested dissection where that needs fewer multiply-adds ([`KEEP_BELOW`]).
pub(super) fn fill_reducing(
    nb: usize,
    sizes: &[usize],
    pairs: &[(usize, usize)],
) -> Result<Vec<usize>, FactorError> {
    let (amd, counts) = block_amd_counted(nb, pairs)?;
    if nb < DISSECT_FROM {
        return Ok(amd);
    }
    // AMD's own counts bound the block count from above (`amd_bound`): below the threshold, the
    // block elimination that would confirm it is skipped (the same choice, a trajectory's analysis
    // ~5 % cheaper)
    let limit = DISSECT_ABOVE * (nb + pairs.len()) as f64;
    if amd_bound(nb, sizes, &counts) < limit {
        return Ok(amd);
    }
    let graph = Adjacency::new(nb, pairs);
    let f_amd = block_flops(&graph, sizes, &amd, f64::INFINITY);
    if f_amd < limit {
        return Ok(amd);
    }
    let nd = dissection(&graph)?;
    let f_nd = block_flops(&graph, sizes, &nd, KEEP_BELOW * f_amd);
    Ok(if f_nd <= KEEP_BELOW * f_amd { nd } else { amd })
}

/// An upper bound of [`block_flops`] of AMD's order from AMD's counts on the unit-block graph:
/// with `r_j` the blocks below block column `j`, AMD counts `Σ r_j` (`n_div`) and
/// `(Σ r_j² + Σ r_j) / 2` (`n_mult_subs_ldl`), each a slight upper bound (SuiteSparse AMD's
/// documentation of its statistics), so `Σ (1 + r_j)² ≤ nb + n_div + 2 n_mult_subs_ldl`;
/// a column of `b ≤ s` scalar columns with `below ≤ s r_j` rows counts `Σ_i (b − i + below)² ≤
/// s³ (1 + r_j)²`, `s` the largest block.
fn amd_bound(nb: usize, sizes: &[usize], counts: &FlopCount) -> f64 {
    let s = sizes.iter().copied().max().unwrap_or(1) as f64;
    s.powi(3) * (nb as f64 + counts.n_div + 2.0 * counts.n_mult_subs_ldl)
}

/// Multiply-adds of the Cholesky factorisation of `nb` blocks of one column coupled by `pairs`
/// (either order, duplicates and diagonal pairs allowed) in AMD's order, bounded from AMD's own
/// counts ([`amd_bound`]): what a structure would cost, without its symbolic analysis.
pub(crate) fn estimated_flops(nb: usize, pairs: Vec<(usize, usize)>) -> Result<f64, FactorError> {
    let starts: Vec<usize> = (0..=nb).collect();
    let pattern = super::linear::BlockPattern::new(&starts, pairs);
    let pairs: Vec<(usize, usize)> = (pattern.pairs.iter())
        .map(|&(a, b)| (a as usize, b as usize))
        .collect();
    let (_, counts) = block_amd_counted(nb, &pairs)?;
    Ok(amd_bound(nb, &[1], &counts))
}

/// AMD on the block graph given by its strictly upper pairs sorted by (column, row); returns
/// the block order (position → block).
fn block_amd(nb: usize, pairs: &[(usize, usize)]) -> Result<Vec<usize>, FactorError> {
    Ok(block_amd_counted(nb, pairs)?.0)
}

/// [`block_amd`] and AMD's operation counts of its order.
fn block_amd_counted(nb: usize, pairs: &[(usize, usize)]) -> Result<(Vec<usize>, FlopCount), FactorError> {
    let mut col_ptr = vec![0usize; nb + 1];
    let mut row_idx = Vec::with_capacity(pairs.len());
    for &(r, c) in pairs {
        col_ptr[c + 1] += 1;
        row_idx.push(r);
    }
    for c in 0..nb {
        col_ptr[c + 1] += col_ptr[c];
    }
    let block_pattern = SymbolicSparseColMatRef::new_checked(nb, nb, &col_ptr, None, &row_idx);
    let mut fwd = vec![0usize; nb];
    let mut inv = vec![0usize; nb];
    let mut mem = MemBuffer::try_new(faer::sparse::linalg::amd::order_scratch::<usize>(
        nb,
        row_idx.len(),
    ))
    .map_err(|_| FactorError::OutOfMemory)?;
    let counts = faer::sparse::linalg::amd::order(
        &mut fwd,
        &mut inv,
        block_pattern,
        Default::default(),
        MemStack::new(&mut mem),
    )
    .map_err(|_| FactorError::OutOfMemory)?;
    Ok((fwd, counts))
}

/// The symmetric adjacency of the block graph (no self loops), compressed.
struct Adjacency {
    ptr: Vec<usize>,
    idx: Vec<usize>,
}

impl Adjacency {
    fn new(nb: usize, pairs: &[(usize, usize)]) -> Adjacency {
        let mut ptr = vec![0usize; nb + 1];
        for &(r, c) in pairs {
            ptr[r + 1] += 1;
            ptr[c + 1] += 1;
        }
        for v in 0..nb {
            ptr[v + 1] += ptr[v];
        }
        let mut next = ptr.clone();
        let mut idx = vec![0usize; ptr[nb]];
        for &(r, c) in pairs {
            idx[next[r]] = c;
            next[r] += 1;
            idx[next[c]] = r;
            next[c] += 1;
        }
        Adjacency { ptr, idx }
    }

    fn len(&self) -> usize {
        self.ptr.len() - 1
    }

    fn neighbours(&self, v: usize) -> &[usize] {
        &self.idx[self.ptr[v]..self.ptr[v + 1]]
    }
}

/// Multiply-adds of the Cholesky factorisation in block order `order` (Σ over scalar columns of
/// the squared column count, as [`super::linear`]'s estimate, without supernode padding): a
/// symbolic factorisation on the block graph, each column's structure the union of its own
/// later neighbours and its elimination-tree children's; ∞ as soon as the count passes `cap`.
fn block_flops(g: &Adjacency, sizes: &[usize], order: &[usize], cap: f64) -> f64 {
    let nb = g.len();
    let mut pos = vec![0usize; nb];
    for (k, &b) in order.iter().enumerate() {
        pos[b] = k;
    }
    let mut mark = vec![usize::MAX; nb];
    let mut structure: Vec<Vec<usize>> = vec![Vec::new(); nb];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); nb];
    let mut flops = 0.0;
    for j in 0..nb {
        mark[j] = j;
        let mut rows = Vec::new();
        for &v in g.neighbours(order[j]) {
            let p = pos[v];
            if p > j && mark[p] != j {
                mark[p] = j;
                rows.push(p);
            }
        }
        for c in std::mem::take(&mut children[j]) {
            for &p in &std::mem::take(&mut structure[c]) {
                if p > j && mark[p] != j {
                    mark[p] = j;
                    rows.push(p);
                }
            }
        }
        let below: usize = rows.iter().map(|&p| sizes[order[p]]).sum();
        let b = sizes[order[j]];
        flops += (0..b)
            .map(|i| {
                let c = (b - i + below) as f64;
                c * c
            })
            .sum::<f64>();
        if flops > cap {
            return f64::INFINITY;
        }
        if let Some(&parent) = rows.iter().min() {
            children[parent].push(j);
        }
        structure[j] = rows;
    }
    flops
}

/// Nested dissection by level sets (George's automatic nested dissection): a part is split by
/// the smallest breadth-first level near its middle, seen from a pseudo-peripheral block, each
/// side ordered before the separator; parts of at most [`LEAF`] blocks by AMD.
fn dissection(g: &Adjacency) -> Result<Vec<usize>, FactorError> {
    let nb = g.len();
    let mut order = Vec::with_capacity(nb);
    // part[v]: the part v belongs to while it is being split
    let mut part = vec![0usize; nb];
    let mut level = vec![usize::MAX; nb];
    let mut local = vec![0usize; nb];
    let mut next_part = 1;
    let mut stack: Vec<Task> = vec![Task::Split((0..nb).collect())];
    while let Some(task) = stack.pop() {
        let nodes = match task {
            Task::Emit(nodes) => {
                order.extend(leaf_order(g, &nodes, &mut part, &mut next_part, &mut local)?);
                continue;
            }
            Task::Split(nodes) => nodes,
        };
        if nodes.len() <= LEAF {
            order.extend(leaf_order(g, &nodes, &mut part, &mut next_part, &mut local)?);
            continue;
        }
        let id = relabel(&nodes, &mut part, &mut next_part);
        // components first: each dissected on its own
        let first = bfs(g, nodes[0], id, &part, &mut level);
        if first.len() < nodes.len() {
            let rest: Vec<usize> = nodes
                .iter()
                .copied()
                .filter(|&v| level[v] == usize::MAX)
                .collect();
            for &v in &first {
                level[v] = usize::MAX;
            }
            // the stack runs last-in first-out: the first component is ordered first
            stack.push(Task::Split(rest));
            stack.push(Task::Split(first));
            continue;
        }
        // a pseudo-peripheral start: the farthest block, twice
        let mut reached = first;
        for _ in 0..2 {
            let far = *reached.last().unwrap();
            for &v in &reached {
                level[v] = usize::MAX;
            }
            reached = bfs(g, far, id, &part, &mut level);
        }
        let depth = level[*reached.last().unwrap()];
        let mut counts = vec![0usize; depth + 1];
        for &v in &reached {
            counts[level[v]] += 1;
        }
        let half = nodes.len() as f64 / 2.0;
        let mut below = 0usize;
        let mut best: Option<(usize, usize)> = None;
        for l in 1..depth {
            below += counts[l - 1];
            let b = below as f64;
            if (0.6 * half..=1.4 * half).contains(&b) && best.is_none_or(|(size, _)| counts[l] < size) {
                best = Some((counts[l], l));
            }
        }
        let Some((_, cut)) = best else {
            for &v in &reached {
                level[v] = usize::MAX;
            }
            order.extend(leaf_order(g, &nodes, &mut part, &mut next_part, &mut local)?);
            continue;
        };
        // the separator: level `cut`'s blocks with a neighbour beyond it
        let (mut a, mut b, mut sep) = (Vec::new(), Vec::new(), Vec::new());
        for &v in &reached {
            let l = level[v];
            if l < cut {
                a.push(v);
            } else if l > cut {
                b.push(v);
            } else if g
                .neighbours(v)
                .iter()
                .any(|&u| part[u] == id && level[u] == cut + 1)
            {
                sep.push(v);
            } else {
                a.push(v);
            }
        }
        for &v in &reached {
            level[v] = usize::MAX;
        }
        // ordered: a, then b, then the separator (pushed in reverse)
        stack.push(Task::Emit(sep));
        stack.push(Task::Split(b));
        stack.push(Task::Split(a));
    }
    debug_assert_eq!(order.len(), nb);
    Ok(order)
}

enum Task {
    /// Dissect these blocks.
    Split(Vec<usize>),
    /// Order these blocks (a separator) by AMD, without dissecting them.
    Emit(Vec<usize>),
}

/// Gives `nodes` a fresh part id.
fn relabel(nodes: &[usize], part: &mut [usize], next_part: &mut usize) -> usize {
    let id = *next_part;
    *next_part += 1;
    for &v in nodes {
        part[v] = id;
    }
    id
}

/// Breadth-first search from `start` within part `id`; sets `level` of the blocks reached
/// (which must be `usize::MAX` before) and returns them in the order reached.
fn bfs(g: &Adjacency, start: usize, id: usize, part: &[usize], level: &mut [usize]) -> Vec<usize> {
    let mut queue = vec![start];
    level[start] = 0;
    let mut head = 0;
    while head < queue.len() {
        let v = queue[head];
        head += 1;
        for &u in g.neighbours(v) {
            if part[u] == id && level[u] == usize::MAX {
                level[u] = level[v] + 1;
                queue.push(u);
            }
        }
    }
    queue
}

/// AMD on the subgraph `nodes` induces; returns them in that order (`local`: scratch of one
/// entry per block, its entries at `nodes` overwritten).
fn leaf_order(
    g: &Adjacency,
    nodes: &[usize],
    part: &mut [usize],
    next_part: &mut usize,
    local: &mut [usize],
) -> Result<Vec<usize>, FactorError> {
    if nodes.len() <= 2 {
        return Ok(nodes.to_vec());
    }
    let id = relabel(nodes, part, next_part);
    for (i, &v) in nodes.iter().enumerate() {
        local[v] = i;
    }
    let mut pairs = Vec::new();
    for (i, &v) in nodes.iter().enumerate() {
        for &u in g.neighbours(v) {
            if part[u] == id && i < local[u] {
                pairs.push((i, local[u]));
            }
        }
    }
    pairs.sort_unstable_by_key(|&(r, c)| (c, r));
    Ok(block_amd(nodes.len(), &pairs)?
        .into_iter()
        .map(|i| nodes[i])
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::solve::testutil::grid_pairs as grid;

    /// Dense reference: eliminate in `order` on an explicit adjacency matrix.
    fn dense_flops(nb: usize, sizes: &[usize], pairs: &[(usize, usize)], order: &[usize]) -> f64 {
        let mut adj = vec![vec![false; nb]; nb];
        for &(a, b) in pairs {
            adj[a][b] = true;
            adj[b][a] = true;
        }
        let mut done = vec![false; nb];
        let mut flops = 0.0;
        for &v in order {
            done[v] = true;
            let nbrs: Vec<usize> = (0..nb).filter(|&u| !done[u] && adj[v][u]).collect();
            let below: usize = nbrs.iter().map(|&u| sizes[u]).sum();
            for i in 0..sizes[v] {
                let c = (sizes[v] - i + below) as f64;
                flops += c * c;
            }
            for &a in &nbrs {
                for &b in &nbrs {
                    if a != b {
                        adj[a][b] = true;
                    }
                }
            }
        }
        flops
    }

    /// The estimate of a structure's cost takes its pairs in any order, with duplicates and
    /// diagonal pairs, bounds the elimination count of AMD's order from above, and grows with
    /// the fill: random long-range pairs on a chain (false loop closures) cost far more than
    /// the same number of short ones.
    #[test]
    fn estimated_flops_bound_the_elimination_and_follow_the_fill() {
        let n = 1000;
        let chain: Vec<(usize, usize)> = (0..n - 1).map(|v| (v + 1, v)).collect();
        let mut rng = crate::geometry::testutil::Rng(3);
        let mut far = chain.clone();
        let mut near = chain.clone();
        for k in 0..300 {
            let mut pick = || (rng.next_u64() % n as u64) as usize;
            far.push((pick(), pick()));
            near.push(((k * 3) % (n - 5), (k * 3) % (n - 5) + 4));
        }
        // duplicates and diagonal pairs change nothing
        let mut noisy = far.clone();
        noisy.extend(far.iter().take(50).map(|&(a, b)| (b, a)));
        noisy.push((7, 7));
        let est = |p: &[(usize, usize)]| estimated_flops(n, p.to_vec()).unwrap();
        assert_eq!(est(&noisy), est(&far));
        for pairs in [&chain, &near, &far] {
            let canonical =
                crate::solve::linear::BlockPattern::new(&(0..=n).collect::<Vec<_>>(), pairs.to_vec());
            let upper: Vec<(usize, usize)> = (canonical.pairs.iter())
                .map(|&(a, b)| (a as usize, b as usize))
                .collect();
            let g = Adjacency::new(n, &upper);
            let amd = block_amd(n, &upper).unwrap();
            let exact = block_flops(&g, &vec![1; n], &amd, f64::INFINITY);
            assert!(est(pairs) >= exact, "{} < {exact}", est(pairs));
        }
        assert!(
            est(&far) > 10.0 * est(&near),
            "far {} near {}",
            est(&far),
            est(&near)
        );
        assert!(
            est(&near) < 3.0 * est(&chain),
            "near {} chain {}",
            est(&near),
            est(&chain)
        );
    }

    /// AMD's counts bound the block elimination's count of AMD's order from above (the skip in
    /// `fill_reducing` makes the choice it would make), on grids, random graphs and chains with
    /// loop closures, with blocks of 1, 3 and 6 columns.
    #[test]
    fn amd_bound_is_above_the_block_count() {
        let mut rng = crate::geometry::testutil::Rng(7);
        let mut next = move |m: usize| (rng.next_u64() % m as u64) as usize;
        let mut cases: Vec<(usize, Vec<(usize, usize)>)> = vec![(35, grid(7, 5)), (600, grid(30, 20))];
        for (nb, extra) in [(200, 40), (800, 300), (1500, 20)] {
            let mut pairs: Vec<(usize, usize)> = (1..nb).map(|b| (b - 1, b)).collect();
            for _ in 0..extra {
                let (a, b) = (next(nb), next(nb));
                if a != b {
                    pairs.push((a.min(b), a.max(b)));
                }
            }
            cases.push((nb, pairs));
        }
        for (nb, mut pairs) in cases {
            pairs.sort_unstable_by_key(|&(r, c)| (c, r));
            pairs.dedup();
            let g = Adjacency::new(nb, &pairs);
            let (order, counts) = block_amd_counted(nb, &pairs).unwrap();
            for sizes in [
                vec![3; nb],
                vec![6; nb],
                (0..nb).map(|b| [1, 3, 6][b % 3]).collect(),
            ] {
                let exact = block_flops(&g, &sizes, &order, f64::INFINITY);
                let bound = amd_bound(nb, &sizes, &counts);
                assert!(exact <= bound, "{nb} blocks: {exact} > {bound}");
            }
            // with unit blocks, AMD's count itself: a slight upper bound (SuiteSparse AMD's
            // documentation: mass elimination combined with the approximate degrees)
            let ones = vec![1; nb];
            let (exact, bound) = (
                block_flops(&g, &ones, &order, f64::INFINITY),
                amd_bound(nb, &ones, &counts),
            );
            assert!(
                exact <= bound && bound <= 1.1 * exact,
                "{nb} blocks: {exact} vs {bound}"
            );
        }
    }

    #[test]
    fn block_flops_is_the_elimination_count() {
        let pairs = grid(7, 5);
        let nb = 35;
        let sizes: Vec<usize> = (0..nb).map(|b| 1 + b % 3).collect();
        let g = Adjacency::new(nb, &pairs);
        for order in [
            (0..nb).collect::<Vec<_>>(),
            (0..nb).rev().collect(),
            block_amd(nb, &pairs).unwrap(),
            dissection(&g).unwrap(),
        ] {
            let ours = block_flops(&g, &sizes, &order, f64::INFINITY);
            assert_eq!(ours, dense_flops(nb, &sizes, &pairs, &order));
        }
    }

    #[test]
    fn dissection_is_a_permutation_and_is_kept_on_a_mesh() {
        // two components, one of them a mesh of 6-dimensional blocks (a 3D pose graph's rings):
        // every block exactly once, and the dissection kept, for fewer multiply-adds
        let (w, h) = (100, 100);
        let mut pairs = grid(w, h);
        let nb = w * h + 3;
        pairs.extend([(nb - 3, nb - 2), (nb - 2, nb - 1)]);
        pairs.sort_unstable_by_key(|&(r, c)| (c, r));
        let g = Adjacency::new(nb, &pairs);
        let nd = dissection(&g).unwrap();
        let mut seen = nd.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..nb).collect::<Vec<_>>());
        let sizes = vec![6; nb];
        let amd = block_amd(nb, &pairs).unwrap();
        let f_amd = block_flops(&g, &sizes, &amd, f64::INFINITY);
        let f_nd = block_flops(&g, &sizes, &nd, f64::INFINITY);
        assert!(
            f_nd <= KEEP_BELOW * f_amd,
            "dissection {f_nd:.3e} vs AMD {f_amd:.3e}"
        );
        assert_eq!(fill_reducing(nb, &sizes, &pairs).unwrap(), nd);
        // a trajectory: a chain of 2,000 poses with a loop closure every 50 — AMD's order, no
        // dissection tried
        let n = 2000;
        let mut pairs: Vec<(usize, usize)> = (0..n - 1).map(|v| (v, v + 1)).collect();
        pairs.extend((0..n - 100).step_by(50).map(|v| (v, v + 97)));
        pairs.sort_unstable_by_key(|&(r, c)| (c, r));
        let sizes = vec![3; n];
        let g = Adjacency::new(n, &pairs);
        let amd = block_amd(n, &pairs).unwrap();
        assert!(block_flops(&g, &sizes, &amd, f64::INFINITY) < DISSECT_ABOVE * (n + pairs.len()) as f64);
        assert_eq!(fill_reducing(n, &sizes, &pairs).unwrap(), amd);
    }
}
