//! The maximum-clique search of PCM: a greedy heuristic for a lower bound, then an exact branch
//! and bound with a greedy-colouring bound under a budget of work units (see [`super`]).

use super::NODE_WORK;

/// An undirected graph as adjacency bit rows.
#[derive(Clone, Debug, PartialEq)]
pub struct BitGraph {
    n: usize,
    words: usize,
    adj: Vec<u64>,
}

impl BitGraph {
    pub fn new(n: usize) -> Self {
        let words = n.div_ceil(64);
        BitGraph {
            n,
            words,
            adj: vec![0; n * words],
        }
    }
    pub fn len(&self) -> usize {
        self.n
    }
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    pub fn add_edge(&mut self, u: usize, v: usize) {
        if u == v || u >= self.n || v >= self.n {
            return;
        }
        self.adj[u * self.words + v / 64] |= 1 << (v % 64);
        self.adj[v * self.words + u / 64] |= 1 << (u % 64);
    }
    /// The adjacency rows, each `⌈n / 64⌉` words (bit `v` of row `u`: the edge `u`–`v`), to be
    /// filled apart (e.g. one set of rows per thread) and then made symmetric by
    /// [`BitGraph::mirror_upper`].
    pub(super) fn rows_mut(&mut self) -> impl Iterator<Item = &mut [u64]> {
        // (a graph without vertices has no rows; chunks_mut refuses a zero size)
        self.adj.chunks_mut(self.words.max(1))
    }
    /// Adds the edge `v`–`u` for every bit `v > u` of row `u`: rows filled above the diagonal
    /// only become the symmetric graph [`BitGraph::add_edge`] would have built.
    pub(super) fn mirror_upper(&mut self) {
        let mut above = Vec::new();
        for u in 0..self.n {
            above.clear();
            above.extend(bits(self.row(u)).filter(|&v| v > u));
            for &v in &above {
                self.adj[v * self.words + u / 64] |= 1 << (u % 64);
            }
        }
    }
    pub fn has_edge(&self, u: usize, v: usize) -> bool {
        u < self.n && v < self.n && self.adj[u * self.words + v / 64] >> (v % 64) & 1 == 1
    }
    fn row(&self, v: usize) -> &[u64] {
        &self.adj[v * self.words..(v + 1) * self.words]
    }
    pub fn degree(&self, v: usize) -> usize {
        self.row(v).iter().map(|w| w.count_ones() as usize).sum()
    }
    pub fn num_edges(&self) -> usize {
        (0..self.n).map(|v| self.degree(v)).sum::<usize>() / 2
    }
    /// True when every pair of `vs` is adjacent.
    pub fn is_clique(&self, vs: &[usize]) -> bool {
        vs.iter()
            .enumerate()
            .all(|(k, &u)| vs[k + 1..].iter().all(|&v| self.has_edge(u, v)))
    }
}

fn bits(set: &[u64]) -> impl Iterator<Item = usize> + '_ {
    set.iter().enumerate().flat_map(|(w, &word)| {
        let mut x = word;
        std::iter::from_fn(move || {
            if x == 0 {
                return None;
            }
            let b = x.trailing_zeros() as usize;
            x &= x - 1;
            Some(w * 64 + b)
        })
    })
}

/// The lowest set bit at or after word `*cursor` (which moves to its word).
fn first_bit(set: &[u64], cursor: &mut usize) -> Option<usize> {
    while *cursor < set.len() {
        let w = set[*cursor];
        if w != 0 {
            return Some(*cursor * 64 + w.trailing_zeros() as usize);
        }
        *cursor += 1;
    }
    None
}

fn count(set: &[u64]) -> usize {
    set.iter().map(|w| w.count_ones() as usize).sum()
}

/// Core numbers and a degeneracy (smallest-last) elimination order (Batagelj & Zaversnik 2003).
fn cores(g: &BitGraph) -> (Vec<usize>, Vec<usize>) {
    let n = g.n;
    let mut deg: Vec<usize> = (0..n).map(|v| g.degree(v)).collect();
    let maxd = deg.iter().copied().max().unwrap_or(0);
    let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); maxd + 1];
    // reverse so that popping yields the lowest index first
    for v in (0..n).rev() {
        buckets[deg[v]].push(v);
    }
    let mut removed = vec![false; n];
    let mut core = vec![0; n];
    let mut order = Vec::with_capacity(n);
    let mut d = 0;
    while order.len() < n {
        d = d.min(maxd);
        while buckets[d].is_empty() {
            d += 1;
        }
        let Some(v) = buckets[d].pop() else { break };
        if removed[v] || deg[v] != d {
            continue; // stale entry
        }
        removed[v] = true;
        core[v] = d;
        order.push(v);
        for u in bits(g.row(v)) {
            if !removed[u] && deg[u] > d {
                deg[u] -= 1;
                buckets[deg[u]].push(u);
            }
        }
        d = d.saturating_sub(1);
    }
    (core, order)
}

