//! PCM, pairwise consistency maximisation (Mangelson, Dominic, Eustice, Vasudevan: "Pairwise
//! consistent measurement set maximization for robust multi-robot map merging", ICRA 2018),
//! applied to the loop closures of one trajectory.
//!
//! 1. **Odometry consistency.** For a loop closure `a → b` with measurement `Z` and covariance
//!    `Σ_Z = Ω⁻¹`, the odometry chain predicts `P = X_a⁻¹ X_b`; the loop error is
//!    `e = err(Z⁻¹ P)` (g2o's edge error, [`Pose::edge_error`] with `from = I`, `to = P`) and its
//!    covariance to first order is `Σ_Z + J Σ_P Jᵀ` with `J` the between Jacobian with respect to
//!    `to`. The loop closure passes when `eᵀ Σ⁻¹ e ≤ χ²_D(confidence)`.
//! 2. **Pairwise consistency.** Loop closures `i: a → b` and `j: c → d` are consistent when the
//!    cycle `a →(odometry) c →(Z_j) d →(odometry) b`, compared with `Z_i`, passes the same test:
//!    `P = X_a⁻¹ X_c Z_j X_d⁻¹ X_b`, `e = err(Z_i⁻¹ P)`, covariance `Σ_i + J Σ_P Jᵀ`, where `Σ_P`
//!    propagates the odometry segments (correlated where they overlap) and `Σ_j`.
//! 3. **Maximum clique** of the consistency graph over the loop closures that passed 1: a greedy
//!    heuristic gives a lower bound, then an exact branch and bound with a greedy-colouring bound
//!    (Tomita's MCQ order, bit-parallel as San Segundo's BBMC), vertices in degeneracy order and
//!    pruned by core number, runs under a budget of work units; when the budget runs out the best
//!    clique found so far (at least the heuristic's) is returned and `exact` is false.
//!
//! The odometry covariance between any two poses comes in O(1) from [`crate::odometry::Chain`].
//!
//! Determinism: every result depends only on the input and the parameters; `time_budget` is
//! converted to a number of work units ([`WORK_UNITS_PER_SECOND`]), never read from a clock.

use crate::geometry::{Matrix, Pose, Vector};
use crate::graph::PoseGraph;
use crate::odometry::{adjoint, covariance_of, Chain};
use crate::{Error, Result};
use nalgebra::Cholesky;
use std::time::Instant;

/// Work units budgeted per second of `time_budget`. A unit is one 64-bit word operation of the
/// clique search; every search node costs [`NODE_WORK`] more (allocation, bookkeeping). Calibrated
/// on a shared 2-core x86-64 machine (benchmarks/pcm.py reports the measured rate); the budget, not
/// the clock, decides the result.
pub const WORK_UNITS_PER_SECOND: f64 = 5e8;
/// Work units charged per branch-and-bound node on top of its word operations.
pub const NODE_WORK: u64 = 64;

/// Most loop closures that may enter the pairwise tests (1.8·10⁹ tests, 450 MB of bit matrix).
pub const MAX_CANDIDATES: usize = 60_000;

/// PCM parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PcmParams {
    /// χ² confidence of both tests, in (0, 1). Default 0.99.
    pub confidence: f64,
    /// Budget of the maximum-clique search, in seconds (converted to work units; ≥ 0). Default 1.
    pub time_budget: f64,
}

impl Default for PcmParams {
    fn default() -> Self {
        PcmParams {
            confidence: 0.99,
            time_budget: 1.0,
        }
    }
}

/// Seconds spent per stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PcmTimings {
    /// Prefix poses, covariances, adjoints and the odometry-consistency tests.
    pub odometry: f64,
    /// Pairwise tests (the consistency graph).
    pub pairwise: f64,
    /// Heuristic and exact maximum clique.
    pub clique: f64,
    pub total: f64,
}

/// What [`select`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct PcmSelection {
    /// Edge indices of every loop closure, ascending.
    pub loop_closures: Vec<usize>,
    /// Per loop closure (same order): squared Mahalanobis distance of its loop error against the
    /// odometry (`eᵀ Σ⁻¹ e`; +∞ if the covariance is not positive definite).
    pub odometry_chi2: Vec<f64>,
    /// Per loop closure: `odometry_chi2 ≤ threshold`.
    pub odometry_consistent: Vec<bool>,
    /// Edge indices of the kept loop closures (the clique), ascending.
    pub kept: Vec<usize>,
    pub clique_size: usize,
    /// Edges of the consistency graph (consistent pairs among the odometry-consistent loop closures).
    pub consistent_pairs: usize,
    /// χ²_D(confidence).
    pub threshold: f64,
    /// The branch and bound finished within its budget (the clique is maximum).
    pub exact: bool,
    /// Work units used and allowed.
    pub work: u64,
    pub work_budget: u64,
    pub timings: PcmTimings,
}

