//! The predicted objective-function-change (OFC) test of CPS's stage A and of OFCC.
//!
//! For a loop closure `i` between poses `a` and `b`, at the optimum `x*` of the current system
//! (odometry plus the loop closures accepted so far),
//!
//! `Δf_i = e_iᵀ (J_i Σ_ab J_iᵀ + Ω_i⁻¹)⁻¹ e_i`,
//!
//! with `e_i` the loop closure's error, `J_i = [J_a J_b]` its Jacobian, `Σ_ab` the joint marginal
//! covariance of `(x_a, x_b)` (`H⁻¹` of the current system, `H = JᵀΩJ` with our cost
//! `Σ eᵀΩe`) and `Ω_i` its information. `J_i Σ_ab J_iᵀ` is computed with `d` sparse solves
//! `H y_c = v_c`, `v_c` row `c` of `J_i` placed at the columns of `a` and `b`, so no dense inverse
//! and no covariance recovery beyond those columns.
//!
//! **Reduced systems.** A cluster's test only involves the poses its loop closures touch: the odometry
//! between two consecutive touched poses is composed into one relative measurement with its
//! propagated covariance ([`crate::odometry::Chain::composed`]), poses before the first touched one
//! are fixed at dead reckoning (they carry no other constraint, and the test is invariant to the
//! gauge) and poses after the last touched one only dangle. For a linear-Gaussian chain the reduced
//! system has exactly the marginal of the full one; on poses it agrees to first order in the
//! odometry noise (tests compare the two on small graphs).

use crate::geometry::{Matrix, Pose, Vector};
use crate::graph::{Edge, PoseGraph};
use crate::odometry::Chain;
use crate::solve::{Linearization, Problem};
use crate::stats::chi2_cdf;
use crate::{Error, Result};
use nalgebra::Cholesky;

/// A system to test loop closures on: its poses (the first anchored), their initial values, its
/// edges and which edges are always active (odometry).
pub(crate) struct System<P, const D: usize> {
    pub ids: Vec<i64>,
    pub initial: Vec<P>,
    pub edges: Vec<Edge<P, D>>,
    pub always: Vec<bool>,
}

impl<P: Pose<D>, const D: usize> System<P, D> {
    /// The reduced system of the loop closures `lcs` (edge indices of `graph`): one node per
    /// touched pose (ascending; the first anchored), composed odometry between consecutive nodes
    /// (edges `0..n−1`), then the loop closures (edge `n − 1 + i` is `lcs[i]`). Initial poses are
    /// dead reckoning.
    pub fn reduced(graph: &PoseGraph<P, D>, chain: &Chain<P, D>, lcs: &[usize]) -> Result<Self> {
        let mut nodes: Vec<usize> = lcs
            .iter()
            .flat_map(|&k| [graph.edges[k].from, graph.edges[k].to])
            .collect();
        nodes.sort_unstable();
        nodes.dedup();
        let local = |v: usize| nodes.binary_search(&v).expect("touched pose");
        let mut edges = Vec::with_capacity(nodes.len() + lcs.len());
        for w in nodes.windows(2) {
            let (z, cov) = chain.composed(w[0], w[1]);
            let information = Cholesky::new(cov).map(|c| c.inverse()).ok_or_else(|| {
                Error::Graph(format!(
                    "the composed odometry from vertex {} to vertex {} has a covariance that is not positive \
                     definite",
                    graph.ids[w[0]], graph.ids[w[1]]
                ))
            })?;
            edges.push(Edge::new(
                local(w[0]),
                local(w[1]),
                z,
                0.5 * (information + information.transpose()),
            ));
        }
        let n_odo = edges.len();
        for &k in lcs {
            let e = &graph.edges[k];
            edges.push(Edge {
                role: e.role,
                ..Edge::new(local(e.from), local(e.to), e.measurement, e.information)
            });
        }
        let mut always = vec![false; edges.len()];
        always[..n_odo].iter_mut().for_each(|a| *a = true);
        Ok(System {
            ids: nodes.iter().map(|&v| graph.ids[v]).collect(),
            initial: nodes.iter().map(|&v| chain.x[v]).collect(),
            edges,
            always,
        })
    }

    /// The whole graph as a system (the plain replay the tests compare with): every pose, dead-reckoned; odometry always active, loop
    /// closures switched by the caller (edge indices are the graph's).
    #[cfg(test)]
    pub fn full(graph: &PoseGraph<P, D>, chain: &Chain<P, D>) -> Self {
        System {
            ids: graph.ids.clone(),
            initial: chain.x.clone(),
            edges: graph.edges.clone(),
            always: graph.edges.iter().map(|e| !e.is_loop_closure()).collect(),
        }
    }
}