/// The result of [`max_clique`].
#[derive(Clone, Debug, PartialEq)]
pub struct Clique {
    /// Vertices, ascending.
    pub vertices: Vec<usize>,
    /// The search finished: the clique is maximum.
    pub exact: bool,
    pub work: u64,
}

struct Search<'g> {
    g: &'g BitGraph,
    best: Vec<usize>,
    work: u64,
    budget: u64,
    out_of_budget: bool,
}

impl Search<'_> {
    /// Tomita's MCQ step on candidate set `p` (bits of the reordered graph): greedy colouring,
    /// then branch from the highest colour down, pruning when `|r| + colour ≤ |best|`.
    fn expand(&mut self, r: &mut Vec<usize>, p: &mut [u64]) {
        let words = self.g.words;
        self.work += NODE_WORK;
        let mut order: Vec<(usize, usize)> = Vec::new();
        {
            let mut u = p.to_vec();
            let mut q = vec![0u64; words];
            let mut colour = 0;
            while u.iter().any(|&w| w != 0) {
                colour += 1;
                q.copy_from_slice(&u);
                let mut cursor = 0;
                while let Some(v) = first_bit(&q, &mut cursor) {
                    q[v / 64] &= !(1 << (v % 64));
                    u[v / 64] &= !(1 << (v % 64));
                    for (qw, nw) in q.iter_mut().zip(self.g.row(v)) {
                        *qw &= !nw;
                    }
                    order.push((v, colour));
                    self.work += words as u64 + 4;
                }
            }
        }
        if self.work > self.budget {
            self.out_of_budget = true;
            return;
        }
        let mut next = vec![0u64; words];
        while let Some((v, colour)) = order.pop() {
            if r.len() + colour <= self.best.len() {
                return;
            }
            r.push(v);
            for ((nw, pw), gw) in next.iter_mut().zip(p.iter()).zip(self.g.row(v)) {
                *nw = pw & gw;
            }
            self.work += words as u64;
            if next.iter().all(|&w| w == 0) {
                if r.len() > self.best.len() {
                    self.best = r.clone();
                }
            } else {
                let mut sub = next.clone();
                self.expand(r, &mut sub);
            }
            r.pop();
            if self.out_of_budget {
                return;
            }
            p[v / 64] &= !(1 << (v % 64));
        }
    }
}