// ------------------------------------------------------------------------------------------ χ²

/// The χ² CDF with `dof` degrees of freedom ([`crate::stats::chi2_cdf`]).
pub fn chi2_cdf(x: f64, dof: u32) -> f64 {
    crate::stats::chi2_cdf(x, f64::from(dof))
}

/// The χ² quantile with `dof` degrees of freedom at probability `p ∈ (0, 1)`
/// ([`crate::stats::chi2_quantile`]; NaN outside that range, which the parameter check refuses).
pub fn chi2_quantile(p: f64, dof: u32) -> f64 {
    crate::stats::chi2_quantile(p, f64::from(dof)).unwrap_or(f64::NAN)
}

/// One loop closure as PCM sees it.
struct Lc<P, const D: usize> {
    a: usize,
    b: usize,
    z: P,
    /// Σ_Z = Ω⁻¹ (error coordinates).
    cov: Matrix<D>,
    /// G = X_a Z X_b⁻¹ (the global correction the loop closure implies) and Ad(G⁻¹).
    g: P,
    ad_g_inv: Matrix<D>,
    /// Ad(X_b) Cov δ_Z Ad(X_b)ᵀ: the measurement's covariance moved to the global frame at b.
    cov_global: Matrix<D>,
}

impl<P: Pose<D>, const D: usize> Chain<P, D> {
    fn loop_closure(&self, graph: &PoseGraph<P, D>, k: usize) -> Result<Lc<P, D>> {
        let e = &graph.edges[k];
        let cov = covariance_of(&e.information, &|| format!("loop closure {k}"))?;
        let cov_delta = self.m_inv * cov * self.m_inv.transpose();
        let g = self.x[e.from]
            .compose(&e.measurement)
            .compose(&self.x[e.to].inverse());
        let adb = self.ad[e.to];
        Ok(Lc {
            a: e.from,
            b: e.to,
            z: e.measurement,
            cov,
            g,
            ad_g_inv: adjoint(&g.inverse(), &self.m_inv),
            cov_global: adb * cov_delta * adb.transpose(),
        })
    }

    /// Loop error of `lc` against the odometry and its covariance.
    fn odometry_error(&self, lc: &Lc<P, D>) -> (Vector<D>, Matrix<D>) {
        let p = self.x[lc.a].between(&self.x[lc.b]);
        let lin = P::linearize_edge(&P::identity(), &p, &lc.z);
        let t = lin.j_to * self.ad_inv[lc.b];
        (lin.error, lc.cov + t * self.segment(lc.a, lc.b) * t.transpose())
    }

    /// Error of `i` against the cycle through `j`, and its covariance (see the module docs).
    fn pair_error(&self, i: &Lc<P, D>, j: &Lc<P, D>) -> (Vector<D>, Matrix<D>) {
        let (a, b, c, d) = (i.a, i.b, j.a, j.b);
        // P = X_a⁻¹ X_c Z_j X_d⁻¹ X_b = X_a⁻¹ G_j X_b
        let w = j.g.compose(&self.x[b]);
        let p = self.x[a].between(&w);
        let lin = P::linearize_edge(&P::identity(), &p, &i.z);
        // δ_P = Ad(X_b⁻¹) [Ad(G_j⁻¹)(g_c − g_a) + (g_b − g_d) + Ad(X_d) δ_j]
        let ag = j.ad_g_inv;
        let x1 = self.segment(a, c);
        let y1 = self.segment(d, b);
        let mut inner = ag * x1 * ag.transpose() + y1 + j.cov_global;
        // cross-covariance of g_c − g_a and g_b − g_d over the shared odometry
        let (lo1, hi1, s1) = if a <= c { (a, c, 1.0) } else { (c, a, -1.0) };
        let (lo2, hi2, s2) = if d <= b { (d, b, 1.0) } else { (b, d, -1.0) };
        let (lo, hi) = (lo1.max(lo2), hi1.min(hi2));
        if lo < hi {
            let k = (self.s[hi] - self.s[lo]) * (s1 * s2);
            let agk = ag * k;
            inner += agk + agk.transpose();
        }
        let t = lin.j_to * self.ad_inv[b];
        (lin.error, i.cov + t * inner * t.transpose())
    }
}

/// `eᵀ Σ⁻¹ e` (+∞ when Σ is not positive definite).
fn mahalanobis2<const D: usize>(e: &Vector<D>, cov: &Matrix<D>) -> f64 {
    let sym = 0.5 * (cov + cov.transpose());
    match Cholesky::new(sym) {
        Some(c) => {
            let x = c.solve(e);
            let v = e.dot(&x);
            if v.is_nan() {
                f64::INFINITY
            } else {
                v
            }
        }
        None => f64::INFINITY,
    }
}

// ------------------------------------------------------------------------------ maximum clique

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

// ------------------------------------------------------------------------------------- select

