//! CPS, cluster-based penalty scaling (Wu & Beltrame, "Cluster-based penalty scaling for robust
//! pose graph optimization", RA-L 2020), and the OFCC baseline (Bai, Vidal-Calleja, Huang, Xiong,
//! "Predicting objective function change in pose-graph optimization", IROS 2018).
//!
//! The `cps` pipeline: stage A's selection ([`crate::select::cps`]: clusters tested against the
//! odometry with the predicted objective change) → stage B ([`crate::backend::cps_switchable`]:
//! switchable constraints whose switch priors are stiff for pro-odometry clusters, switches of
//! one cluster tied together, stage A's rejections left out) → least squares on the accepted
//! graph (`final_optimization`). The `ofcc` pipeline: the OFCC walk ([`crate::select::ofcc`]) →
//! least squares on the accepted graph (`final_optimization`).
//!
//! Units: `Δf` is a χ² value (the cost is `Σ eᵀΩe`); switch prior deviations are standard
//! deviations in switch units; the Gauss–Newton tolerance of the tests is the Euclidean norm of the
//! step (metres and radians mixed, as the authors' code).

use super::Memo;
use super::{Diagnostics, Outcome};
use crate::backend::{cps_switchable as switchable, Basis};
use crate::geometry::Pose;
use crate::graph::{AnyGraph, PoseGraph};
use crate::params::{with_solver, MethodDoc, Params, Range, SolverParams};
use crate::select::cps::{consistency, Class, ClusterReport, StageA, StageASelector};
use crate::select::ofcc::Ofcc;
use crate::select::Selector;
use crate::solve::{
    optimize, Algorithm, Callback, IterationInfo, Options, Problem, Report, Silent, SwitchFunction, Timings,
};
use crate::stats::chi2_quantile;
use crate::{on_graph, Result};
use std::time::Instant;

/// Per loop closure: what CPS (or OFCC) decided and why.
#[derive(Clone, Debug, PartialEq)]
pub struct LcDiagnostics {
    /// Edge index in the graph.
    pub edge: usize,
    /// Cluster id (CPS; creation order), `None` for OFCC.
    pub cluster: Option<usize>,
    /// Class of the group it survived in (CPS), `None` when rejected in stage A or for OFCC.
    pub class: Option<Class>,
    /// CPS: deciding test (0 untested singleton, 1, 2, 3, … = test 2's rounds); OFCC: 1.
    pub test: usize,
    /// Predicted objective change Δf (χ²) and its χ² CDF (stage-A score); NaN when untested.
    pub ofc: f64,
    pub score: f64,
    /// Survived stage A (CPS) or was added by the walk (OFCC).
    pub passed: bool,
    /// Final switch value f(s) (CPS survivors), `None` otherwise.
    pub switch: Option<f64>,
}

/// What a CPS or OFCC run reports beyond the common outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct TestDiagnostics {
    pub lcs: Vec<LcDiagnostics>,
    /// CPS's clusters (empty for OFCC).
    pub clusters: Vec<ClusterReport>,
    /// χ² threshold on |Δf|.
    pub threshold: f64,
    /// Wall time of each stage, in order.
    pub stage_seconds: Vec<(&'static str, f64)>,
    /// Gauss–Newton steps and factorisations of the tests, the accepted loop closures folded
    /// in by low-rank updates instead of a re-optimisation (`test_updates`), and OFCC's
    /// borderline tests taken again on the re-optimised system (`recheck`; 0 for CPS).
    pub test_steps: usize,
    pub test_factorizations: usize,
    pub test_folds: usize,
    pub test_rechecks: usize,
    /// Cluster factors of stage B.
    pub cluster_factors: usize,
    /// `cps+` (`start_off_fill`): how many times the loop closures stage A did not class
    /// pro-odometry multiply stage B's estimated factorisation cost, and whether their switches
    /// started off for that (`cps`, `ofcc`: `None`).
    pub start_off: Option<(f64, bool)>,
    /// `cps+`: the answers verified and compared (`cps`, `ofcc`: `None`).
    pub verification: Option<super::verify::Comparison>,
    /// `cps+`: the information's variance factor at its answers and the scale it applied
    /// (`calibrate_below`; `cps`, `ofcc`: `None`).
    pub calibration: Option<Calibration>,
}

/// An information calibration (`cps+`'s, a back-end method's: `pipeline/calibrate.rs`): the variance
/// factor at each run's answer (the first on the graph as given, each next one on the graph with
/// its information scaled) and the scale of the information of the run whose answer is the result
/// (1: not calibrated).
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub variance_factors: Vec<f64>,
    pub scale: f64,
}