/// The outcome of one loop closure's test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// Δf (χ²).
    pub ofc: f64,
    /// χ² CDF of |Δf| with d degrees of freedom.
    pub score: f64,
    pub passed: bool,
}

/// Settings of the test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TestSettings {
    /// χ² threshold on |Δf|.
    pub threshold: f64,
    /// Most Gauss–Newton steps before each test.
    pub max_iterations: usize,
    /// Gauss–Newton stops when the step's Euclidean norm is below this.
    pub tolerance: f64,
}

/// Runs OFC tests on a [`System`]: keeps the current state and its factorisation, so a rejected
/// loop closure costs only the `d` solves of its own test.
pub(crate) struct Tester<'s, P: Pose<D>, const D: usize> {
    sys: &'s System<P, D>,
    problem: Problem<'s, P, D>,
    lin: Linearization,
    /// The factorisation matches the current state, which is the optimisation's result.
    ready: bool,
    settings: TestSettings,
    /// Gauss–Newton steps and factorisations so far (diagnostics).
    pub steps: usize,
    pub factorizations: usize,
}

impl<'s, P: Pose<D>, const D: usize> Tester<'s, P, D> {
    pub fn new(sys: &'s System<P, D>, settings: TestSettings) -> Result<Self> {
        let mut problem = Problem::new(&sys.ids, sys.initial.clone(), &sys.edges, &[0]);
        problem.weights = sys.always.iter().map(|&a| if a { 1.0 } else { 0.0 }).collect();
        let lin = Linearization::new(&problem)?;
        Ok(Tester {
            sys,
            problem,
            lin,
            ready: false,
            settings,
            steps: 0,
            factorizations: 0,
        })
    }

    /// Back to the initial state with only the always-active edges.
    pub fn reset(&mut self) {
        self.problem.poses.clone_from(&self.sys.initial);
        for (w, &a) in self.problem.weights.iter_mut().zip(&self.sys.always) {
            *w = if a { 1.0 } else { 0.0 };
        }
        self.ready = false;
    }

    /// Adds edge `k` to the system.
    pub fn activate(&mut self, k: usize) {
        self.problem.weights[k] = 1.0;
        self.ready = false;
    }

    pub fn poses(&self) -> &[P] {
        &self.problem.poses
    }

    /// Gauss–Newton on the current system: at most `max_iterations` steps, stopping after a step
    /// shorter than `tolerance`. The factorisation kept for the test is the last linearisation's:
    /// at the final state, or one converged step (shorter than `tolerance`) before it.
    pub fn optimize(&mut self) -> Result<()> {
        if self.ready {
            return Ok(());
        }
        let mut it = 0;
        loop {
            self.lin.factorize(&self.problem)?;
            self.factorizations += 1;
            if it == self.settings.max_iterations {
                break;
            }
            let norm = self.lin.step(&mut self.problem)?;
            self.steps += 1;
            it += 1;
            if norm < self.settings.tolerance {
                break;
            }
        }
        self.ready = true;
        Ok(())
    }

    /// `J Σ_ab Jᵀ` of edge `e` (between poses of the system; it need not be one of its edges) at
    /// the current state (after [`Tester::optimize`]), and its error.
    pub fn propagated(&mut self, e: &Edge<P, D>) -> Result<(Vector<D>, Matrix<D>)> {
        let lin = P::linearize_edge(
            &self.problem.poses[e.from],
            &self.problem.poses[e.to],
            &e.measurement,
        );
        let cols = [
            (self.lin.pose_column(e.from), lin.j_from),
            (self.lin.pose_column(e.to), lin.j_to),
        ];
        let n = self.lin.dim();
        let mut v: Vec<Vec<f64>> = Vec::with_capacity(D);
        let mut y: Vec<Vec<f64>> = Vec::with_capacity(D);
        for c in 0..D {
            let mut row = vec![0.0; n];
            for (col, j) in &cols {
                if let Some(col) = col {
                    for r in 0..D {
                        row[col + r] += j[(c, r)];
                    }
                }
            }
            let mut sol = row.clone();
            self.lin.solve(&mut sol)?;
            v.push(row);
            y.push(sol);
        }
        let mut m = Matrix::<D>::zeros();
        // only the columns of a and b are non-zero in v
        for r in 0..D {
            for c in 0..D {
                let mut acc = 0.0;
                for (col, _) in &cols {
                    if let Some(col) = col {
                        for q in 0..D {
                            acc += v[r][col + q] * y[c][col + q];
                        }
                    }
                }
                m[(r, c)] = acc;
            }
        }
        Ok((lin.error, 0.5 * (m + m.transpose())))
    }