/// Runs PCM on the loop closures of `graph` (see the module docs). Needs the odometry chain
/// `0 → 1 → … → N−1`; the poses of `graph` are not used (only the measurements).
pub fn select<P: Pose<D>, const D: usize>(
    graph: &PoseGraph<P, D>,
    params: &PcmParams,
) -> Result<PcmSelection> {
    let in_unit = params.confidence > 0.0 && params.confidence < 1.0;
    if !in_unit {
        return Err(Error::Parameter(format!(
            "PCM: confidence must be in (0, 1), got {}",
            params.confidence
        )));
    }
    let budget_ok = params.time_budget >= 0.0 && params.time_budget.is_finite();
    if !budget_ok {
        return Err(Error::Parameter(format!(
            "PCM: time_budget must be a finite number of seconds ≥ 0, got {}",
            params.time_budget
        )));
    }
    let start = Instant::now();
    let mut timings = PcmTimings::default();
    let threshold = chi2_quantile(params.confidence, D as u32);
    let loop_closures: Vec<usize> = (0..graph.edges.len())
        .filter(|&k| !graph.is_odometry(&graph.edges[k]))
        .collect();
    let chain = Chain::new(graph, "PCM")?;
    let lcs = loop_closures
        .iter()
        .map(|&k| chain.loop_closure(graph, k))
        .collect::<Result<Vec<_>>>()?;
    let odometry_chi2: Vec<f64> = lcs
        .iter()
        .map(|lc| {
            let (e, cov) = chain.odometry_error(lc);
            mahalanobis2(&e, &cov)
        })
        .collect();
    let odometry_consistent: Vec<bool> = odometry_chi2.iter().map(|&c| c <= threshold).collect();
    let cand: Vec<usize> = (0..lcs.len()).filter(|&k| odometry_consistent[k]).collect();
    if cand.len() > MAX_CANDIDATES {
        return Err(Error::Graph(format!(
            "PCM: {} loop closures pass the odometry test; the pairwise tests are quadratic (m²/2 tests, m²/8 \
             bytes) and more than {MAX_CANDIDATES} are refused",
            cand.len()
        )));
    }
    timings.odometry = start.elapsed().as_secs_f64();

    let t = Instant::now();
    let mut cg = BitGraph::new(cand.len());
    for (u, &i) in cand.iter().enumerate() {
        for (v, &j) in cand.iter().enumerate().skip(u + 1) {
            let (e, cov) = chain.pair_error(&lcs[i], &lcs[j]);
            if mahalanobis2(&e, &cov) <= threshold {
                cg.add_edge(u, v);
            }
        }
    }
    timings.pairwise = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let work_budget = (params.time_budget * WORK_UNITS_PER_SECOND) as u64;
    // The branch and bound recurses once per clique vertex: run it on a thread whose stack grows
    // with the graph (1 KiB per vertex on top of 8 MiB), so that no input can overflow a caller's stack.
    let clique = std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("pcm-clique".into())
            .stack_size((8 << 20) + cg.len() * 1024)
            .spawn_scoped(scope, || max_clique(&cg, work_budget))
            .map_err(|e| Error::Graph(format!("PCM: cannot start the clique search: {e}")))?
            .join()
            .map_err(|_| Error::Graph("PCM: the clique search failed".into()))
    })?;
    timings.clique = t.elapsed().as_secs_f64();
    let mut kept: Vec<usize> = clique.vertices.iter().map(|&u| loop_closures[cand[u]]).collect();
    kept.sort_unstable();
    timings.total = start.elapsed().as_secs_f64();
    Ok(PcmSelection {
        loop_closures,
        odometry_chi2,
        odometry_consistent,
        clique_size: kept.len(),
        kept,
        consistent_pairs: cg.num_edges(),
        threshold,
        exact: clique.exact,
        work: clique.work,
        work_budget,
        timings,
    })
}

// --------------------------------------------------------------------------- registry methods

use crate::graph::AnyGraph;
use crate::methods::{MethodDoc, Outcome, ParamDoc, Params, Value};
use crate::solve::IterationInfo;

/// PCM's own parameters, as registry documentation.
pub fn param_docs() -> Vec<ParamDoc> {
    vec![
        ParamDoc {
            name: "confidence",
            unit: "probability in (0, 1)",
            default: "0.99",
            help: "χ² confidence of the odometry and pairwise consistency tests (threshold χ²_d, d = 3 or 6)",
        },
        ParamDoc {
            name: "time_budget",
            unit: "s",
            default: "1.0",
            help:
                "budget of the maximum-clique search, as 5e8 work units per second (deterministic); when it \
                   runs out the best clique found is kept",
        },
    ]
}

const REFERENCE: &str =
    "Mangelson, Dominic, Eustice, Vasudevan: Pairwise consistent measurement set maximization \
                         for robust multi-robot map merging, ICRA 2018";

