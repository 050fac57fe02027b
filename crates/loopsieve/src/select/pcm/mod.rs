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
//!
//! Files: `consistency.rs` (the odometry and pairwise tests), `clique.rs` (the maximum-clique
//! search), this file (parameters and [`select`]). The `pcm` and `pcm+X` methods that run a
//! back-end on the selection are pipelines ([`crate::pipeline`]).

mod clique;
mod consistency;

pub use clique::{max_clique, BitGraph, Clique};

use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::odometry::Chain;
use crate::solve::linear::threads;
use crate::stats::chi2_quantile;
use crate::{Error, Result};
use consistency::mahalanobis2;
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

crate::typed_params! {
    /// PCM's parameters.
    pub struct PcmParams {
        /// χ² confidence of the odometry and pairwise consistency tests (threshold χ²_d, d = 3 or 6)
        confidence: f64 = "0.99", unit "probability in (0, 1)", range crate::params::Range::open(0.0, 1.0),
        /// budget of the maximum-clique search, as 5e8 work units per second (deterministic); when it runs out the best clique found is kept
        time_budget: f64 = "1.0", unit "s", range crate::params::Range::NonNegative,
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
    /// Per edge: not a loop closure, or in the clique.
    pub keep: Vec<bool>,
}

impl super::Selected for PcmSelection {
    fn keep(&self) -> &[bool] {
        &self.keep
    }
}

/// PCM as a [`super::Selector`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pcm(pub PcmParams);

impl<P: Pose<D>, const D: usize> super::Selector<P, D> for Pcm {
    type Selection = PcmSelection;
    fn select(&self, g: &PoseGraph<P, D>) -> Result<PcmSelection> {
        select(g, &self.0)
    }
}

/// Pairwise tests from which they are shared among the threads ([`threads`]): below, starting
/// threads costs more than the tests (≈ 0.2 µs each in 2D).
const PARALLEL_PAIRS: usize = 50_000;

/// The consistency graph over the candidates `cand` (indices into `lcs`): an edge where the pair
/// passes the test at `threshold`. Rows go round-robin to `workers` threads (row `u` holds the
/// `len − u − 1` tests with the later candidates: round-robin balances the triangle), each test is
/// the same arithmetic whichever thread runs it, and a bit is set the same way in any order: the
/// graph is the same for every `workers`.
fn consistency_graph<P: Pose<D>, const D: usize>(
    chain: &Chain<P, D>,
    lcs: &[consistency::Lc<P, D>],
    cand: &[usize],
    threshold: f64,
    workers: usize,
) -> BitGraph {
    let n = cand.len();
    let mut cg = BitGraph::new(n);
    let fill = |u: usize, row: &mut [u64]| {
        let i = cand[u];
        for (v, &j) in cand.iter().enumerate().skip(u + 1) {
            let (e, cov) = chain.pair_error(&lcs[i], &lcs[j]);
            if mahalanobis2(&e, &cov) <= threshold {
                row[v / 64] |= 1 << (v % 64);
            }
        }
    };
    let workers = workers.clamp(1, n.max(1));
    if workers == 1 {
        for (u, row) in cg.rows_mut().enumerate().take(n) {
            fill(u, row);
        }
    } else {
        let mut shares: Vec<Vec<(usize, &mut [u64])>> = (0..workers).map(|_| Vec::new()).collect();
        for (u, row) in cg.rows_mut().enumerate().take(n) {
            shares[u % workers].push((u, row));
        }
        let fill = &fill;
        std::thread::scope(|s| {
            for share in shares {
                s.spawn(move || {
                    for (u, row) in share {
                        fill(u, row);
                    }
                });
            }
        });
    }
    cg.mirror_upper();
    cg
}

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
    let threshold = chi2_quantile(params.confidence, D as f64).unwrap_or(f64::NAN);
    let loop_closures = graph.loop_closures();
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
    let pairs = cand.len() * cand.len().saturating_sub(1) / 2;
    let workers = if pairs >= PARALLEL_PAIRS { threads() } else { 1 };
    let cg = consistency_graph(&chain, &lcs, &cand, threshold, workers);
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
    let keep = super::keep_mask(graph, |k| kept.binary_search(&k).is_ok());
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
        keep,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::testutil::Rng;
    use crate::geometry::{Matrix, Vector};
    use crate::geometry::{SE2, SE3};
    use crate::graph::Edge;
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
    pub(crate) fn chain_graph<P: Pose<D>, const D: usize>(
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
            g.edges.push(Edge::new(k - 1, k, z, random_information(&mut rng)));
        }
        for &(a, b) in lcs {
            let noise = P::exp(&random_tangent::<D>(&mut rng, lc_noise));
            g.edges.push(Edge::new(
                a,
                b,
                x[a].between(&x[b]).compose(&noise),
                random_information(&mut rng),
            ));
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
    pub(crate) fn stiff<P: Pose<D>, const D: usize>(g: &mut PoseGraph<P, D>, n: usize, info: f64) {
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
        assert!(mahalanobis2(&e, &cov) > chi2_quantile(0.99, D as f64).unwrap() * 10.0);
        let (e, cov) = chain.pair_error(&j, &i);
        assert!(mahalanobis2(&e, &cov) > chi2_quantile(0.99, D as f64).unwrap() * 10.0);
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

    /// The consistency graph filled by rows on several threads is the one the pairwise tests
    /// give one pair at a time (2D and 3D; a mix of consistent and inconsistent pairs; sizes that
    /// are and are not multiples of 64 and of the thread count).
    fn threads_build_the_same_consistency_graph<P: Pose<D>, const D: usize>() {
        for (n_lc, seed) in [(67usize, 3u64), (130, 5)] {
            let lcs: Vec<(usize, usize)> = (0..n_lc).map(|k| (k, 150 + k)).collect();
            let mut g = chain_graph::<P, D>(300, &lcs, seed, 0.05);
            let mut off = Vector::<D>::zeros();
            off[0] = 3.0;
            for k in (0..n_lc).step_by(5) {
                let e = &mut g.edges[299 + k];
                e.measurement = e.measurement.compose(&P::exp(&off));
            }
            let chain = Chain::new(&g, "PCM").unwrap();
            let ks = g.loop_closures();
            let lcs: Vec<_> = ks.iter().map(|&k| chain.loop_closure(&g, k).unwrap()).collect();
            let threshold = chi2_quantile(0.99, D as f64).unwrap();
            let cand: Vec<usize> = (0..lcs.len()).filter(|k| k % 7 != 3).collect();
            let mut plain = BitGraph::new(cand.len());
            for (u, &i) in cand.iter().enumerate() {
                for (v, &j) in cand.iter().enumerate().skip(u + 1) {
                    let (e, cov) = chain.pair_error(&lcs[i], &lcs[j]);
                    if mahalanobis2(&e, &cov) <= threshold {
                        plain.add_edge(u, v);
                    }
                }
            }
            let edges = plain.num_edges();
            let pairs = cand.len() * (cand.len() - 1) / 2;
            assert!(edges > 0 && edges < pairs, "{}: {edges} of {pairs}", P::NAME);
            for workers in [1, 2, 3, 8] {
                assert_eq!(
                    consistency_graph(&chain, &lcs, &cand, threshold, workers),
                    plain,
                    "{} with {workers} threads",
                    P::NAME
                );
            }
        }
        let chain = Chain::new(&chain_graph::<P, D>(5, &[], 1, 0.0), "PCM").unwrap();
        assert!(consistency_graph(&chain, &[], &[], 1.0, 2).is_empty());
    }

    /// `mahalanobis2` is `eᵀ Σ⁻¹ e` of the symmetrised Σ, and +∞ where Σ is not positive definite.
    fn mahalanobis_matches_the_inverse<const D: usize>() {
        let mut rng = Rng(7);
        for case in 0..200 {
            let a = Matrix::<D>::from_fn(|_, _| rng.uniform(-1.0, 1.0));
            let e = Vector::<D>::from_fn(|_, _| rng.uniform(-10.0, 10.0));
            let spd = a * a.transpose() + Matrix::<D>::identity() * 1e-3;
            // an asymmetric rounding on top (the pair covariances are symmetric to rounding only)
            let mut cov = spd;
            cov[(D - 1, 0)] += 1e-9;
            let sym = 0.5 * (cov + cov.transpose());
            let want = e.dot(&(sym.try_inverse().unwrap() * e));
            let got = mahalanobis2(&e, &cov);
            assert!((got - want).abs() <= 1e-8 * want, "case {case}: {got} vs {want}");
            let mut bad = spd;
            bad[(case % D, case % D)] = -1.0 - bad[(case % D, case % D)];
            let bad = 0.5 * (bad + bad.transpose());
            if bad.cholesky().is_none() {
                assert_eq!(mahalanobis2(&e, &bad), f64::INFINITY);
            }
        }
        let mut nan = Matrix::<D>::identity();
        nan[(0, 0)] = f64::NAN;
        assert_eq!(mahalanobis2(&Vector::<D>::zeros(), &nan), f64::INFINITY);
    }

    #[test]
    fn mahalanobis_matches_the_inverse_2d_3d() {
        mahalanobis_matches_the_inverse::<3>();
        mahalanobis_matches_the_inverse::<6>();
    }

    #[test]
    fn threads_build_the_same_consistency_graph_2d_3d() {
        threads_build_the_same_consistency_graph::<SE2, 3>();
        threads_build_the_same_consistency_graph::<SE3, 6>();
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
}