crate::typed_params! {
    /// `cps`'s own parameters (the solver's follow them; they drive stage B and the final solve).
    pub struct CpsParams {
        /// T, the clustering's index window: a loop closure joins a cluster when both its endpoints are less than T vertex indices from that cluster's bounds (the authors' binary defaulted to 50)
        window: usize = "10", unit "count", range Range::Interval { low: 1.0, low_open: false, high: f64::INFINITY, high_open: true },
        /// a loop closure passes when |Δf| < χ²_d(confidence), d = 3 (2D) or 6 (3D): 7.815 / 12.592
        confidence: f64 = "0.95", unit "probability in (0, 1)", range Range::open(0.0, 1.0),
        /// most Gauss–Newton steps on the current system before each test
        gn_iterations: usize = "5", unit "count", range Range::Any,
        /// the tests' Gauss–Newton stops when a step is shorter than this
        gn_tolerance: f64 = "0.01", unit "Euclidean norm of the step (m and rad)", range Range::NonNegative,
        /// in a cluster of more than n loop closures, fold up to n accepted ones into the kept factorisation by low-rank (Woodbury) updates before re-linearising (docs/methods.md); 0 re-optimises after every acceptance, the paper's procedure
        test_updates: usize = "64", unit "count", range Range::Any,
        /// σ_ip, the switch prior's standard deviation for pro-odometry clusters (variance 0.01)
        sigma_pro: f64 = "0.1", unit "switch units (standard deviation)", range Range::Positive,
        /// the switch prior's standard deviation for against-odometry and singleton clusters; 0 means 1 (linear) or 20 (sigmoid)
        sigma_against: f64 = "0", unit "switch units (standard deviation); 0 = by switch type", range Range::NonNegative,
        /// c_p: cluster factors (f(s_i) − f(s_j))/σ_c with σ_c = c_p (D_m − 1)/2, D_m the cluster's surviving loop closures
        cluster_penalty: f64 = "1.0", unit "switch units (standard deviation per pair)", range Range::Positive,
        /// tie the switches of each cluster with D_m ≥ 2 survivors together
        cluster_factors: bool = "true", unit "bool", range Range::Any,
        /// cluster factors between all pairs (true) or consecutive pairs in visiting order (false)
        dense_clusters: bool = "true", unit "bool", range Range::Any,
        /// dense cluster factors as one factor per switch to an auxiliary cluster mean m: Σ_pairs (f_i − f_j)²/σ_c² = min_m Σ_i (f_i − m)²/(σ_c²/D_m), the same objective with D_m factors instead of D_m(D_m − 1)/2 and no dense block in the normal equations (false: the pairs themselves)
        cluster_mean: bool = "true", unit "bool", range Range::Any,
        /// linear: f(s) = s ∈ [0, 1], prior mean 1; sigmoid: f(s) = 1/(1 + e^−s), s ∈ [−10, 10], prior mean 10
        switch: SwitchFunction = "linear", unit "linear | sigmoid", range Range::Any,
        /// after stage B, least squares on odometry + the accepted loop closures at full weight, from stage B's poses (false: stage B's poses, as in the paper, biased slightly by switches just below 1)
        final_optimization: bool = "true", unit "bool", range Range::Any,
        /// stage B: 0 runs the solver to convergence (solver parameters below); n > 0 runs exactly n Gauss–Newton iterations (the authors ran 30)
        iterations: usize = "0", unit "count", range Range::Any,
    }
}

crate::typed_params! {
    /// `ofcc`'s own parameters (the solver's follow them; they drive the final solve).
    pub struct OfccParams {
        /// a loop closure passes when |Δf| < χ²_d(confidence), d = 3 (2D) or 6 (3D): 7.815 / 12.592
        confidence: f64 = "0.95", unit "probability in (0, 1)", range Range::open(0.0, 1.0),
        /// most Gauss–Newton steps on the current system before each test
        gn_iterations: usize = "30", unit "count", range Range::Any,
        /// the tests' Gauss–Newton stops when a step is shorter than this
        gn_tolerance: f64 = "0.01", unit "Euclidean norm of the step (m and rad)", range Range::NonNegative,
        /// optimise odometry + the accepted loop closures from the graph's poses after the walk (the authors' baseline stopped after the walk)
        final_optimization: bool = "true", unit "bool", range Range::Any,
        /// fold up to n accepted loop closures into the kept factorisation by low-rank (Woodbury) updates before re-linearising and re-optimising (as cps's test_updates; docs/cps.md, 'OFCC'); 0 re-optimises after every acceptance, the authors' procedure (10–20× slower on manhattan)
        test_updates: usize = "64", unit "count", range Range::Any,
        /// with test_updates: a test whose |Δf| lies between threshold / (1 + recheck) and threshold · (1 + recheck) is taken again on the re-linearised, re-optimised system, where the authors' procedure would take it; 0 decides every test on the folded updates
        recheck: f64 = "2", unit "relative margin around the χ² threshold", range Range::NonNegative,
    }
}