/// The registry entries PCM adds, given the methods registered before it: `pcm` (selection, then
/// `l2` on odometry + the kept loop closures) and `pcm+gnc` when a `gnc` method is registered.
pub fn method_docs(registered: &[MethodDoc]) -> Vec<MethodDoc> {
    let inner_params = |name: &str| {
        registered
            .iter()
            .find(|m| m.name == name)
            .map(|m| m.params.clone())
    };
    let mut out = Vec::new();
    if let Some(l2) = inner_params("l2") {
        let mut params = param_docs();
        params.extend(l2);
        out.push(MethodDoc {
            name: "pcm",
            summary: "pairwise consistency maximisation: odometry and pairwise χ² consistency tests, maximum \
                      clique of the consistency graph, then least squares on odometry + the kept loop closures",
            reference: REFERENCE,
            verdict: "the loop closure is in the maximum consistent clique (rejected: weight 0)",
            params,
        });
    }
    if let Some(gnc) = inner_params("gnc") {
        let own: Vec<&str> = param_docs().iter().map(|p| p.name).collect();
        let mut params = param_docs();
        for p in gnc {
            if !own.contains(&p.name) {
                params.push(p);
            } else if let Some(name) = renamed("gnc", p.name) {
                params.push(ParamDoc { name, ..p });
            }
        }
        out.push(MethodDoc {
            name: "pcm+gnc",
            summary: "PCM's selection, then gnc on odometry + the kept loop closures",
            reference: REFERENCE,
            verdict: "in the clique and accepted by gnc (rejected by PCM: weight 0)",
            params,
        });
    }
    out
}

/// The name under which an inner method's parameter appears when PCM has one of the same name
/// (gnc's `confidence` becomes `gnc_confidence` in `pcm+gnc`).
fn renamed(inner: &str, name: &str) -> Option<&'static str> {
    match (inner, name) {
        ("gnc", "confidence") => Some("gnc_confidence"),
        ("gnc", "time_budget") => Some("gnc_time_budget"),
        _ => None,
    }
}

/// The method run after the selection: `pcm` → `l2`, `pcm+X` → `X`.
fn inner_method(name: &str) -> Result<&str> {
    match name {
        "pcm" => Ok("l2"),
        _ => name
            .strip_prefix("pcm+")
            .ok_or_else(|| Error::Parameter(format!("{name:?} is not a PCM method"))),
    }
}

fn without_rejected<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, keep: &[bool]) -> PoseGraph<P, D> {
    let mut sub = g.clone();
    sub.edges = g.edges_where(keep);
    sub
}

/// Runs a PCM method (`pcm`, `pcm+gnc`) with resolved parameters: [`select`], then the inner method
/// on odometry + the kept loop closures from the graph's current poses. Rejected loop closures get
/// weight and basis 0 and are not accepted; the selection's time is added to the report's `setup`
/// and `total`.
pub fn run(
    graph: &AnyGraph,
    params: Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    let inner = inner_method(params.method)?;
    let pcm = PcmParams {
        confidence: params.float("confidence")?,
        time_budget: params.float("time_budget")?,
    };
    let own: Vec<&str> = param_docs().iter().map(|p| p.name).collect();
    // the inner method's parameters, under their own names
    let original = |n: &str| {
        own.iter()
            .copied()
            .find(|o| renamed(inner, o) == Some(n))
            .unwrap_or(n)
            .to_string()
    };
    let rest: Vec<(String, Value)> = params
        .values
        .iter()
        .filter(|(n, _)| !own.contains(n))
        .map(|(n, v)| (original(n), v.clone()))
        .collect();
    let (selection, keep, sub) = match graph {
        AnyGraph::Planar(g) => {
            let s = select(g, &pcm)?;
            let keep = kept_mask(g, &s);
            let sub = AnyGraph::Planar(without_rejected(g, &keep));
            (s, keep, sub)
        }
        AnyGraph::Spatial(g) => {
            let s = select(g, &pcm)?;
            let keep = kept_mask(g, &s);
            let sub = AnyGraph::Spatial(without_rejected(g, &keep));
            (s, keep, sub)
        }
    };
    let mut out = crate::methods::run(&sub, inner, &rest, progress)?;
    let n = keep.len();
    let (mut weights, mut basis, mut accepted) = (vec![0.0; n], vec![0.0; n], vec![false; n]);
    let mut k_sub = 0;
    for k in 0..n {
        if keep[k] {
            weights[k] = out.weights[k_sub];
            basis[k] = out.basis[k_sub];
            accepted[k] = out.accepted[k_sub];
            k_sub += 1;
        }
    }
    out.graph = match (graph, out.graph) {
        (AnyGraph::Planar(g), AnyGraph::Planar(s)) => {
            let mut full = g.clone();
            full.poses = s.poses;
            AnyGraph::Planar(full)
        }
        (AnyGraph::Spatial(g), AnyGraph::Spatial(s)) => {
            let mut full = g.clone();
            full.poses = s.poses;
            AnyGraph::Spatial(full)
        }
        _ => {
            return Err(Error::Graph(
                "PCM: the inner method changed the graph's dimension".into(),
            ))
        }
    };
    out.report.timings.setup += selection.timings.total;
    out.report.timings.total += selection.timings.total;
    let mut values: Vec<(&'static str, Value)> = vec![
        ("confidence", Value::Float(pcm.confidence)),
        ("time_budget", Value::Float(pcm.time_budget)),
    ];
    values.extend(
        out.params
            .values
            .into_iter()
            .map(|(n, v)| (renamed(inner, n).filter(|_| own.contains(&n)).unwrap_or(n), v)),
    );
    out.params = Params {
        method: params.method,
        values,
    };
    out.weights = weights;
    out.basis = basis;
    out.accepted = accepted;
    Ok(out)
}

