//! `gnc`, graduated non-convexity (Yang, Antonante, Tzoumas & Carlone, RA-L 2020) on loop
//! closures, odometry as known inliers: the GNC loop ([`run`], also used by `pcm+gnc`) and the
//! method.
//!
//! Residuals are written as `r² = eᵀΩe` (the edge's χ²) and the inlier threshold `c²` is in the
//! same units (GTSAM's factor error is r²/2 and its `barcSq` is c²/2; the formulas below are
//! invariant under that scaling).

use super::{Backend, Basis, Params, Solved};
use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::params::{with_solver_tolerance, MethodDoc, Range};
use crate::solve::linear::SparseSystem;
use crate::solve::{IterationInfo, Observer, Options, Problem, Report, Solver};
use crate::stats::chi2_quantile;
use crate::{Error, Result};

/// The robust loss GNC graduates to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GncLoss {
    /// Truncated least squares: ρ(r²) = min(r², c²).
    Tls,
    /// Geman–McClure: ρ(r²) = c² r² / (c² + r²).
    Gm,
}

impl GncLoss {
    pub fn name(self) -> &'static str {
        match self {
            GncLoss::Tls => "tls",
            GncLoss::Gm => "gm",
        }
    }

    /// μ₀ from the largest residual of the least-squares solution (the paper's Remark 5):
    /// TLS `c²/(2 r²_max − c²)`, GM `max(1, 2 r²_max / c²)` (below 1 the surrogate would be less
    /// convex than Geman–McClure itself: one solve at μ = 1). `None` when TLS has nothing to do
    /// (every residual already within `c²/2`).
    pub fn initial_mu(self, r2_max: f64, c2: f64) -> Option<f64> {
        match self {
            GncLoss::Tls => {
                let excess = 2.0 * r2_max - c2;
                (excess > 0.0 && excess.is_finite()).then(|| c2 / excess)
            }
            GncLoss::Gm => {
                let mu = 2.0 * r2_max / c2;
                mu.is_finite().then_some(mu.max(1.0))
            }
        }
    }

    /// The next μ: TLS `μ·step` (towards ∞), GM `max(1, μ/step)`.
    pub fn next_mu(self, mu: f64, step: f64) -> f64 {
        match self {
            GncLoss::Tls => mu * step,
            GncLoss::Gm => (mu / step).max(1.0),
        }
    }

    /// The closed-form weight minimising the surrogate at fixed residual (the paper's
    /// eqs. 12 and 14): TLS `1` for `r² ≤ μ/(μ+1) c²`, `0` for `r² ≥ (μ+1)/μ c²`,
    /// `c/r·√(μ(μ+1)) − μ` between; GM `(μc²/(r² + μc²))²`.
    pub fn weight(self, r2: f64, c2: f64, mu: f64) -> f64 {
        let r2 = if r2.is_nan() { f64::INFINITY } else { r2.max(0.0) };
        let w = match self {
            GncLoss::Tls => {
                if r2 <= mu / (mu + 1.0) * c2 {
                    1.0
                } else if r2 >= (mu + 1.0) / mu * c2 {
                    0.0
                } else {
                    (c2 * mu * (mu + 1.0) / r2).sqrt() - mu
                }
            }
            GncLoss::Gm => {
                let m = mu * c2;
                let q = m / (r2 + m);
                q * q
            }
        };
        if w.is_finite() {
            w.clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// GNC settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GncConfig {
    pub loss: GncLoss,
    /// Inlier threshold c² (χ² units).
    pub c2: f64,
    /// μ factor per outer iteration (the paper's 1.4).
    pub mu_step: f64,
    /// Most weighted solves after the first least-squares one.
    pub max_outer_iterations: usize,
    /// Stop when the weighted cost changes by less than this fraction between outer iterations.
    pub cost_tolerance: f64,
    /// TLS: stop when every weight is within this of 0 or 1.
    pub weight_tolerance: f64,
}

/// What a GNC run did, beyond the solver's report.
#[derive(Clone, Debug, PartialEq)]
pub struct GncRun {
    pub report: Report,
    /// Weighted solves after the first least-squares one.
    pub outer_iterations: usize,
    /// μ of the last weighted solve (NaN when GNC stopped after the least-squares solve).
    pub mu: f64,
}

/// Forwards progress with a running iteration count across solves.
struct Counted<'f> {
    offset: usize,
    stopped: bool,
    progress: &'f mut dyn FnMut(&IterationInfo) -> bool,
}

