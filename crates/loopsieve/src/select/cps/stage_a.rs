//! Stage A of CPS: cluster the loop closures, then test every cluster against the odometry.
//!
//! Each cluster with two or more loop closures is tested on its own reduced system (odometry plus
//! that cluster's loop closures accepted so far; other clusters never enter), in replay order:
//!
//! - **Test 1 (against odometry).** From dead reckoning, each loop closure is tested
//!   ([`Tester::test`]) and added when it passes. All passed → pro-odometry. Strictly more
//!   passed than failed → the failures are rejected, the rest is pro-odometry. Otherwise (ties
//!   included) the passing minority is rejected and the failures go to test 2.
//! - **Test 2 (among themselves).** From dead reckoning, the first loop closure of the set is
//!   added unconditionally, every later one tested. Passed ≥ failed → the failures are rejected,
//!   the rest is against-odometry; otherwise the passing ones are rejected and test 2 repeats on
//!   the failures (the set shrinks every round).
//!
//! Singleton clusters are not tested and count as against-odometry (class `singleton`).

use super::clustering::cluster_edges;
use super::consistency::{replay_order, Decision, System, TestSettings, Tester};
use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::odometry::Chain;
use crate::Result;
use std::collections::HashMap;
use std::time::Instant;

/// The class of a group of loop closures after stage A.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Class {
    /// Agrees with the odometry: stiff switch prior (σ_ip).
    Pro,
    /// Agrees only with itself: ordinary switch prior.
    Against,
    /// A cluster of one: untested, treated as against-odometry.
    Singleton,
}

impl Class {
    pub fn name(self) -> &'static str {
        match self {
            Class::Pro => "pro-odometry",
            Class::Against => "against-odometry",
            Class::Singleton => "singleton",
        }
    }
}

/// Stage A's verdict on one loop closure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LcStage {
    /// Edge index in the graph.
    pub edge: usize,
    /// Cluster id (creation order).
    pub cluster: usize,
    /// The class of the group it survived in; `None` when stage A rejected it.
    pub class: Option<Class>,
    /// The test whose outcome decided it: 0 (untested singleton), 1, or 2 + round (test 2's
    /// first round is 2, its repetitions 3, 4, …).
    pub test: usize,
    /// Δf (χ²) and its χ² CDF in that test (NaN when untested).
    pub ofc: f64,
    pub score: f64,
}

/// One cluster after stage A.
#[derive(Clone, Debug, PartialEq)]
pub struct ClusterReport {
    /// Edge indices of the members, in visiting order.
    pub members: Vec<usize>,
    /// The class of its survivors.
    pub class: Class,
    pub survivors: usize,
    /// Bounds of the members' larger (a) and smaller (b) vertex indices.
    pub a_low: usize,
    pub a_high: usize,
    pub b_low: usize,
    pub b_high: usize,
}

/// Everything stage A decided.
#[derive(Clone, Debug, PartialEq)]
pub struct StageA {
    /// One entry per loop closure, in the order given to [`run`].
    pub lcs: Vec<LcStage>,
    pub clusters: Vec<ClusterReport>,
    pub clustering_seconds: f64,
    pub testing_seconds: f64,
    /// Gauss–Newton steps, factorisations and folded loop closures of all tests.
    pub steps: usize,
    pub factorizations: usize,
    pub folds: usize,
    /// Per edge of the graph: not a loop closure, or survived.
    pub keep: Vec<bool>,
    /// The odometry chain's set-up (filled in by the selector).
    pub chain_seconds: f64,
}

impl StageA {
    /// Per loop closure (as given to [`run`]): survived stage A.
    pub fn survives(&self, i: usize) -> bool {
        self.lcs[i].class.is_some()
    }
}

/// The tests' verdicts on clusters already tested, by their members (edge indices in visiting
/// order). A cluster's tests see only the odometry between its poses and its own loop closures, so
/// a cluster with the same members in a graph that has since grown (poses and edges appended, none
/// changed) gets the same verdicts: an online session ([`crate::online`]) re-tests only the
/// clusters that changed. Valid for one set of [`TestSettings`] and one graph's edges.
#[derive(Clone, Debug, Default)]
pub struct TestCache {
    tested: HashMap<Vec<usize>, Tested>,
    /// Clusters tested (not found) and found in the cache.
    pub misses: usize,
    pub hits: usize,
    /// Online: the index of the newest pose. A cluster that a loop closure at a newer pose could
    /// still join (`a_high + window > newest + 1`) and that was not tested with these members is
    /// left **untested** until it closes (the robot has moved `window` poses past it): its loop
    /// closures go to stage B as untested singletons do (class singleton, the ordinary switch
    /// prior), so a growing cluster is tested once, not at every loop closure. `None` (batch):
    /// every cluster is tested.
    pub open_after: Option<usize>,
    /// Clusters left untested by the last run because they were open.
    pub open: usize,
    /// The odometry chain of the last run ([`crate::odometry::Chain`], type-erased), which the
    /// next run extends by the poses added since instead of composing it afresh.
    pub(crate) chain: Option<crate::kept::Kept>,
}

#[derive(Clone, Debug)]
struct Tested {
    /// Replay order of the members and one verdict per member in that order.
    order: Vec<usize>,
    verdicts: Vec<Verdict>,
    steps: usize,
    factorizations: usize,
    folds: usize,
}

impl TestCache {
    /// Forgets the clusters that are no longer clusters (keeps the cache the size of the graph's).
    fn retain(&mut self, alive: &std::collections::HashSet<Vec<usize>>) {
        self.tested.retain(|k, _| alive.contains(k));
    }
}