/// Per edge: odometry or a kept loop closure.
fn kept_mask<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, s: &PcmSelection) -> Vec<bool> {
    let mut keep = vec![true; g.edges.len()];
    for &k in &s.loop_closures {
        keep[k] = false;
    }
    for &k in &s.kept {
        keep[k] = true;
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::testutil::Rng;
    use crate::geometry::{SE2, SE3};
    use crate::graph::Edge;

    #[test]
    fn chi2_quantiles_match_tables() {
        // NIST/SEMATECH e-Handbook, upper critical values of the χ² distribution
        for (p, k, want) in [
            (0.99, 3, 11.345),
            (0.99, 6, 16.812),
            (0.95, 3, 7.815),
            (0.95, 6, 12.592),
            (0.999, 3, 16.266),
            (0.5, 2, 1.386),
            (0.9, 1, 2.706),
        ] {
            let q = chi2_quantile(p, k);
            assert!((q - want).abs() < 1e-3, "χ²({p}, {k}) = {q}, want {want}");
        }
        // closed forms: k = 2: 1 − e^{−x/2}; k = 4: 1 − e^{−x/2}(1 + x/2)
        for x in [0.1, 1.0, 5.0, 30.0] {
            let h = (-x / 2.0f64).exp();
            assert!((chi2_cdf(x, 2) - (1.0 - h)).abs() < 1e-14, "{x}");
            assert!(
                (chi2_cdf(x, 4) - (1.0 - h * (1.0 + x / 2.0))).abs() < 1e-14,
                "{x}"
            );
        }
    }

    fn random_tangent<const D: usize>(rng: &mut Rng, scale: f64) -> Vector<D> {
        let mut v = Vector::<D>::zeros();
        for k in 0..D {
            v[k] = rng.uniform(-scale, scale);
        }
        v
    }

    fn random_information<const D: usize>(rng: &mut Rng) -> Matrix<D> {
        let mut a = Matrix::<D>::zeros();
        for r in 0..D {
            for c in 0..D {
                a[(r, c)] = rng.uniform(-1.0, 1.0);
            }
        }
        a * a.transpose() * 20.0 + Matrix::<D>::identity() * 50.0
    }

    /// A chain of `n` poses with noisy odometry and the given loop closures (measurements exact
    /// with respect to the composed odometry, perturbed by `wrong` on the listed edges).
    fn chain_graph<P: Pose<D>, const D: usize>(
        n: usize,
        lcs: &[(usize, usize)],
        seed: u64,
        lc_noise: f64,
    ) -> PoseGraph<P, D> {
        let mut rng = Rng(seed);
        let mut g = PoseGraph::<P, D>::new();
        g.ids = (0..n as i64).collect();
        let mut x = vec![P::identity()];
        for k in 1..n {
            let mut step = random_tangent::<D>(&mut rng, 0.3);
            step[0] += 1.0;
            let z = P::exp(&step);
            x.push(x[k - 1].compose(&z));
            g.edges.push(Edge {
                from: k - 1,
                to: k,
                measurement: z,
                information: random_information(&mut rng),
            });
        }
        for &(a, b) in lcs {
            let noise = P::exp(&random_tangent::<D>(&mut rng, lc_noise));
            g.edges.push(Edge {
                from: a,
                to: b,
                measurement: x[a].between(&x[b]).compose(&noise),
                information: random_information(&mut rng),
            });
        }
        g.poses = x;
        g
    }

    /// The analytic covariance of the pair error equals the one from numeric derivatives of the
    /// error with respect to every measurement's right perturbation (odometry and both loop closures).
    fn pair_covariance_matches_numeric<P: Pose<D>, const D: usize>() {
        let n = 9;
        // endpoint orders: disjoint, nested, overlapping, reversed directions, shared endpoints
        let cases = [
            ((1, 4), (5, 8)),
            ((1, 7), (3, 5)),
            ((2, 6), (4, 8)),
            ((6, 1), (3, 8)),
            ((7, 2), (8, 0)),
            ((2, 5), (2, 5)),
            ((0, 8), (8, 3)),
        ];
        for (case, &(li, lj)) in cases.iter().enumerate() {
            let g = chain_graph::<P, D>(n, &[li, lj], 11 + case as u64, 0.2);
            let ki = n - 1;
            let kj = n;
            let eval = |g: &PoseGraph<P, D>| {
                let chain = Chain::new(g, "PCM").unwrap();
                let i = chain.loop_closure(g, ki).unwrap();
                let j = chain.loop_closure(g, kj).unwrap();
                (chain.pair_error(&i, &j), chain.odometry_error(&i))
            };
            let ((e0, cov), (o0, ocov)) = eval(&g);
            let m_inv = Chain::new(&g, "PCM").unwrap().m_inv;
            let h = 1e-6;
            let mut numeric = g.edges[ki].information.try_inverse().unwrap();
            let mut onumeric = numeric;
            for k in 0..g.edges.len() {
                if k == ki {
                    continue;
                }
                let mut jac = Matrix::<D>::zeros();
                let mut ojac = Matrix::<D>::zeros();
                for c in 0..D {
                    let mut d = Vector::<D>::zeros();
                    d[c] = h;
                    let mut gp = g.clone();
                    gp.edges[k].measurement = g.edges[k].measurement.retract(&d);
                    let mut gm = g.clone();
                    gm.edges[k].measurement = g.edges[k].measurement.retract(&(-d));
                    let ((ep, _), (op, _)) = eval(&gp);
                    let ((em, _), (om, _)) = eval(&gm);
                    jac.set_column(c, &(P::error_difference(&ep, &em) / (2.0 * h)));
                    ojac.set_column(c, &(P::error_difference(&op, &om) / (2.0 * h)));
                }
                let cov_delta = m_inv * g.edges[k].information.try_inverse().unwrap() * m_inv.transpose();
                numeric += jac * cov_delta * jac.transpose();
                onumeric += ojac * cov_delta * ojac.transpose();
            }
            let scale = cov.abs().max();
            assert!(
                (cov - numeric).abs().max() < 1e-6 * scale.max(1.0),
                "{} case {case}: analytic\n{cov}\nnumeric\n{numeric}",
                P::NAME
            );
            assert!(
                (ocov - onumeric).abs().max() < 1e-6 * ocov.abs().max().max(1.0),
                "{} case {case} (odometry): analytic\n{ocov}\nnumeric\n{onumeric}",
                P::NAME
            );
            assert!(e0.norm() > 0.0 && o0.norm() > 0.0);
        }
    }

    #[test]
    fn pair_covariance_matches_numeric_2d() {
        pair_covariance_matches_numeric::<SE2, 3>();
    }

    #[test]
    fn pair_covariance_matches_numeric_3d() {
        pair_covariance_matches_numeric::<SE3, 6>();
    }

    /// The prefix-sum covariance of a composed chain equals the one from numeric derivatives.
    fn chain_covariance_matches_numeric<P: Pose<D>, const D: usize>() {
        let n = 7;
        let g = chain_graph::<P, D>(n, &[], 5, 0.0);
        let chain = Chain::new(&g, "PCM").unwrap();
        let m_inv = chain.m_inv;
        for (p, q) in [(0, 6), (2, 5), (5, 1), (3, 4)] {
            let rel = |g: &PoseGraph<P, D>| {
                let c = Chain::new(g, "PCM").unwrap();
                c.x[p].between(&c.x[q])
            };
            let c0 = rel(&g);
            let mut numeric = Matrix::<D>::zeros();
            let h = 1e-6;
            for k in 0..n - 1 {
                let mut jac = Matrix::<D>::zeros();
                for c in 0..D {
                    let mut d = Vector::<D>::zeros();
                    d[c] = h;
                    let mut gp = g.clone();
                    gp.edges[k].measurement = g.edges[k].measurement.retract(&d);
                    let mut gm = g.clone();
                    gm.edges[k].measurement = g.edges[k].measurement.retract(&(-d));
                    // right perturbation of the composed pose: log(C₀⁻¹ C)
                    let dp = c0.between(&rel(&gp)).log();
                    let dm = c0.between(&rel(&gm)).log();
                    jac.set_column(c, &((dp - dm) / (2.0 * h)));
                }
                let cov_delta = m_inv * g.edges[k].information.try_inverse().unwrap() * m_inv.transpose();
                numeric += jac * cov_delta * jac.transpose();
            }
            let b = chain.ad_inv[q];
            let analytic = b * chain.segment(p, q) * b.transpose();
            assert!(
                (analytic - numeric).abs().max() < 1e-6 * numeric.abs().max(),
                "{} {p}→{q}:\n{analytic}\n{numeric}",
                P::NAME
            );
        }
    }

    #[test]
    fn chain_covariance_matches_numeric_2d_3d() {
        chain_covariance_matches_numeric::<SE2, 3>();
        chain_covariance_matches_numeric::<SE3, 6>();
    }

    /// Sets the information of the first `n` edges (the odometry) to `info`·I.
    fn stiff<P: Pose<D>, const D: usize>(g: &mut PoseGraph<P, D>, n: usize, info: f64) {
        for e in g.edges.iter_mut().take(n) {
            e.information = Matrix::<D>::identity() * info;
        }
    }

    fn consistent_pair_passes_inconsistent_fails<P: Pose<D>, const D: usize>() {
        // small noise: consistent; one loop closure off by 3 m: inconsistent with the other
        let mut g = chain_graph::<P, D>(30, &[(3, 20), (6, 25)], 3, 0.001);
        stiff(&mut g, 29, 1e5);
        let sel = select(&g, &PcmParams::default()).unwrap();
        assert_eq!(sel.kept, vec![29, 30], "{}", P::NAME);
        assert!(sel.odometry_consistent.iter().all(|&c| c));
        assert_eq!(sel.consistent_pairs, 1);
        assert!(sel.exact);
        let mut off = Vector::<D>::zeros();
        off[0] = 3.0;
        g.edges[30].measurement = g.edges[30].measurement.compose(&P::exp(&off));
        let chain = Chain::new(&g, "PCM").unwrap();
        let i = chain.loop_closure(&g, 29).unwrap();
        let j = chain.loop_closure(&g, 30).unwrap();
        let (e, cov) = chain.pair_error(&i, &j);
        assert!(mahalanobis2(&e, &cov) > chi2_quantile(0.99, D as u32) * 10.0);
        let (e, cov) = chain.pair_error(&j, &i);
        assert!(mahalanobis2(&e, &cov) > chi2_quantile(0.99, D as u32) * 10.0);
        let sel = select(&g, &PcmParams::default()).unwrap();
        assert!(!sel.odometry_consistent[1] && sel.odometry_consistent[0]);
        assert_eq!(sel.kept, vec![29]);
        assert_eq!(sel.consistent_pairs, 0);
    }

    #[test]
    fn consistent_pair_passes_inconsistent_fails_2d_3d() {
        consistent_pair_passes_inconsistent_fails::<SE2, 3>();
        consistent_pair_passes_inconsistent_fails::<SE3, 6>();
    }

    /// Inliers and a group of mutually consistent outliers (one shared wrong global correction T,
    /// as a wrongly recognised place) that pass the odometry test only because one odometry step
    /// is very uncertain: the pairwise tests separate them and the larger consistent set wins.
    fn larger_consistent_set_wins<P: Pose<D>, const D: usize>() {
        let mut lcs: Vec<(usize, usize)> = (0..8).map(|k| (2 + k, 30 + k)).collect();
        lcs.extend((0..5).map(|k| (3 + k, 31 + k)));
        let mut g = chain_graph::<P, D>(50, &lcs, 9, 0.0);
        stiff(&mut g, 49, 1e4);
        g.edges[20].information = Matrix::<D>::identity() * 1e-2;
        let mut off = Vector::<D>::zeros();
        off[0] = 3.0;
        off[1] = 1.5;
        let t = P::exp(&off);
        for k in 49 + 8..49 + 13 {
            let (a, b) = (g.edges[k].from, g.edges[k].to);
            g.edges[k].measurement = g.poses[a].inverse().compose(&t).compose(&g.poses[b]);
        }
        let sel = select(&g, &PcmParams::default()).unwrap();
        assert!(sel.odometry_consistent.iter().all(|&c| c), "{}", P::NAME);
        assert_eq!(sel.kept, (49..57).collect::<Vec<_>>(), "{}", P::NAME);
        assert_eq!(sel.consistent_pairs, 8 * 7 / 2 + 5 * 4 / 2);
        assert!(sel.exact);
    }

    #[test]
    fn larger_consistent_set_wins_2d_3d() {
        larger_consistent_set_wins::<SE2, 3>();
        larger_consistent_set_wins::<SE3, 6>();
    }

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

    #[test]
    fn select_is_deterministic_and_checks_input() {
        let lcs: Vec<(usize, usize)> = (0..20).map(|k| (k, 25 + k)).collect();
        let mut g = chain_graph::<SE3, 6>(50, &lcs, 4, 0.001);
        stiff(&mut g, 49, 1e5);
        let mut off = Vector::<6>::zeros();
        off[2] = 5.0;
        for k in [52, 55, 60] {
            g.edges[k].measurement = g.edges[k].measurement.compose(&SE3::exp(&off));
        }
        let a = select(&g, &PcmParams::default()).unwrap();
        let b = select(&g, &PcmParams::default()).unwrap();
        assert_eq!(
            (&a.kept, &a.odometry_chi2, a.exact, a.work),
            (&b.kept, &b.odometry_chi2, b.exact, b.work)
        );
        assert_eq!(a.kept.len(), 17);
        assert!(!a.kept.contains(&52) && !a.kept.contains(&55) && !a.kept.contains(&60));
        for bad in [0.0, 1.0, f64::NAN, -0.5] {
            let p = PcmParams {
                confidence: bad,
                ..PcmParams::default()
            };
            assert!(matches!(select(&g, &p), Err(Error::Parameter(_))));
        }
        let p = PcmParams {
            time_budget: f64::INFINITY,
            ..PcmParams::default()
        };
        assert!(matches!(select(&g, &p), Err(Error::Parameter(_))));
        // a broken chain is an error naming the gap
        let mut broken = g.clone();
        broken.edges.remove(10);
        let err = select(&broken, &PcmParams::default()).unwrap_err().to_string();
        assert!(
            err.contains("odometry chain") && err.contains("vertex 10 to vertex 11"),
            "{err}"
        );
        // no loop closures, no poses
        let plain = chain_graph::<SE2, 3>(5, &[], 1, 0.0);
        let s = select(&plain, &PcmParams::default()).unwrap();
        assert!(s.kept.is_empty() && s.exact);
        let s = select(&PoseGraph::<SE2, 3>::new(), &PcmParams::default()).unwrap();
        assert!(s.kept.is_empty());
    }

    fn pcm_params(method: &'static str) -> Params {
        let mut values = vec![
            ("confidence", Value::Float(0.99)),
            ("time_budget", Value::Float(1.0)),
        ];
        for p in crate::methods::solver_params() {
            let v = match p.default {
                "true" | "false" => Value::Bool(p.default == "true"),
                d if p.unit == "count" => Value::Int(d.parse().unwrap()),
                d => d.parse::<f64>().map_or(Value::Str(d.to_string()), Value::Float),
            };
            values.push((p.name, v));
        }
        Params { method, values }
    }

    /// `pcm` = selection + l2 on the kept set: the outlier gets weight 0, the rest are the l2 solve of
    /// the graph without it.
    #[test]
    fn pcm_method_solves_the_kept_set() {
        let lcs: Vec<(usize, usize)> = (0..10).map(|k| (k, 25 + k)).collect();
        let mut g = chain_graph::<SE2, 3>(40, &lcs, 6, 0.001);
        stiff(&mut g, 39, 1e5);
        let mut off = Vector::<3>::zeros();
        off[0] = 5.0;
        g.edges[42].measurement = g.edges[42].measurement.compose(&SE2::exp(&off));
        let any = AnyGraph::Planar(g.clone());
        let out = run(&any, pcm_params("pcm"), &mut |_| true).unwrap();
        assert!(!out.accepted[42] && out.weights[42] == 0.0 && out.basis[42] == 0.0);
        assert_eq!(out.accepted.iter().filter(|&&a| !a).count(), 1);
        assert_eq!(out.params.method, "pcm");
        assert_eq!(out.params.values[0], ("confidence", Value::Float(0.99)));
        let mut clean = g.clone();
        clean.edges.remove(42);
        let l2 = crate::methods::run(&AnyGraph::Planar(clean), "l2", &[], &mut |_| true).unwrap();
        match (&out.graph, &l2.graph) {
            (AnyGraph::Planar(a), AnyGraph::Planar(b)) => {
                assert_eq!(a.poses, b.poses);
                assert_eq!(a.edges.len(), g.edges.len());
            }
            _ => panic!("dimension"),
        }
        assert!(matches!(
            run(&any, pcm_params("l2"), &mut |_| true),
            Err(Error::Parameter(_))
        ));
        let mut registered: Vec<MethodDoc> = crate::methods::registry()
            .into_iter()
            .filter(|m| !m.name.starts_with("pcm") && m.name != "gnc")
            .collect();
        let docs = method_docs(&registered);
        assert_eq!(docs[0].name, "pcm");
        assert_eq!(docs[0].params.len(), 2 + crate::methods::solver_params().len());
        assert_eq!(docs.len(), 1, "no pcm+gnc without gnc");
        // with a gnc that has its own `confidence`: pcm+gnc exposes it as gnc_confidence
        let mut gnc_params = vec![ParamDoc {
            name: "confidence",
            unit: "probability",
            default: "0.99",
            help: "gnc's",
        }];
        gnc_params.extend(crate::methods::solver_params());
        registered.push(MethodDoc {
            name: "gnc",
            summary: "",
            reference: "",
            verdict: "",
            params: gnc_params,
        });
        let docs = method_docs(&registered);
        assert_eq!(docs[1].name, "pcm+gnc");
        let names: Vec<&str> = docs[1].params.iter().map(|p| p.name).collect();
        assert_eq!(&names[..3], &["confidence", "time_budget", "gnc_confidence"]);
        assert_eq!(names.iter().filter(|n| **n == "confidence").count(), 1);
    }
}