/// Registry entries of `cps` and `ofcc`.
pub(super) fn method_docs() -> [MethodDoc; 2] {
    [
        MethodDoc {
            name: "cps",
            summary: "cluster-based penalty scaling: spatial clusters of loop closures tested against odometry by \
                      predicted objective change, then switchable constraints with stiff priors for \
                      pro-odometry clusters, cluster factors and stage A's rejections removed",
            reference: "Wu & Beltrame: Cluster-based penalty scaling for robust pose graph optimization, RA-L 2020",
            verdict: "survived stage A and final switch f(s) > 0.5",
            params: with_solver(CpsParams::docs()),
        },
        MethodDoc {
            name: "ofcc",
            summary: "objective-function-change check: every loop closure in replay order is added when its \
                      predicted objective change passes the χ² test at the current optimum; decisions are final",
            reference: "Bai, Vidal-Calleja, Huang & Xiong: Predicting objective function change in pose-graph \
                        optimization, IROS 2018",
            verdict: "added by the walk (weight 1; rejected: weight 0)",
            params: with_solver(OfccParams::docs()),
        },
    ]
}

/// Stage B's poses of an online session's last update (`last`), continued to the poses added
/// since: each is placed where it sits relative to the last of them in the current estimate (the
/// new poses hang off the graph by odometry). `None` when there are none or they do not fit.
fn continued<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, mut last: Vec<P>) -> Option<Vec<P>> {
    let n = last.len();
    if n == 0 || n > g.poses.len() {
        return None;
    }
    let shift = last[n - 1].compose(&g.poses[n - 1].inverse());
    last.extend(g.poses[n..].iter().map(|x| shift.compose(x)));
    Some(last)
}

/// The tests' settings for errors of dimension `dof` (`confidence` in (0, 1), checked by the
/// parameters' range).
fn test_settings(
    confidence: f64,
    gn_iterations: usize,
    gn_tolerance: f64,
    updates: usize,
    recheck: f64,
    dof: usize,
) -> consistency::TestSettings {
    consistency::TestSettings {
        threshold: chi2_quantile(confidence, dof as f64).unwrap_or(f64::NAN),
        max_iterations: gn_iterations,
        tolerance: gn_tolerance,
        updates,
        recheck,
    }
}

/// Per-edge results of one typed run.
pub(crate) struct Typed<P, const D: usize> {
    pub graph: PoseGraph<P, D>,
    pub report: Report,
    pub weights: Vec<f64>,
    pub basis: Vec<f64>,
    pub accepted: Vec<bool>,
    pub diagnostics: TestDiagnostics,
}