    /// Optimises, then the predicted objective change of adding edge `e`.
    pub fn predicted_change(&mut self, e: &Edge<P, D>) -> Result<f64> {
        self.optimize()?;
        let (err, jsj) = self.propagated(e)?;
        let cov = Cholesky::new(e.information)
            .map(|c| c.inverse())
            .ok_or_else(|| Error::Graph("loop closure information is not positive definite".into()))?;
        let s = jsj + cov;
        let ofc = match Cholesky::new(0.5 * (s + s.transpose())) {
            Some(c) => err.dot(&c.solve(&err)),
            None => f64::INFINITY,
        };
        Ok(if ofc.is_nan() { f64::INFINITY } else { ofc })
    }

    /// Tests `e` without adding it.
    pub fn decide(&mut self, e: &Edge<P, D>) -> Result<Decision> {
        let ofc = self.predicted_change(e)?;
        Ok(Decision {
            ofc,
            score: chi2_cdf(ofc.abs(), D as f64),
            passed: ofc.abs() < self.settings.threshold,
        })
    }

    /// Tests edge `k` of the system and activates it when it passes (or when `force`).
    /// A system that Gauss–Newton cannot solve (numerically singular: e.g. a loop closure whose
    /// information is 10⁴× the composed odometry's pulled the poses too far) passes nothing: the
    /// loop closure fails its test (Δf = ∞) instead of the run failing.
    pub fn test(&mut self, k: usize, force: bool) -> Result<Decision> {
        let sys = self.sys;
        let mut d = match self.decide(&sys.edges[k]) {
            Err(Error::Singular(_)) => Decision {
                ofc: f64::INFINITY,
                score: 1.0,
                passed: false,
            },
            d => d?,
        };
        d.passed |= force;
        if d.passed {
            self.activate(k);
        }
        Ok(d)
    }
}

