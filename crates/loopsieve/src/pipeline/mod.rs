//! The pipelines: a method is an optional selector ([`crate::select`]: pcm, CPS's stage A, the
//! OFCC walk) → a back-end ([`crate::backend`]) → an optional final least-squares solve of the
//! accepted graph. The registry ([`registry`]) names every method and how it runs
//! ([`Pipeline`]); [`run`] resolves the parameters at the boundary and runs it; the [`Outcome`]
//! carries the poses, the per-edge weights, bases and verdicts, and the selector's
//! [`Diagnostics`]. This is the only module that knows every method; nothing below imports it.
//!
//! | method | selector | back-end | final least squares |
//! |---|---|---|---|
//! | `l2`, M-estimators, `dcs`, `maxmix`, `sc`, `gnc` | — | itself | — |
//! | `pcm`, `pcm+X` | PCM | `l2` / X on odometry + the clique | — |
//! | `cps` | CPS stage A (clusters, tests) | penalty-scaled switchable constraints | `final_optimization` |
//! | `cps+` | `cps`, and `dcs`, `sc` as second opinions | — | each answer verified ([`verify`]), the lowest truncated cost kept |
//! | `ofcc` | the OFCC walk | — | `final_optimization` |
//!
//! Around the back-ends with χ²- or σ-scaled parameters and the PCM pipelines (not `l2`, `tukey`,
//! `maxmix`), and inside `cps+`: the information calibration (`calibrate.rs`).

mod calibrate;
mod cps;
mod cps_plus;
mod method;
mod outcome;
mod pcm;
mod registry;
pub mod verify;

pub use crate::params::{solver_params, MethodDoc, ParamDoc, Params, Value};
pub use calibrate::CalibrationParams;
pub use cps::{Calibration, LcDiagnostics, TestDiagnostics};
pub use cps_plus::CpsPlusParams;
pub use method::{run_method, run_method_calibrated, CpsParams, Method, OfccParams};
pub use outcome::{Diagnostics, Outcome};
pub use registry::{describe, registry, Pipeline};

use crate::backend::{Backend, Named};
use crate::geometry::Pose;
use crate::graph::{AnyGraph, PoseGraph};
use crate::on_graph;
use crate::select::cps::TestCache;
use crate::solve::linear::SparseSystem;
use crate::solve::{optimize_keeping, IterationInfo, Observer, Options, Problem, Report};
use crate::Result;

/// `given` checked against the registry entry of `method`, the documented defaults filled in.
pub fn params(method: &str, given: &[(String, Value)]) -> Result<Params> {
    Params::resolve(&describe(method)?, given)
}

/// Runs `method` with `params` (documented defaults for the rest) from the graph's current poses.
/// `progress` is called after every iteration; returning false stops the solve.
pub fn run(
    graph: &AnyGraph,
    method: &str,
    params: &[(String, Value)],
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    run_memo(graph, method, params, progress, &mut Memo::default())
}

/// What a method may keep between runs on a graph that grows by appending poses and edges (none
/// changed) with the same method and parameters: CPS's stage-A verdicts per cluster (the same
/// verdicts as recomputing them) and its stage-B switches (a warm start: the solve starts from them
/// instead of the prior mean, as it starts from the current poses).
#[derive(Clone, Debug, Default)]
pub struct Memo {
    pub cps_tests: TestCache,
    /// CPS stage B's switch variables per edge after the last run: the next online update starts
    /// from them (a warm start); a result, like a batch run, starts them at the prior mean.
    pub cps_switches: std::collections::HashMap<usize, f64>,
    /// CPS stage B's poses after the last online update (a `Vec` of the session's pose type): an
    /// online update that only continues ([`Memo::continuing`]) starts stage B from them where
    /// its cost is lower there than at the final least squares' poses — each solve on its own
    /// track (stage B's optimum is not the least-squares one: started from the other's optimum,
    /// neither ever converged in an update's one step).
    pub(crate) cps_poses: Option<crate::kept::Kept>,
    /// The analysed structure of the last online update's solve (CPS: stage B's, restricted to
    /// the poses by its final least squares): the next update's solve (CPS: stage B) takes it when
    /// it holds that update's pattern — one that only continues the last, on the same graph
    /// ([`crate::online::Online`] leaves the poses added since out of its solve) — instead of
    /// analysing its own. Back-ends whose solve is one loop of iterations (not `gnc`).
    pub(crate) structure: KeptSystem,
    /// The online update only continues the last one (nothing judged arrived since: it stopped
    /// at its budget).
    pub continuing: bool,
    /// The run is an online session's update from the previous estimate: pruning starts warm,
    /// does not refine its steps and skips its final check at a threshold of
    /// [`Memo::UPDATE_PRUNE_THRESHOLD`] ([`crate::solve::Prune`]),
    /// and the solve stops at a relative cost
    /// decrease of [`Memo::UPDATE_TOLERANCE`] (or the method's own tolerance when looser); the
    /// session's result runs with the method's settings.
    pub online_update: bool,
    /// An online update's iteration budget (0: to convergence) where a solve is one loop of
    /// iterations (the back-ends but gnc, whose iterations are solves; CPS's stage B and final
    /// least squares), as ISAM2
    /// takes one Gauss–Newton step per update: the solve stops on the first step after this many
    /// that leaves the cost below where it started ([`Options::stop_after`]), and the rest is left
    /// to the next update ([`crate::online::Online::set_update_iterations`]).
    pub update_iterations: usize,
    /// Set by [`Memo::adjust`] when it gave a solve [`Memo::update_iterations`]' budget.
    pub(crate) capped: bool,
}