impl<P: Pose<D>, const D: usize> Observer<P, D> for Counted<'_> {
    fn after_iteration(&mut self, info: &IterationInfo) -> bool {
        let mut i = *info;
        i.iteration += self.offset;
        let go = (self.progress)(&i);
        if !go {
            self.stopped = true;
        }
        go
    }
}

fn accumulate(total: &mut Report, r: &Report) {
    total.iterations += r.iterations;
    total.rejected_steps += r.rejected_steps;
    let (t, s) = (&mut total.timings, &r.timings);
    t.setup += s.setup;
    t.linearize += s.linearize;
    t.factorize += s.factorize;
    t.solve += s.solve;
    t.evaluate += s.evaluate;
    t.reanalyze += s.reanalyze;
    total.reanalyses += r.reanalyses;
    total.refinement_rounds += r.refinement_rounds;
    total.factorizations += r.factorizations;
    total.pruned_peak = total.pruned_peak.max(r.pruned_peak);
    total.factor_flops_peak = total.factor_flops_peak.max(r.factor_flops_peak);
    total.factor_threads = total.factor_threads.max(r.factor_threads);
    total.hessian_nnz = r.hessian_nnz;
    total.factor_nnz = r.factor_nnz;
    total.final_cost = r.final_cost;
    total.converged = r.converged;
    total.termination.clone_from(&r.termination);
}