pub(super) fn cps_typed<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    p: &Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    memo: &mut Memo,
    off_fill: f64,
) -> Result<Typed<P, D>> {
    let (c, solver) = (CpsParams::from_params(p)?, SolverParams::from_params(p)?);
    let settings = test_settings(
        c.confidence,
        c.gn_iterations,
        c.gn_tolerance,
        c.test_updates,
        0.0,
        D,
    );
    let window = c.window;
    let function = c.switch;
    let sigma_against = match c.sigma_against {
        0.0 => match function {
            SwitchFunction::Linear => 1.0,
            SwitchFunction::Sigmoid => 20.0,
        },
        s => s,
    };
    let pen = switchable::Penalties {
        function,
        sigma_pro: c.sigma_pro,
        sigma_against,
        cluster_penalty: c.cluster_penalty,
        cluster_factors: c.cluster_factors,
        dense: c.dense_clusters,
        star: c.cluster_mean,
    };
    let mut opts = solver.options();
    memo.adjust(&mut opts, true);
    let final_opts = opts;
    let final_optimization = c.final_optimization;
    let iterations = c.iterations;
    if iterations > 0 {
        opts = Options {
            algorithm: Algorithm::GaussNewton,
            max_iterations: iterations,
            fixed_iterations: true,
            ..opts
        };
    }
    let a = StageASelector { window, settings }.select_cached(g, &mut memo.cps_tests)?;
    let chain_seconds = a.chain_seconds;
    let t2 = Instant::now();
    // an online update starts from the last run's switches; a result (and a batch run) from the mean
    // — and (cps+) the loop closures not classed pro-odometry from off, wherever they have no
    // switch of the last run, when at the mean they would multiply the first factorisations' cost
    // by `off_fill`
    let start_off = match off_fill > 0.0 {
        true => {
            let fill = unproven_fill(g, &a)?;
            Some((fill, fill >= off_fill))
        }
        false => None,
    };
    let starts_off = start_off.is_some_and(|(_, off)| off);
    let none = std::collections::HashMap::new();
    let mut warm = std::borrow::Cow::Borrowed(if memo.online_update {
        &memo.cps_switches
    } else {
        &none
    });
    if starts_off {
        let (_, (off, _)) = function.start_and_bounds();
        for lc in a.lcs.iter().filter(|lc| unproven(lc.class)) {
            if !warm.contains_key(&lc.edge) {
                warm.to_mut().insert(lc.edge, off);
            }
        }
    }
    // an update that only continues the last: stage B and the final least squares each on its
    // own track where that is lower
    let continuing = memo.online_update && memo.continuing;
    let start = match continuing {
        true => (memo.cps_poses.take())
            .and_then(|k| k.take::<Vec<P>>())
            .and_then(|last| continued(g, last)),
        false => None,
    };
    // the previous update's structure (a batch run's memo has none)
    let kept = memo.structure.0.take().filter(|_| memo.online_update);
    let warm = switchable::Warm {
        switches: &warm,
        poses: start.as_deref(),
        structure: kept,
    };
    let mut b = switchable::run(g, &a, &pen, &opts, progress, warm)?;
    // in an online update stage B's structure serves the final least squares: one or two steps,
    // whose analysis would be most of their time. Not in a batch run: there the final solve's
    // iterations outweigh its analysis, and stage B's structure may hold the fill of rejected
    // loop closures whose switches are not yet off (garage with 20 % random outliers: the final
    // least squares 1.6 → 11.8 s on it)
    let mut structure = b.structure.take().filter(|_| memo.online_update);
    memo.cps_switches = (b.variable.iter().enumerate())
        .filter_map(|(k, v)| v.map(|s| (k, s)))
        .collect();
    if memo.online_update {
        // (only a continuing update reads them, and only an update's precede it)
        memo.cps_poses = Some(crate::kept::Kept::new(b.poses.clone()));
    }
    let stage_b_seconds = t2.elapsed().as_secs_f64();

    let n = g.edges.len();
    let mut basis = b.weights.clone();
    let mut accepted = vec![true; n];
    let mut rows = Vec::with_capacity(a.lcs.len());
    for lc in &a.lcs {
        let k = lc.edge;
        let switch = b.switch[k];
        basis[k] = switch.unwrap_or(0.0);
        accepted[k] = switch.is_some_and(|s| s > 0.5);
        rows.push(LcDiagnostics {
            edge: k,
            cluster: Some(lc.cluster),
            class: lc.class,
            test: lc.test,
            ofc: lc.ofc,
            score: lc.score,
            passed: lc.class.is_some(),
            switch,
        });
    }
    let mut report = b.report;
    let mut weights = b.weights;
    let mut poses = b.poses;
    let t3 = Instant::now();
    if final_optimization {
        // least squares on odometry + the accepted loop closures at full weight, from stage B's
        // poses (an update that only continues the last: from the previous least squares'
        // instead when they fit the accepted loop closures better — its own track)
        let own = continuing.then_some(&g.poses[..]);
        let fin;
        (poses, fin) =
            super::least_squares_from(g, &accepted, poses, own, &final_opts, &mut Silent, &mut structure)?;
        for (k, w) in weights.iter_mut().enumerate() {
            *w = if accepted[k] { 1.0 } else { 0.0 };
        }
        report.iterations += fin.iterations;
        report.rejected_steps += fin.rejected_steps;
        report.final_cost = fin.final_cost;
        report.converged &= fin.converged;
        report.termination = format!("final least squares: {}", fin.termination);
        let t = &fin.timings;
        report.timings.linearize += t.linearize;
        report.timings.factorize += t.factorize;
        report.timings.solve += t.solve;
        report.timings.evaluate += t.evaluate;
        report.timings.setup += t.setup;
        report.timings.total += t.total;
    }
    if memo.online_update {
        memo.structure.0 = structure;
    }
    let final_seconds = t3.elapsed().as_secs_f64();
    let stage_a_seconds = chain_seconds + a.clustering_seconds + a.testing_seconds;
    report.timings.setup += stage_a_seconds;
    report.timings.total += stage_a_seconds;
    let mut out = g.clone();
    out.poses = poses;
    let mut stage_seconds = vec![
        ("odometry chain", chain_seconds),
        ("clustering", a.clustering_seconds),
        ("cluster tests", a.testing_seconds),
        ("switchable optimisation", stage_b_seconds),
    ];
    if final_optimization {
        stage_seconds.push(("final least squares", final_seconds));
    }
    Ok(Typed {
        graph: out,
        report,
        weights,
        basis,
        accepted,
        diagnostics: TestDiagnostics {
            lcs: rows,
            clusters: a.clusters,
            threshold: settings.threshold,
            stage_seconds,
            test_steps: a.steps,
            test_factorizations: a.factorizations,
            test_folds: a.folds,
            test_rechecks: 0,
            cluster_factors: b.cluster_factors,
            start_off,
            verification: None,
            calibration: None,
        },
    })
}

/// A loop closure that survived stage A without being classed pro-odometry: an against-odometry
/// cluster's (consistent only among themselves) or an untested singleton.
fn unproven(class: Option<Class>) -> bool {
    matches!(class, Some(Class::Against | Class::Singleton))
}

/// Stage B's estimated factorisation cost with the [`unproven`] loop closures in its structure
/// over the cost without them (the edges stage A rejected in neither; [`fill_flops`]).
fn unproven_fill<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, a: &StageA) -> Result<f64> {
    let (mut out, mut extra) = (vec![false; g.edges.len()], vec![false; g.edges.len()]);
    for lc in &a.lcs {
        out[lc.edge] = lc.class.is_none();
        extra[lc.edge] = unproven(lc.class);
    }
    Ok(fill_flops(g, &out, &extra)?.ratio())
}