/// Sorts edge indices into replay order: by `max(from, to)` ascending, ties by `min(from, to)`
/// descending (then by index).
pub fn replay_order<P, const D: usize>(edges: &[Edge<P, D>], ks: &mut [usize]) {
    ks.sort_by_key(|&k| {
        let e = &edges[k];
        (e.from.max(e.to), std::cmp::Reverse(e.from.min(e.to)), k)
    });
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::testutil::Rng;
    use crate::geometry::{SE2, SE3};
    use nalgebra::DMatrix;

    /// A noisy chain of `n` poses on laps of a ≈ 7 m radius circle, with loop closures `lcs` (from, to), measurements from the truth
    /// plus noise (≈ 0.01 per component; odometry information ≈ 1e4, varying per edge, with a
    /// cross term; loop closures 100, pessimistic as in many datasets).
    pub(crate) fn chain_graph<P: Pose<D>, const D: usize>(
        n: usize,
        lcs: &[(usize, usize)],
        seed: u64,
    ) -> PoseGraph<P, D> {
        let mut rng = Rng(seed);
        let mut truth = vec![P::identity()];
        for k in 1..n {
            let mut step = Vector::<D>::zeros();
            step[0] = 1.0;
            // laps of 45 poses: vertices 45 apart are close (revisits)
            step[D - 1] = std::f64::consts::TAU / 45.0 + 0.05 * (k as f64 * 0.7).sin();
            truth.push(truth[k - 1].compose(&P::exp(&step)));
        }
        let mut g = PoseGraph::<P, D>::new();
        g.ids = (0..n as i64).collect();
        for k in 1..n {
            let mut info = Matrix::<D>::identity() * (1e4 + 2e3 * (k % 3) as f64);
            info[(0, 1)] = 500.0;
            info[(1, 0)] = 500.0;
            g.edges.push(Edge::new(
                k - 1,
                k,
                truth[k - 1].between(&truth[k]).compose(&rng.pose_noise(0.01)),
                info,
            ));
        }
        for &(a, b) in lcs {
            g.edges.push(Edge::new(
                a,
                b,
                truth[a].between(&truth[b]).compose(&rng.pose_noise(0.01)),
                Matrix::<D>::identity() * 100.0,
            ));
        }
        g.poses = truth;
        g
    }

    fn settings() -> TestSettings {
        TestSettings {
            threshold: 7.815,
            max_iterations: 5,
            tolerance: 0.01,
        }
    }

    fn propagated_matches_dense_inverse<P: Pose<D>, const D: usize>() {
        let g = chain_graph::<P, D>(12, &[(9, 2), (11, 4), (7, 0)], 3);
        let chain = Chain::new(&g, "test").unwrap();
        let sys = System::full(&g, &chain);
        let mut t = Tester::new(&sys, settings()).unwrap();
        let lcs: Vec<usize> = (11..g.edges.len()).collect();
        t.activate(lcs[0]);
        t.activate(lcs[2]);
        t.optimize().unwrap();
        let n = t.lin.dim();
        let h = DMatrix::from_fn(n, n, |r, c| t.lin.hessian_entry(r, c));
        let sigma = h.clone().try_inverse().unwrap();
        for &k in &lcs {
            let e = &sys.edges[k];
            let (_, jsj) = t.propagated(e).unwrap();
            let lin = P::linearize_edge(&t.poses()[e.from], &t.poses()[e.to], &e.measurement);
            let mut j = DMatrix::<f64>::zeros(D, n);
            for (v, jv) in [(e.from, lin.j_from), (e.to, lin.j_to)] {
                if let Some(c) = t.lin.pose_column(v) {
                    for r in 0..D {
                        for q in 0..D {
                            j[(r, c + q)] += jv[(r, q)];
                        }
                    }
                }
            }
            let dense = &j * &sigma * j.transpose();
            let scale = dense.amax();
            for r in 0..D {
                for c in 0..D {
                    assert!(
                        (dense[(r, c)] - jsj[(r, c)]).abs() <= 1e-9 * scale,
                        "{}: edge {k} ({r}, {c}): {} vs {}",
                        P::NAME,
                        jsj[(r, c)],
                        dense[(r, c)]
                    );
                }
            }
        }
    }

    #[test]
    fn propagated_covariance_matches_dense_inverse_2d_3d() {
        propagated_matches_dense_inverse::<SE2, 3>();
        propagated_matches_dense_inverse::<SE3, 6>();
    }

    /// The reduced system's Δf agrees with the plain replay on the full graph.
    fn reduced_matches_full<P: Pose<D>, const D: usize>() {
        let lcs = [(30, 3), (31, 4), (33, 5), (34, 7), (36, 9)];
        let mut g = chain_graph::<P, D>(45, &lcs, 11);
        // a false one in the middle of the replay
        let wrong = g.edges.len() - 3;
        let mut off = Vector::<D>::zeros();
        off[0] = 1.5;
        g.edges[wrong].measurement = g.edges[wrong].measurement.compose(&P::exp(&off));
        let chain = Chain::new(&g, "test").unwrap();
        let mut ks: Vec<usize> = (44..g.edges.len()).collect();
        replay_order(&g.edges, &mut ks);
        let full = System::full(&g, &chain);
        let reduced = System::reduced(&g, &chain, &ks).unwrap();
        let n_odo = reduced.edges.len() - ks.len();
        // the reduced system holds the loop closures in the order given
        let pos = |k: usize| n_odo + ks.iter().position(|&x| x == k).unwrap();
        let mut tf = Tester::new(&full, settings()).unwrap();
        let mut tr = Tester::new(&reduced, settings()).unwrap();
        for &k in &ks {
            let a = tf.test(k, false).unwrap();
            let b = tr.test(pos(k), false).unwrap();
            assert_eq!(a.passed, b.passed, "{}: edge {k}: {a:?} vs {b:?}", P::NAME);
            assert_eq!(a.passed, k != wrong, "{}: edge {k}: {a:?}", P::NAME);
            let rel = (a.ofc - b.ofc).abs() / a.ofc.abs().max(1.0);
            assert!(
                rel < 0.02,
                "{}: edge {k}: Δf {} (full) vs {} (reduced)",
                P::NAME,
                a.ofc,
                b.ofc
            );
        }
    }

    #[test]
    fn reduced_system_matches_the_plain_replay_2d_3d() {
        reduced_matches_full::<SE2, 3>();
        reduced_matches_full::<SE3, 6>();
    }

    #[test]
    fn replay_order_puts_the_newest_pose_first_then_the_oldest_partner_last() {
        let g = chain_graph::<SE2, 3>(10, &[(8, 1), (3, 8), (7, 0), (8, 5)], 1);
        let mut ks: Vec<usize> = (9..13).collect();
        replay_order(&g.edges, &mut ks);
        // (7,0) has max 7; of the max-8 ones min descending: (8,5), (3,8), (8,1)
        assert_eq!(ks, vec![11, 12, 10, 9]);
    }
}