/// Runs GNC on `problem` (weights of `loop_closures` are set; every other edge keeps its
/// weight — the known inliers): a least-squares solve from the current poses, then weighted
/// solves warm-started from the previous one, the weights of the loop closures set in closed
/// form from the previous solve's residuals and μ moved by `mu_step` after each. Stops when the
/// weighted cost changes by less than `cost_tolerance` (relative), when the TLS weights are
/// binary within `weight_tolerance`, after the GM solve at μ = 1, or after
/// `max_outer_iterations`. The problem is left with the poses and weights of the last solve.
pub fn run<P: Pose<D>, const D: usize>(
    problem: &mut Problem<'_, P, D>,
    loop_closures: &[usize],
    cfg: &GncConfig,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<GncRun> {
    let t0 = std::time::Instant::now();
    let mut obs = Counted {
        offset: 0,
        stopped: false,
        progress,
    };
    // the structure follows the weights across the weighted solves (with `prune`): an edge out
    // of it stays out from one solve to the next until its weight rises; every step is the full
    // system's, so the last solve needs no re-run on the full structure
    let mut solver = Solver::new(problem)?;
    let first = solver.optimize(problem, opts, &mut obs)?;
    let mut total = first.clone();
    obs.offset = total.iterations;
    let finish = |mut total: Report, t0: std::time::Instant, outer, mu, why: String| {
        total.termination = why;
        total.timings.total = t0.elapsed().as_secs_f64();
        GncRun {
            report: total,
            outer_iterations: outer,
            mu,
        }
    };
    if obs.stopped {
        return Ok(finish(total, t0, 0, f64::NAN, "stopped by the caller".into()));
    }
    let r2_max = loop_closures
        .iter()
        .map(|&k| problem.edge_chi2(k))
        .fold(0.0, |m: f64, r| if r.is_nan() { f64::INFINITY } else { m.max(r) });
    let Some(mut mu) = cfg.loss.initial_mu(r2_max, cfg.c2) else {
        let why = format!(
            "GNC not needed: largest loop-closure χ² {r2_max:.4e} after least squares gives no μ₀ \
             (threshold c² = {:.4e}); least-squares solution kept",
            cfg.c2
        );
        return Ok(finish(total, t0, 0, f64::NAN, why));
    };
    let mut prev_cost = problem.cost();
    let mut outer = 0;
    let mut why = format!(
        "GNC reached the outer iteration limit ({})",
        cfg.max_outer_iterations
    );
    let mut last_mu = f64::NAN;
    let mut converged = false;
    while outer < cfg.max_outer_iterations {
        for &k in loop_closures {
            problem.weights[k] = cfg.loss.weight(problem.edge_chi2(k), cfg.c2, mu);
        }
        let r = solver.optimize(problem, opts, &mut obs)?;
        accumulate(&mut total, &r);
        obs.offset = total.iterations;
        outer += 1;
        last_mu = mu;
        if obs.stopped {
            why = "stopped by the caller".into();
            break;
        }
        let cost = problem.cost();
        let rel = (cost - prev_cost).abs() / prev_cost.max(1e-7);
        let binary = cfg.loss == GncLoss::Tls
            && loop_closures.iter().all(|&k| {
                let w = problem.weights[k];
                (w - w.round()).abs() <= cfg.weight_tolerance
            });
        let stop = if rel < cfg.cost_tolerance {
            Some(format!(
                "GNC cost converged (relative change {rel:.2e} < {:.1e})",
                cfg.cost_tolerance
            ))
        } else if binary {
            Some("GNC weights binary".to_string())
        } else if cfg.loss == GncLoss::Gm && mu <= 1.0 {
            Some("GNC reached μ = 1".to_string())
        } else {
            None
        };
        if let Some(s) = stop {
            why = s;
            converged = true;
            break;
        }
        mu = cfg.loss.next_mu(mu, cfg.mu_step);
        prev_cost = cost;
    }
    let last_converged = total.converged;
    let why = format!(
        "{why} after {outer} outer iterations (μ = {last_mu:.4e}); last inner solve: {}",
        total.termination
    );
    let mut out = finish(total, t0, outer, last_mu, why);
    out.report.initial_cost = first.initial_cost;
    out.report.final_cost = problem.cost();
    out.report.converged = converged && last_converged;
    Ok(out)
}

crate::choice_param!(GncLoss { Tls => "tls", Gm => "gm" });

crate::typed_params! {
    /// `gnc`'s own parameters (the solver's follow them).
    pub struct GncParams {
        /// tls: truncated least squares min(r², c²); gm: Geman–McClure c²r²/(c² + r²)
        loss: GncLoss = "tls", unit "tls | gm", range Range::Any,
        /// c² = χ² quantile at this probability with d = 3 (2D) or 6 (3D) degrees of freedom, in units of r² = eᵀΩe
        confidence: f64 = "0.99", unit "probability, in (0, 1)", range Range::open(0.0, 1.0),
        /// μ ← μ·step (tls) or max(1, μ/step) (gm) after every weighted solve
        mu_step: f64 = "1.4", unit "factor > 1", range Range::open(1.0, f64::INFINITY),
        /// most weighted solves after the first least-squares one (each solve uses the solver parameters; max_iterations caps each)
        max_outer_iterations: usize = "100", unit "count", range Range::Any,
        /// stop when the weighted χ² changes by less than this fraction between weighted solves
        cost_tolerance: f64 = "1e-5", unit "fraction", range Range::NonNegative,
        /// tls: stop when every loop-closure weight is within this of 0 or 1
        weight_tolerance: f64 = "1e-4", unit "weight, in [0, 0.5)", range Range::Interval { low: 0.0, low_open: false, high: 0.5, high_open: true },
    }
}

pub(crate) fn doc() -> MethodDoc {
    MethodDoc {
        name: "gnc",
        summary: "graduated non-convexity on loop closures (odometry known inliers): weighted least-squares \
                  solves with closed-form weights of a surrogate loss whose parameter μ moves towards the \
                  truncated-least-squares or Geman–McClure loss with threshold c² = χ²_confidence(d)",
        reference:
            "Yang, Antonante, Tzoumas & Carlone: Graduated non-convexity for robust spatial perception: \
                    from non-minimal solvers to global outlier rejection, RA-L 2020",
        verdict: "final weight > 0.5 (the weight of the last weighted solve)",
        params: with_solver_tolerance(
            GncParams::docs(),
            "1e-5",
            "each solve (least squares, then every weighted one) stops when an accepted step lowers the \
             χ² cost by less than this fraction (GTSAM's inner LM default)",
        ),
    }
}

/// The `gnc` method: its settings, c² not yet fixed (it depends on the error dimension).
pub(crate) struct Gnc {
    loss: GncLoss,
    confidence: f64,
    mu_step: f64,
    max_outer: usize,
    cost_tol: f64,
    weight_tol: f64,
}

impl Gnc {
    pub fn of(p: &Params) -> Result<Gnc> {
        Ok(Gnc::new(&GncParams::from_params(p)?))
    }

    pub fn new(p: &GncParams) -> Gnc {
        Gnc {
            loss: p.loss,
            confidence: p.confidence,
            mu_step: p.mu_step,
            max_outer: p.max_outer_iterations,
            cost_tol: p.cost_tolerance,
            weight_tol: p.weight_tolerance,
        }
    }

    /// The settings for errors of dimension `dof`: c² is the χ² quantile at `confidence`.
    pub fn config(&self, dof: usize) -> Result<GncConfig> {
        let c2 = chi2_quantile(self.confidence, dof as f64)
            .ok_or_else(|| Error::Parameter(format!("confidence {}: no χ² quantile", self.confidence)))?;
        Ok(GncConfig {
            loss: self.loss,
            c2,
            mu_step: self.mu_step,
            max_outer_iterations: self.max_outer,
            cost_tolerance: self.cost_tol,
            weight_tolerance: self.weight_tol,
        })
    }
}

impl Backend for Gnc {
    fn basis(&self) -> Basis {
        Basis::Weight
    }

    fn solve_keeping<P: Pose<D>, const D: usize>(
        &self,
        g: &PoseGraph<P, D>,
        opts: &Options,
        progress: &mut dyn FnMut(&IterationInfo) -> bool,
        _kept: &mut Option<SparseSystem>,
    ) -> Result<Solved<P, D>> {
        let cfg = self.config(D)?;
        let lcs = g.loop_closures();
        let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        let run = run(&mut problem, &lcs, &cfg, opts, progress)?;
        Ok(Solved::at(g, problem, run.report, &lcs, |_, _, w| w, |w| w > 0.5))
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{dist, run_on, square};
    use super::*;
    use crate::geometry::{SE2, SE3};
    use crate::graph::AnyGraph;
    use crate::pipeline::{run as run_method, Value};

    #[test]
    fn tls_weights_and_schedule() {
        let c2 = 10.0;
        let l = GncLoss::Tls;
        // μ₀ = c²/(2 r²_max − c²)
        assert_eq!(l.initial_mu(1005.0, c2), Some(10.0 / 2000.0));
        assert_eq!(l.initial_mu(5.0, c2), None); // r²_max ≤ c²/2: nothing to do
        let mut mu = 0.005;
        for _ in 0..3 {
            mu = l.next_mu(mu, 1.4);
        }
        assert!((mu - 0.005 * 1.4f64.powi(3)).abs() < 1e-15);
        // the three regimes, continuity at both bounds
        let mu = 2.0;
        assert_eq!(l.weight(mu / (mu + 1.0) * c2 * 0.999, c2, mu), 1.0);
        assert_eq!(l.weight((mu + 1.0) / mu * c2 * 1.001, c2, mu), 0.0);
        let lo = mu / (mu + 1.0) * c2;
        let hi = (mu + 1.0) / mu * c2;
        assert!(((c2 * mu * (mu + 1.0) / lo).sqrt() - mu - 1.0).abs() < 1e-12);
        assert!(((c2 * mu * (mu + 1.0) / hi).sqrt() - mu).abs() < 1e-12);
        let mid = 0.5 * (lo + hi);
        let w = l.weight(mid, c2, mu);
        assert!((w - ((c2 * mu * (mu + 1.0) / mid).sqrt() - mu)).abs() < 1e-15 && w > 0.0 && w < 1.0);
        // μ → ∞: binary at c²
        assert_eq!(l.weight(0.99 * c2, c2, 1e6), 1.0);
        assert_eq!(l.weight(1.01 * c2, c2, 1e6), 0.0);
        assert_eq!(l.weight(f64::NAN, c2, 1.0), 0.0);
    }

    #[test]
    fn gm_weights_and_schedule() {
        let c2 = 10.0;
        let l = GncLoss::Gm;
        assert_eq!(l.initial_mu(500.0, c2), Some(100.0)); // 2 r²_max / c²
        assert_eq!(l.initial_mu(4.0, c2), Some(1.0)); // μ₀ ≤ 1: one solve at μ = 1
        assert_eq!(l.initial_mu(f64::INFINITY, c2), None);
        // μ ← μ/1.4 down to exactly 1
        let mut mu = 100.0;
        let mut n = 0;
        while mu > 1.0 {
            mu = l.next_mu(mu, 1.4);
            n += 1;
        }
        assert_eq!(mu, 1.0);
        assert_eq!(n, (100f64.ln() / 1.4f64.ln()).ceil() as usize);
        // (μc²/(r² + μc²))²; at μ = 1 Geman–McClure's ρ′ with scale c
        assert!((l.weight(10.0, c2, 1.0) - 0.25).abs() < 1e-15);
        assert_eq!(l.weight(0.0, c2, 3.0), 1.0);
        let k = crate::backend::mestimator::Kernel::GemanMcClure;
        assert!((l.weight(7.0, c2, 1.0) - k.weight(7.0, c2.sqrt())).abs() < 1e-15);
    }

    /// maxmix and gnc (tls, gm) on the square: the 20 m false loop closure is rejected, every
    /// true one kept, odometry untouched, and the trajectory is the clean graph's.
    fn maxmix_gnc_reject_the_false_loop_closure<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 7);
        let bad = bad.unwrap();
        let (clean, _) = square::<P, D>(0.0, 7);
        let c = run_on(&clean, "l2", &[]);
        let configs: [(&str, &[(&str, Value)]); 4] = [
            ("maxmix", &[]),
            ("gnc", &[]),
            ("gnc", &[("loss", Value::Str("gm".into()))]),
            ("gnc", &[("solver", Value::Str("lm".into()))]),
        ];
        for (method, params) in configs {
            let s = run_on(&g, method, params);
            let what = format!("{} {method} {params:?}", P::NAME);
            assert!(!s.accepted[bad], "{what}: false LC accepted ({})", s.weights[bad]);
            assert!(s.report.converged, "{what}: {}", s.report.termination);
            for (k, e) in g.edges.iter().enumerate() {
                if !e.is_loop_closure() {
                    assert_eq!(s.weights[k], 1.0, "{what}");
                } else if k != bad {
                    assert!(s.accepted[k], "{what}: true LC {k} rejected ({})", s.weights[k]);
                }
            }
            let off = s
                .graph
                .poses
                .iter()
                .zip(&c.graph.poses)
                .map(|(a, b)| dist(a.position(), b.position()))
                .fold(0.0, f64::max);
            // maxmix keeps s·Ω = 1e-6·Ω of the outlier: a residual pull of ~2 mm in 3D
            let bound = if method == "maxmix" { 5e-3 } else { 1e-3 };
            assert!(off < bound, "{what}: {off} m from the clean optimum");
            if method == "maxmix" {
                assert_eq!(s.weights[bad], 1e-6, "{what}");
            } else if params.is_empty() {
                assert_eq!(s.weights[bad], 0.0, "{what}: TLS weights are binary");
            }
        }
    }

    #[test]
    fn maxmix_gnc_reject_the_false_loop_closure_2d_3d() {
        maxmix_gnc_reject_the_false_loop_closure::<SE2, 3>();
        maxmix_gnc_reject_the_false_loop_closure::<SE3, 6>();
    }

    /// gnc's μ₀ and the threshold of the χ² confidence; a graph without outliers keeps every LC.
    #[test]
    fn gnc_threshold_and_clean_graph() {
        let (clean, _) = square::<SE2, 3>(0.0, 7);
        for loss in ["tls", "gm"] {
            let s = run_on(&clean, "gnc", &[("loss", Value::Str(loss.into()))]);
            assert!(s.accepted.iter().all(|&a| a), "{loss}");
        }
        let p = crate::pipeline::params("gnc", &[]).unwrap();
        assert_eq!(p.values[0], ("loss", Value::Str("tls".into())));
        assert_eq!(p.values[1], ("confidence", Value::Float(0.99)));
        assert!((chi2_quantile(0.99, 3.0).unwrap() - 11.3449).abs() < 1e-4);
        assert!((chi2_quantile(0.99, 6.0).unwrap() - 16.8119).abs() < 1e-4);
        let any = AnyGraph::Planar(clean);
        let err = |m: &str, name: &str, v: f64| {
            run_method(&any, m, &[(name.into(), Value::Float(v))], &mut |_| true)
                .unwrap_err()
                .to_string()
        };
        for bad in [0.0, 1.0, 1.5, f64::NAN] {
            assert!(err("gnc", "confidence", bad).contains("(0, 1)"), "{bad}");
            assert!(err("maxmix", "null_scale", bad).contains("(0, 1)"), "{bad}");
        }
        assert!(err("gnc", "mu_step", 1.0).contains("(1, ∞)"));
        assert!(err("maxmix", "null_weight", 0.0).contains("(0, 1]"));
        assert!(err("gnc", "weight_tolerance", 0.5).contains("[0, 0.5)"));
    }
}