/// Estimated operations of factorising a structure with and without some of its edges.
#[derive(Clone, Copy, Debug)]
pub(super) struct Fill {
    pub with: f64,
    pub without: f64,
}

impl Fill {
    /// How many times the edges multiply the cost.
    pub fn ratio(self) -> f64 {
        self.with / self.without.max(1.0)
    }
}

/// The estimated operations of factorising `g`'s edges but those in `out`, with and without those
/// in `extra` too: AMD's counts on the pose graph ([`crate::solve::estimated_flops`]; a switch
/// couples only its loop closure's two poses, which that loop closure couples already).
pub(super) fn fill_flops<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    out: &[bool],
    extra: &[bool],
) -> Result<Fill> {
    let (mut with, mut without) = (Vec::new(), Vec::new());
    for (k, e) in g.edges.iter().enumerate().filter(|&(k, _)| !out[k]) {
        with.push((e.from, e.to));
        if !extra[k] {
            without.push((e.from, e.to));
        }
    }
    let n = g.poses.len();
    let oom = |_| crate::Error::Singular("out of memory".into());
    Ok(Fill {
        with: crate::solve::estimated_flops(n, with).map_err(oom)?,
        without: crate::solve::estimated_flops(n, without).map_err(oom)?,
    })
}

/// Per edge of `g`: a loop closure alone in its cluster (stage A's clustering with index window
/// `window`: an untested singleton of a batch run).
pub(super) fn singletons<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, window: usize) -> Vec<bool> {
    let lcs = g.loop_closures();
    let mut alone = vec![false; g.edges.len()];
    for c in crate::select::cps::clustering::cluster_edges(&g.edges, &lcs, window) {
        if let [i] = c.members[..] {
            alone[lcs[i]] = true;
        }
    }
    alone
}

/// The `ofcc` pipeline on one graph: the walk, then least squares on the accepted graph.
fn ofcc_typed<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    p: &Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Typed<P, D>> {
    let (o, opts) = (OfccParams::from_params(p)?, p.solver_options()?);
    let settings = test_settings(
        o.confidence,
        o.gn_iterations,
        o.gn_tolerance,
        o.test_updates,
        o.recheck,
        D,
    );
    let final_optimization = o.final_optimization;
    let w = Ofcc { settings }.select(g)?;
    let walk_seconds = w.seconds;
    let t1 = Instant::now();
    // odometry + the accepted loop closures; the rejected ones leave the structure (no fill)
    let accepted = w.keep;
    let (decided, estimates, chain_x) = (w.decided, w.estimates, w.dead_reckoned);
    let n = g.poses.len();
    let edges = g.edges_where(&accepted);
    let mut problem = Problem::new(&g.ids, g.poses.clone(), &edges, &g.fixed);
    let mut report = if final_optimization {
        optimize(&mut problem, &opts, &mut Callback(progress))?
    } else {
        // the walk's poses, moved into the graph's frame (its vertex 0)
        let origin = g.poses.first().copied().unwrap_or_else(P::identity);
        let mut walked: Vec<P> = estimates.iter().map(|x| origin.compose(x)).collect();
        // poses after the last loop closure: dead reckoning from the last one walked
        for v in walked.len()..n {
            let x = match v {
                0 => origin,
                _ => walked[v - 1].compose(&chain_x[v - 1].between(&chain_x[v])),
            };
            walked.push(x);
        }
        problem.poses = walked;
        let cost = problem.cost();
        Report {
            initial_cost: cost,
            final_cost: cost,
            iterations: 0,
            factorizations: 0,
            rejected_steps: 0,
            converged: true,
            termination: "no final optimisation (final_optimization = false)".into(),
            timings: Timings::default(),
            system_dim: 0,
            hessian_nnz: 0,
            factor_nnz: 0,
            reanalyses: 0,
            refinement_rounds: 0,
            pruned_peak: 0,
            factor_flops_peak: 0.0,
            factor_threads: 0,
        }
    };
    let final_seconds = t1.elapsed().as_secs_f64();
    report.timings.setup += walk_seconds;
    report.timings.total = walk_seconds + final_seconds;
    let weights: Vec<f64> = accepted.iter().map(|&a| if a { 1.0 } else { 0.0 }).collect();
    let rows = g
        .loop_closures()
        .iter()
        .map(|&k| {
            let d = decided[k].expect("every loop closure is walked");
            LcDiagnostics {
                edge: k,
                cluster: None,
                class: None,
                test: 1,
                ofc: d.ofc,
                score: d.score,
                passed: d.passed,
                switch: None,
            }
        })
        .collect();
    let mut out = g.clone();
    out.poses = problem.poses;
    Ok(Typed {
        graph: out,
        report,
        basis: weights.clone(),
        weights,
        accepted,
        diagnostics: TestDiagnostics {
            lcs: rows,
            clusters: Vec::new(),
            threshold: settings.threshold,
            stage_seconds: vec![("walk", walk_seconds), ("final optimisation", final_seconds)],
            test_steps: w.steps,
            test_factorizations: w.factorizations,
            test_folds: w.folds,
            test_rechecks: w.rechecks,
            start_off: None,
            cluster_factors: 0,
            verification: None,
            calibration: None,
        },
    })
}