/// An analysed structure kept between the runs of a [`Memo`]: a cache, which a clone of the
/// memo does not share (the clone analyses its own; where the kept structure held couplings of
/// loop closures since off, the clone's steps leave them out and round otherwise).
#[derive(Default)]
pub(crate) struct KeptSystem(pub(crate) Option<SparseSystem>);

impl Clone for KeptSystem {
    fn clone(&self) -> Self {
        KeptSystem(None)
    }
}

impl std::fmt::Debug for KeptSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "KeptSystem(Some)"
        } else {
            "KeptSystem(None)"
        })
    }
}

/// An online update's Gauss–Newton steps without a new lowest cost before Levenberg–Marquardt
/// takes over ([`Options::gn_grace_iterations`], 10 in a batch run): one rising step from a
/// far-off start is often followed by a good one, ten rarely.
const UPDATE_GRACE: usize = 2;

impl Memo {
    /// The relative cost tolerance of an online update (an update is one of many: the next one
    /// starts where it stopped, and the result converges to the method's tolerance).
    pub const UPDATE_TOLERANCE: f64 = 1e-6;
    /// The pruning threshold of an online update (a loop closure at a scale this small pulls
    /// with 1/10000 of its information: negligible for an update; the result re-checks it on
    /// the full structure).
    pub const UPDATE_PRUNE_THRESHOLD: f64 = 1e-4;

    /// The solver options of a run with this memo; `cap`: the run is one loop of iterations,
    /// which an online update may stop after [`Memo::update_iterations`].
    pub(crate) fn adjust(&mut self, opts: &mut Options, cap: bool) {
        if !self.online_update || opts.fixed_iterations {
            return;
        }
        opts.relative_cost_tolerance = opts.relative_cost_tolerance.max(Self::UPDATE_TOLERANCE);
        if cap && self.update_iterations > 0 {
            opts.stop_after = self.update_iterations;
            // a second Gauss–Newton step without a new lowest cost hands over to Levenberg–
            // Marquardt (from the lowest state): its first accepted step lowers the cost and ends
            // the update, where ten rising steps could come first
            opts.gn_grace_iterations = opts.gn_grace_iterations.min(UPDATE_GRACE);
            self.capped = true;
        }
        if let Some(rule) = opts.prune.as_mut() {
            rule.warm = true;
            rule.final_check = false;
            rule.refine = false;
            rule.threshold = rule.threshold.max(Self::UPDATE_PRUNE_THRESHOLD);
        }
    }
}

/// [`run`] with a [`Memo`] kept by the caller across runs (an online session).
pub fn run_memo(
    graph: &AnyGraph,
    method: &str,
    params: &[(String, Value)],
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    memo: &mut Memo,
) -> Result<Outcome> {
    let (doc, pipeline) = registry::entry(method)?;
    let params = Params::resolve(&doc, params)?;
    match pipeline {
        Pipeline::Backend => {}
        Pipeline::Pcm { backend } if !memo.online_update => {
            let mut once = |g: &AnyGraph| pcm::run(g, backend, params.clone(), progress);
            return calibrate::run(graph, &params, &mut once, calibrate::factor_of);
        }
        Pipeline::Pcm { backend } => return pcm::run(graph, backend, params, progress),
        Pipeline::Cps => return cps::run_cps(graph, params, progress, memo),
        Pipeline::CpsPlus => {
            // several solves compared: an update runs each to convergence
            let cap = std::mem::take(&mut memo.update_iterations);
            let out = cps_plus::run(graph, params, progress, memo);
            memo.update_iterations = cap;
            return out;
        }
        Pipeline::Ofcc => return cps::run_ofcc(graph, params, progress),
    }
    let backend = Named::of(&params)?;
    let mut opts = params.solver_options()?;
    memo.adjust(&mut opts, !matches!(backend, Named::Gnc(_)));
    // an online update solves on the previous update's structure where it holds its pattern
    let mut kept = memo.structure.0.take().filter(|_| memo.online_update);
    let mut once = |graph: &AnyGraph| -> Result<Outcome> {
        let (graph, (report, weights, basis, accepted)) = on_graph!(graph, g => {
            let s = backend.solve_keeping(g, &opts, progress, &mut kept)?;
            (AnyGraph::from(s.graph), (s.report, s.weights, s.basis, s.accepted))
        });
        Ok(Outcome {
            graph,
            report,
            params: params.clone(),
            weights,
            basis_kind: backend.basis(),
            basis,
            accepted,
            diagnostics: None,
            calibration: None,
        })
    };
    // a method with the calibration's parameters calibrates (an online update does not: the
    // session's result does, as a batch run)
    if calibrate::applies(&doc) && !memo.online_update {
        return calibrate::run(graph, &params, &mut once, calibrate::factor_of);
    }
    let out = once(graph);
    if memo.online_update {
        memo.structure.0 = kept;
    }
    out
}