/// Maximum clique of `g` with at most `budget` work units (word operations) of search after a greedy
/// heuristic. Deterministic. Worst case exponential (the problem is NP-hard); the budget bounds it.
pub fn max_clique(g: &BitGraph, budget: u64) -> Clique {
    let n = g.n;
    if n == 0 {
        return Clique {
            vertices: Vec::new(),
            exact: true,
            work: 0,
        };
    }
    let (core, elimination) = cores(g);
    // vertices by decreasing core number (the last eliminated first)
    let dense_first: Vec<usize> = elimination.iter().rev().copied().collect();
    let mut work: u64 = 0;

    // Greedy heuristic (after Rossi et al.'s degree/core-ordered greedy): from each start vertex in
    // decreasing core order, repeatedly add the candidate of highest core number. It gets at most a
    // tenth of the budget, but always one start.
    let mut best: Vec<usize> = vec![dense_first[0]];
    let heuristic_cap = budget / 10;
    let mut cand = vec![0u64; g.words];
    for (started, &v) in dense_first.iter().enumerate() {
        if core[v] < best.len() || (started > 0 && work > heuristic_cap) {
            break;
        }
        cand.copy_from_slice(g.row(v));
        let mut clique = vec![v];
        loop {
            let mut pick: Option<usize> = None;
            for u in bits(&cand) {
                if pick.is_none_or(|p| core[u] > core[p]) {
                    pick = Some(u);
                }
            }
            work += g.words as u64 + count(&cand) as u64;
            let Some(u) = pick else { break };
            clique.push(u);
            for (cw, gw) in cand.iter_mut().zip(g.row(u)) {
                *cw &= gw;
            }
        }
        if clique.len() > best.len() {
            best = clique;
        }
    }

    // Exact search for a clique larger than `best`, among vertices whose core number allows it.
    let keep: Vec<usize> = dense_first
        .iter()
        .copied()
        .filter(|&v| core[v] >= best.len())
        .collect();
    let mut exact = true;
    if !keep.is_empty() {
        let mut sub = BitGraph::new(keep.len());
        let mut pos = vec![usize::MAX; n];
        for (k, &v) in keep.iter().enumerate() {
            pos[v] = k;
        }
        for (k, &v) in keep.iter().enumerate() {
            for u in bits(g.row(v)) {
                if pos[u] != usize::MAX && pos[u] > k {
                    sub.add_edge(k, pos[u]);
                }
            }
        }
        work += (keep.len() * g.words) as u64;
        let mut search = Search {
            g: &sub,
            best: vec![0; best.len()], // only its length matters until something larger is found
            work,
            budget,
            out_of_budget: false,
        };
        let mut p = vec![u64::MAX; sub.words];
        if !sub.n.is_multiple_of(64) {
            if let Some(last) = p.last_mut() {
                *last = (1u64 << (sub.n % 64)) - 1;
            }
        }
        let mut r = Vec::new();
        search.expand(&mut r, &mut p);
        work = search.work;
        exact = !search.out_of_budget;
        if search.best.len() > best.len() {
            best = search.best.iter().map(|&k| keep[k]).collect();
        }
    }
    best.sort_unstable();
    Clique {
        vertices: best,
        exact,
        work,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::testutil::Rng;

    fn random_graph(n: usize, density: f64, rng: &mut Rng) -> BitGraph {
        let mut g = BitGraph::new(n);
        for u in 0..n {
            for v in u + 1..n {
                if rng.uniform(0.0, 1.0) < density {
                    g.add_edge(u, v);
                }
            }
        }
        g
    }

    fn brute_force(g: &BitGraph) -> usize {
        let n = g.len();
        let mut best = 0;
        for mask in 0u32..(1 << n) {
            let vs: Vec<usize> = (0..n).filter(|&v| mask >> v & 1 == 1).collect();
            if vs.len() > best && g.is_clique(&vs) {
                best = vs.len();
            }
        }
        best
    }

    #[test]
    fn max_clique_matches_brute_force() {
        let mut rng = Rng(2024);
        for trial in 0..300 {
            let n = 1 + trial % 14;
            let density = [0.2, 0.5, 0.8, 0.95][trial % 4];
            let g = random_graph(n, density, &mut rng);
            let c = max_clique(&g, u64::MAX);
            assert!(c.exact);
            assert!(g.is_clique(&c.vertices), "trial {trial}");
            assert_eq!(
                c.vertices.len(),
                brute_force(&g),
                "trial {trial}, n {n}, density {density}"
            );
        }
    }

    #[test]
    fn max_clique_small_hand_made() {
        // two triangles sharing a vertex, and a 4-clique {5, 6, 7, 8} with a pendant
        let mut g = BitGraph::new(10);
        for (u, v) in [(0, 1), (1, 2), (0, 2), (2, 3), (3, 4), (2, 4)] {
            g.add_edge(u, v);
        }
        for (u, v) in [(5, 6), (5, 7), (5, 8), (6, 7), (6, 8), (7, 8), (8, 9)] {
            g.add_edge(u, v);
        }
        assert_eq!(max_clique(&g, u64::MAX).vertices, vec![5, 6, 7, 8]);
        assert_eq!(max_clique(&BitGraph::new(3), u64::MAX).vertices.len(), 1);
        assert!(max_clique(&BitGraph::new(0), u64::MAX).vertices.is_empty());
        // a 70-vertex complete graph crosses a word boundary
        let mut k = BitGraph::new(70);
        for u in 0..70 {
            for v in u + 1..70 {
                k.add_edge(u, v);
            }
        }
        assert_eq!(max_clique(&k, u64::MAX).vertices, (0..70).collect::<Vec<_>>());
    }

    #[test]
    fn budget_fallback_is_a_valid_deterministic_clique() {
        let mut rng = Rng(77);
        let g = random_graph(300, 0.9, &mut rng);
        let exact_small = max_clique(&random_graph(40, 0.5, &mut Rng(1)), u64::MAX);
        assert!(exact_small.exact);
        let a = max_clique(&g, 20_000);
        let b = max_clique(&g, 20_000);
        assert_eq!(a, b);
        assert!(!a.exact);
        assert!(g.is_clique(&a.vertices));
        assert!(a.vertices.len() >= 10, "{}", a.vertices.len());
        // zero budget: the heuristic's clique
        let z = max_clique(&g, 0);
        assert!(!z.exact && g.is_clique(&z.vertices) && !z.vertices.is_empty());
        // more budget never gives a smaller clique
        let more = max_clique(&g, 2_000_000);
        assert!(more.vertices.len() >= a.vertices.len());
    }
}