/// Runs stage A on the loop closures `lcs` (edge indices of `graph`) with index window `window`,
/// re-using (and filling) `cache`'s verdicts for clusters tested before.
pub(crate) fn run<P: Pose<D>, const D: usize>(
    graph: &PoseGraph<P, D>,
    chain: &Chain<P, D>,
    lcs: &[usize],
    window: usize,
    settings: TestSettings,
    cache: &mut TestCache,
) -> Result<StageA> {
    let t0 = Instant::now();
    let clusters = cluster_edges(&graph.edges, lcs, window);
    let clustering_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut out: Vec<LcStage> = lcs
        .iter()
        .map(|&edge| LcStage {
            edge,
            cluster: 0,
            class: None,
            test: 0,
            ofc: f64::NAN,
            score: f64::NAN,
        })
        .collect();
    let position: std::collections::HashMap<usize, usize> =
        lcs.iter().enumerate().map(|(i, &k)| (k, i)).collect();
    let mut reports = Vec::with_capacity(clusters.len());
    let (mut steps, mut factorizations, mut folds) = (0, 0, 0);
    cache.open = 0;
    for (id, c) in clusters.iter().enumerate() {
        for &i in &c.members {
            out[i].cluster = id;
        }
        let edges: Vec<usize> = c.members.iter().map(|&i| lcs[i]).collect();
        let open = cache
            .open_after
            .is_some_and(|newest| c.a_high + window > newest + 1);
        let class = if open && edges.len() > 1 && !cache.tested.contains_key(&edges) {
            cache.open += 1;
            for &i in &c.members {
                out[i].class = Some(Class::Singleton); // untested until the cluster closes
            }
            Class::Singleton
        } else if edges.len() == 1 {
            out[c.members[0]].class = Some(Class::Singleton);
            Class::Singleton
        } else {
            let tested = match cache.tested.get(&edges) {
                Some(t) => {
                    cache.hits += 1;
                    t
                }
                None => {
                    cache.misses += 1;
                    let mut order = edges.clone();
                    replay_order(&graph.edges, &mut order);
                    let sys = System::reduced(graph, chain, &order)?;
                    let n_odo = sys.edges.len() - order.len();
                    let mut tester = Tester::new(&sys, settings)?;
                    let verdicts = classify(&mut tester, &(n_odo..sys.edges.len()).collect::<Vec<_>>())?;
                    let t = Tested {
                        order,
                        verdicts,
                        steps: tester.steps,
                        factorizations: tester.factorizations,
                        folds: tester.folds,
                    };
                    cache.tested.entry(edges.clone()).or_insert(t)
                }
            };
            steps += tested.steps;
            factorizations += tested.factorizations;
            folds += tested.folds;
            let order = &tested.order;
            let mut class = Class::Pro;
            for (j, &v) in tested.verdicts.iter().enumerate() {
                let lc = &mut out[position[&order[j]]];
                lc.class = v.class;
                lc.test = v.test;
                lc.ofc = v.decision.ofc;
                lc.score = v.decision.score;
                if let Some(c) = v.class {
                    class = c;
                }
            }
            class
        };
        reports.push(ClusterReport {
            members: edges,
            class,
            survivors: c.members.iter().filter(|&&i| out[i].class.is_some()).count(),
            a_low: c.a_low,
            a_high: c.a_high,
            b_low: c.b_low,
            b_high: c.b_high,
        });
    }
    let alive: std::collections::HashSet<Vec<usize>> = reports.iter().map(|r| r.members.clone()).collect();
    cache.retain(&alive);
    let mut keep = vec![true; graph.edges.len()];
    for lc in &out {
        keep[lc.edge] = lc.class.is_some();
    }
    Ok(StageA {
        keep,
        chain_seconds: 0.0,
        lcs: out,
        clusters: reports,
        clustering_seconds,
        testing_seconds: t1.elapsed().as_secs_f64(),
        steps,
        factorizations,
        folds,
    })
}

/// The verdict on one loop closure of a tested cluster.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Verdict {
    pub class: Option<Class>,
    pub test: usize,
    pub decision: Decision,
}

/// Tests 1 and 2 on the edges `ks` of the tester's system (replay order); one verdict per edge.
pub(crate) fn classify<P: Pose<D>, const D: usize>(
    t: &mut Tester<'_, P, D>,
    ks: &[usize],
) -> Result<Vec<Verdict>> {
    let undecided = Decision {
        ofc: f64::NAN,
        score: f64::NAN,
        passed: false,
    };
    let mut out = vec![
        Verdict {
            class: None,
            test: 1,
            decision: undecided,
        };
        ks.len()
    ];
    // test 1
    t.reset();
    let mut passed = Vec::new();
    let mut failed = Vec::new();
    for (j, &k) in ks.iter().enumerate() {
        let d = t.test(k, false)?;
        out[j].decision = d;
        if d.passed {
            passed.push(j);
        } else {
            failed.push(j);
        }
    }
    if passed.len() > failed.len() {
        for &j in &passed {
            out[j].class = Some(Class::Pro);
        }
        return Ok(out);
    }
    // test 2, repeated on the failures
    let mut set = failed;
    let mut round = 2;
    while !set.is_empty() {
        t.reset();
        let (mut p2, mut f2) = (Vec::new(), Vec::new());
        for (n, &j) in set.iter().enumerate() {
            let d = t.test(ks[j], n == 0)?;
            out[j].decision = d;
            out[j].test = round;
            if d.passed {
                p2.push(j);
            } else {
                f2.push(j);
            }
        }
        if p2.len() >= f2.len() {
            for &j in &p2 {
                out[j].class = Some(Class::Against);
            }
            break;
        }
        set = f2;
        round += 1;
    }
    Ok(out)
}