/// Plain least squares (`l2`) from the graph's current poses.
pub fn least_squares(
    graph: &AnyGraph,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    let params = vec![
        ("solver".to_string(), Value::Str(opts.algorithm.name().into())),
        (
            "max_iterations".to_string(),
            Value::Int(opts.max_iterations as i64),
        ),
        (
            "relative_cost_tolerance".to_string(),
            Value::Float(opts.relative_cost_tolerance),
        ),
        ("step_tolerance".to_string(), Value::Float(opts.step_tolerance)),
        ("initial_lambda".to_string(), Value::Float(opts.initial_lambda)),
        ("fixed_iterations".to_string(), Value::Bool(opts.fixed_iterations)),
        (
            "gn_grace_iterations".to_string(),
            Value::Int(opts.gn_grace_iterations as i64),
        ),
        (
            "gn_cycle_steps".to_string(),
            Value::Int(opts.gn_cycle_steps as i64),
        ),
        ("prune".to_string(), Value::Bool(opts.prune.is_some())),
    ];
    run(graph, "l2", &params, progress)
}

/// Least squares on the edges of `g` marked in `keep` (odometry and a set of loop closures) from
/// `poses`: the optimised poses and the solve's report. The edges not kept are outside the
/// solve's structure (they add no fill).
pub(crate) fn least_squares_on<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    keep: &[bool],
    poses: Vec<P>,
    opts: &Options,
    observer: &mut dyn Observer<P, D>,
) -> Result<(Vec<P>, Report)> {
    least_squares_from(g, keep, poses, None, opts, observer, &mut None)
}

/// [`least_squares_on`] from `alt` instead of `poses` where the cost is lower there (an online
/// update continuing its own track), on the structure in `kept` where it serves
/// ([`crate::solve::optimize_keeping`]).
pub(crate) fn least_squares_from<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    keep: &[bool],
    poses: Vec<P>,
    alt: Option<&[P]>,
    opts: &Options,
    observer: &mut dyn Observer<P, D>,
    kept: &mut Option<SparseSystem>,
) -> Result<(Vec<P>, Report)> {
    let edges = g.edges_where(keep);
    let mut problem = Problem::new(&g.ids, poses, &edges, &g.fixed);
    if let Some(alt) = alt {
        problem.start_at_lower(alt);
    }
    let report = optimize_keeping(&mut problem, opts, observer, kept)?;
    Ok((problem.poses, report))
}

/// χ² cost of the graph at its current poses (every edge weight 1).
pub fn cost(graph: &AnyGraph) -> f64 {
    fn c<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>) -> f64 {
        Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed).cost()
    }
    on_graph!(graph, g => c(g))
}