/// Runs `cps` with resolved parameters.
pub(super) fn run_cps(
    graph: &AnyGraph,
    params: Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    memo: &mut Memo,
) -> Result<Outcome> {
    let (graph, t) = on_graph!(graph, g => cps_typed(g, &params, progress, memo, 0.0)?.split());
    Ok(t.outcome(graph, params, Basis::Switch, Diagnostics::Cps))
}

/// Runs `ofcc` with resolved parameters.
pub(super) fn run_ofcc(
    graph: &AnyGraph,
    params: Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    let (graph, t) = on_graph!(graph, g => ofcc_typed(g, &params, progress)?.split());
    Ok(t.outcome(graph, params, Basis::Weight, Diagnostics::Ofcc))
}

/// A typed run's results without its graph.
pub(super) struct Parts {
    report: Report,
    weights: Vec<f64>,
    basis: Vec<f64>,
    accepted: Vec<bool>,
    diagnostics: TestDiagnostics,
}

impl Parts {
    pub(super) fn outcome(
        self,
        graph: AnyGraph,
        params: Params,
        basis_kind: Basis,
        wrap: fn(TestDiagnostics) -> Diagnostics,
    ) -> Outcome {
        Outcome {
            graph,
            report: self.report,
            params,
            weights: self.weights,
            basis_kind,
            basis: self.basis,
            accepted: self.accepted,
            diagnostics: Some(wrap(self.diagnostics)),
            calibration: None,
        }
    }
}

impl<P: Pose<D>, const D: usize> Typed<P, D>
where
    AnyGraph: From<PoseGraph<P, D>>,
{
    pub(super) fn split(self) -> (AnyGraph, Parts) {
        let parts = Parts {
            report: self.report,
            weights: self.weights,
            basis: self.basis,
            accepted: self.accepted,
            diagnostics: self.diagnostics,
        };
        (AnyGraph::from(self.graph), parts)
    }
}

#[cfg(test)]
mod tests {
    use super::consistency::tests::chain_graph;
    use super::*;
    use crate::geometry::{Vector, SE2, SE3};
    use crate::odometry::Chain;
    use crate::params::Value;

    /// Loop closures of the constructed graph, by role.
    struct Case {
        good: Vec<usize>,
        false_group: Vec<usize>,
        singleton: usize,
        mixed_good: Vec<usize>,
        mixed_bad: usize,
        tie_good: usize,
        tie_bad: usize,
    }

    /// 150 poses; a correct cluster, a self-consistent false group (one rigid misalignment), a
    /// correct singleton, a correct cluster with one bad loop closure, and a two-member cluster with
    /// one good and one bad loop closure. Clusters are more than the window apart.
    fn case<P: Pose<D>, const D: usize>() -> (PoseGraph<P, D>, Case) {
        let mut lcs = vec![];
        // revisits one lap (45 poses) later
        let good: Vec<(usize, usize)> = (0..5).map(|k| (48 + 2 * k, 3 + 2 * k)).collect();
        let group: Vec<(usize, usize)> = (0..5).map(|k| (70 + 2 * k, 25 + 2 * k)).collect();
        let single = (90, 45);
        let mixed: Vec<(usize, usize)> = (0..5).map(|k| (115 + 2 * k, 70 + 2 * k)).collect();
        let tie = [(145, 100), (147, 102)];
        lcs.extend(&good);
        lcs.extend(&group);
        lcs.push(single);
        lcs.extend(&mixed);
        lcs.extend(tie);
        let mut g = chain_graph::<P, D>(150, &lcs, 5);
        let base = 149;
        let at = |i: usize| base + i;
        // the false group: as if poses 25.. were moved by one rigid transform G
        let mut xi = Vector::<D>::zeros();
        xi[0] = 5.0;
        xi[1] = -3.0;
        xi[D - 1] = 0.5;
        let gt = P::exp(&xi);
        for i in 5..10 {
            let e = &mut g.edges[at(i)];
            let (a, b) = (e.from, e.to);
            // z = X_a⁻¹ · G · X_b (truth is g.poses)
            e.measurement = g.poses[a].inverse().compose(&gt).compose(&g.poses[b]);
        }
        let mut off = Vector::<D>::zeros();
        off[0] = 3.0;
        off[1] = 2.0;
        let corrupt = |e: &mut crate::graph::Edge<P, D>| e.measurement = e.measurement.compose(&P::exp(&off));
        corrupt(&mut g.edges[at(13)]);
        corrupt(&mut g.edges[at(17)]);
        // start from dead reckoning
        let chain = Chain::new(&g, "test").unwrap();
        g.poses = chain.x.clone();
        let c = Case {
            good: (0..5).map(at).collect(),
            false_group: (5..10).map(at).collect(),
            singleton: at(10),
            mixed_good: [11, 12, 14, 15].map(at).to_vec(),
            mixed_bad: at(13),
            tie_good: at(16),
            tie_bad: at(17),
        };
        (g, c)
    }