/// Per edge, `eᵀΩe` at the graph's current poses (unweighted), in file order.
pub fn edge_chi2(graph: &AnyGraph) -> Vec<f64> {
    on_graph!(graph, g => verify::chi2_at(g, &g.poses))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::testutil::square;
    use crate::backend::Basis;
    use crate::geometry::SE2;

    /// The square with a false loop closure and priors: a pose prior on vertex 20 and position
    /// priors on vertices 5, 50 and 70 (the true poses, slightly off), no `FIX`.
    fn square_with_priors<P: Pose<D>, const D: usize>() -> (PoseGraph<P, D>, usize) {
        use crate::geometry::testutil::Rng;
        use crate::geometry::{Matrix, Vector};
        use crate::graph::{Edge, Origin};
        let (mut g, bad) = square::<P, D>(20.0, 9);
        let truth = g.poses.clone(); // dead reckoning: close to the truth
        let mut rng = Rng(5);
        g.edges.push(Edge::prior(
            20,
            truth[20].compose(&rng.pose_noise(0.05)),
            Matrix::<D>::identity() * 50.0,
        ));
        let k = P::SPACE_DIM;
        let info = Matrix::<D>::from_fn(|r, c| if r == c && r < k { 30.0 } else { 0.0 });
        for v in [5, 50, 70] {
            let mut t = Vector::<D>::zeros();
            for a in 0..k {
                t[a] = truth[v].position()[a] + rng.uniform(-0.1, 0.1);
            }
            // a pose with that position and an identity rotation
            let z = P::identity().retract(&t);
            g.edges.push(Edge {
                origin: Origin::PositionPrior { parameter: 0 },
                ..Edge::prior(v, z, info)
            });
        }
        (g, bad.unwrap())
    }

    /// Every registered method runs on a graph with priors and injected false loop closures, keeps
    /// every prior Gaussian (weight 1, accepted) and gives verdicts on loop closures only.
    fn every_method_keeps_priors<P: Pose<D>, const D: usize>(wrap: fn(PoseGraph<P, D>) -> AnyGraph) {
        let (g, bad) = square_with_priors::<P, D>();
        let priors = g.priors();
        assert_eq!(priors.len(), 4);
        let lcs = g.num_loop_closures();
        let any = wrap(g.clone());
        let l2 = run(&any, "l2", &[], &mut |_| true).unwrap();
        for m in registry() {
            let out = run(&any, m.name, &[], &mut |_| true)
                .unwrap_or_else(|e| panic!("{} {}: {e}", P::NAME, m.name));
            for &k in &priors {
                assert!(out.accepted[k], "{} {}: prior {k} rejected", P::NAME, m.name);
                assert_eq!(out.weights[k], 1.0, "{} {}: prior {k}", P::NAME, m.name);
            }
            if let Some(t) = out.diagnostics.as_ref().and_then(|d| d.tests()) {
                assert_eq!(t.lcs.len(), lcs, "{} {}", P::NAME, m.name);
            }
            if !["l2", "huber", "cauchy"].contains(&m.name) {
                assert!(
                    !out.accepted[bad],
                    "{} {}: the false loop closure was accepted",
                    P::NAME,
                    m.name
                );
            }
        }
        // no vertex is held: the first vertex moves (it is held without priors)
        let moved = |o: &Outcome| on_graph!(&o.graph, h => h.poses[0].position() != g.poses[0].position());
        assert!(moved(&l2), "{}: vertex 0 was held", P::NAME);
        let mut plain = g.clone();
        plain.edges.retain(|e| !e.is_prior());
        let out = run(&wrap(plain), "l2", &[], &mut |_| true).unwrap();
        assert!(!moved(&out));
    }

    #[test]
    fn every_method_keeps_priors_gaussian_and_unjudged() {
        every_method_keeps_priors::<SE2, 3>(AnyGraph::Planar);
        every_method_keeps_priors::<crate::geometry::SE3, 6>(AnyGraph::Spatial);
    }

    #[test]
    fn run_resolves_parameters_and_reports_them() {
        let (g, bad) = square::<SE2, 3>(20.0, 4);
        let any = AnyGraph::Planar(g);
        let out = run(
            &any,
            "dcs",
            &[("phi".into(), Value::Str("5".into()))],
            &mut |_| true,
        )
        .unwrap();
        assert_eq!(out.params.values[0], ("phi", Value::Float(5.0)));
        let calibration = CalibrationParams::docs().len();
        assert_eq!(out.params.values.len(), 1 + calibration + solver_params().len());
        assert_eq!(out.basis_kind, Basis::Scale);
        assert!(!out.accepted[bad.unwrap()]);
        assert!(out.report.final_cost < out.report.initial_cost);
        let err = |m: &str, p: &[(&str, Value)]| {
            let given: Vec<(String, Value)> = p.iter().map(|(n, v)| (n.to_string(), v.clone())).collect();
            run(&any, m, &given, &mut |_| true).unwrap_err().to_string()
        };
        assert!(err("nope", &[]).contains("unknown method"));
        assert!(err("dcs", &[("sigma", Value::Float(1.0))]).contains("its parameters are: phi"));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(err("dcs", &[("phi", Value::Float(bad))]).contains("> 0"), "{bad}");
            assert!(
                err("huber", &[("scale", Value::Float(bad))]).contains("> 0"),
                "{bad}"
            );
            assert!(
                err("sc", &[("sigma", Value::Float(bad))]).contains("> 0"),
                "{bad}"
            );
        }
        assert!(err("sc", &[("switch", Value::Str("cubic".into()))]).contains("linear | sigmoid"));
        assert!(err("sc", &[("max_iterations", Value::Int(-1))]).contains("integer"));
        assert!(err("sc", &[("fixed_iterations", Value::Str("maybe".into()))]).contains("true or false"));
        // every documented default parses as its kind
        for m in registry() {
            let p = params(m.name, &[]).unwrap();
            if registry::entry(m.name).unwrap().1 == Pipeline::Backend {
                Named::of(&p).unwrap();
            }
            p.solver_options().unwrap();
        }
    }
}