    fn run_cps<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, given: &[(&str, Value)]) -> Typed<P, D> {
        let given: Vec<(String, Value)> = given.iter().map(|(n, v)| (n.to_string(), v.clone())).collect();
        let p = crate::pipeline::params("cps", &given).unwrap();
        cps_typed(g, &p, &mut |_| true, &mut Memo::default(), 0.0).unwrap()
    }

    fn row(t: &TestDiagnostics, k: usize) -> &LcDiagnostics {
        t.lcs.iter().find(|l| l.edge == k).unwrap()
    }

    fn classes_follow_the_paper<P: Pose<D>, const D: usize>() {
        let (g, c) = case::<P, D>();
        let t = run_cps(&g, &[]);
        let d = &t.diagnostics;
        let what = P::NAME;
        assert_eq!(d.clusters.len(), 5, "{what}: {:?}", d.clusters);
        for &k in &c.good {
            let r = row(d, k);
            assert_eq!(r.class, Some(Class::Pro), "{what}: good {k}: {r:?}");
            assert!(t.accepted[k], "{what}: good {k} rejected: {r:?}");
        }
        for &k in &c.false_group {
            let r = row(d, k);
            assert_eq!(r.class, Some(Class::Against), "{what}: false group {k}: {r:?}");
            assert!(r.test >= 2);
            assert!(!t.accepted[k], "{what}: false {k} accepted: {r:?}");
        }
        let r = row(d, c.singleton);
        assert_eq!((r.class, r.test), (Some(Class::Singleton), 0), "{what}: {r:?}");
        assert!(r.ofc.is_nan() && t.accepted[c.singleton]);
        // one bad loop closure in a good cluster: exactly that one is rejected in test 1
        let r = row(d, c.mixed_bad);
        assert_eq!((r.class, r.test, r.passed), (None, 1, false), "{what}: {r:?}");
        assert!(r.ofc > d.threshold && !t.accepted[c.mixed_bad]);
        for &k in &c.mixed_good {
            assert_eq!(row(d, k).class, Some(Class::Pro), "{what}: {:?}", row(d, k));
            assert!(t.accepted[k]);
        }
        // a tie in test 1: the passing one is rejected, the failing one goes to test 2 alone and
        // is accepted there unconditionally (against-odometry)
        let r = row(d, c.tie_good);
        assert_eq!((r.class, r.test), (None, 1), "{what}: {r:?}");
        assert!(r.ofc < d.threshold);
        let r = row(d, c.tie_bad);
        assert_eq!((r.class, r.test), (Some(Class::Against), 2), "{what}: {r:?}");
        // rejected loop closures carry weight and switch 0; survivors a switch in [0, 1]
        for l in &d.lcs {
            match l.class {
                None => assert!(t.weights[l.edge] == 0.0 && l.switch.is_none()),
                Some(_) => assert!(l.switch.is_some_and(|s| (0.0..=1.0).contains(&s))),
            }
        }
        // cluster reports: sizes and classes
        let classes: Vec<(usize, Class, usize)> = d
            .clusters
            .iter()
            .map(|c| (c.members.len(), c.class, c.survivors))
            .collect();
        assert!(classes.contains(&(5, Class::Pro, 5)));
        assert!(classes.contains(&(5, Class::Against, 5)));
        assert!(classes.contains(&(1, Class::Singleton, 1)));
        assert!(classes.contains(&(5, Class::Pro, 4)));
        assert!(classes.contains(&(2, Class::Against, 1)));
        // dense cluster factors: 10 + 10 + 6 pairs (singleton and tie survivors have D_m = 1)
        assert_eq!(d.cluster_factors, 26);
    }

    #[test]
    fn cps_classes_follow_the_paper_2d_3d() {
        classes_follow_the_paper::<SE2, 3>();
        classes_follow_the_paper::<SE3, 6>();
    }

    #[test]
    fn cps_options_change_stage_b_only_as_documented() {
        let (g, c) = case::<SE2, 3>();
        let base = run_cps(&g, &[]);
        // consecutive cluster factors: 4 + 4 + 3
        let t = run_cps(&g, &[("dense_clusters", Value::Bool(false))]);
        assert_eq!(t.diagnostics.cluster_factors, 11);
        let t = run_cps(&g, &[("cluster_factors", Value::Bool(false))]);
        assert_eq!(t.diagnostics.cluster_factors, 0);
        // stage A does not depend on stage B's options
        for (a, b) in t.diagnostics.lcs.iter().zip(&base.diagnostics.lcs) {
            assert_eq!(
                (a.class, a.test, a.ofc.to_bits()),
                (b.class, b.test, b.ofc.to_bits())
            );
        }
        // the authors' 30 fixed Gauss–Newton iterations keep the verdicts here
        let t = run_cps(&g, &[("iterations", Value::Int(30))]);
        assert_eq!(t.accepted, base.accepted);
        // sigmoid switches start saturated (s = 10, f′ ≈ 4.5e-5) and barely move: the correct loop
        // closures stay on and stage A's rejections stay off, the rest is not asserted
        let t = run_cps(&g, &[("switch", Value::Str("sigmoid".into()))]);
        for &k in c.good.iter().chain(&c.mixed_good) {
            assert!(t.accepted[k]);
        }
        assert!(!t.accepted[c.mixed_bad] && !t.accepted[c.tie_good]);
        let t = run_cps(
            &g,
            &[
                ("iterations", Value::Int(30)),
                ("final_optimization", Value::Bool(false)),
            ],
        );
        assert_eq!(t.report.iterations, 30);
        // a wide window merges clusters
        let t = run_cps(&g, &[("window", Value::Int(50))]);
        assert!(t.diagnostics.clusters.len() < base.diagnostics.clusters.len());
        // determinism
        let again = run_cps(&g, &[]);
        assert_eq!(again.graph.poses, base.graph.poses);
        // (NaN scores of singletons: compare the printed form)
        assert_eq!(
            format!("{:?}", again.diagnostics.lcs),
            format!("{:?}", base.diagnostics.lcs)
        );
    }

    #[test]
    fn ofcc_rejects_what_disagrees_with_the_walk() {
        let (g, c) = case::<SE2, 3>();
        let p = crate::pipeline::params("ofcc", &[]).unwrap();
        let t = ofcc_typed(&g, &p, &mut |_| true).unwrap();
        let d = &t.diagnostics;
        for &k in c
            .good
            .iter()
            .chain(&c.mixed_good)
            .chain([&c.singleton, &c.tie_good])
        {
            assert!(t.accepted[k], "good {k}: {:?}", row(d, k));
        }
        for &k in [&c.mixed_bad, &c.tie_bad] {
            assert!(!t.accepted[k], "bad {k}: {:?}", row(d, k));
        }
        // OFCC has no second chance: the whole false group disagrees with the odometry
        for &k in &c.false_group {
            assert!(!t.accepted[k] && !row(d, k).passed);
        }
        // without the final optimisation the poses are the walk's (same verdicts)
        let p =
            crate::pipeline::params("ofcc", &[("final_optimization".into(), Value::Bool(false))]).unwrap();
        let w = ofcc_typed(&g, &p, &mut |_| true).unwrap();
        assert_eq!(w.accepted, t.accepted);
        let gap = w
            .graph
            .poses
            .iter()
            .zip(&t.graph.poses)
            .map(|(a, b)| a.between(b).log().norm())
            .fold(0.0, f64::max);
        assert!(gap < 0.5, "walk vs final optimum: {gap}");
    }

    /// Folding accepted loop closures into the walk's factorisation (`test_updates`) keeps the
    /// verdicts of the re-optimising walk here, with fewer factorisations, and Δf to first order.
    #[test]
    fn ofcc_with_folded_updates_keeps_the_verdicts() {
        let (g, _) = case::<SE2, 3>();
        let plain_p = crate::pipeline::params("ofcc", &[("test_updates".into(), Value::Int(0))]).unwrap();
        let plain = ofcc_typed(&g, &plain_p, &mut |_| true).unwrap();
        let p = crate::pipeline::params("ofcc", &[("test_updates".into(), Value::Int(2))]).unwrap();
        let fast = ofcc_typed(&g, &p, &mut |_| true).unwrap();
        assert_eq!(fast.accepted, plain.accepted);
        let (a, b) = (&plain.diagnostics, &fast.diagnostics);
        assert_eq!(a.test_folds, 0);
        assert!(b.test_folds > 0, "no fold");
        assert!(b.test_factorizations < a.test_factorizations);
        for (x, y) in a.lcs.iter().zip(&b.lcs) {
            let rel = (x.ofc - y.ofc).abs() / x.ofc.abs().max(1.0);
            assert!(rel < 0.05, "{x:?} vs {y:?}");
        }
    }

    #[test]
    fn cps_reports_a_broken_odometry_chain() {
        let (mut g, _) = case::<SE2, 3>();
        g.edges.remove(10); // odometry 10 → 11
        let p = crate::pipeline::params("cps", &[]).unwrap();
        let e = cps_typed(&g, &p, &mut |_| true, &mut Memo::default(), 0.0)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("CPS needs the odometry chain") && e.contains("vertex 10"),
            "{e}"
        );
    }
}
