//! Iteratively reweighted least squares, shared by the M-estimators, DCS and max-mixtures:
//! before every linearisation each loop closure's information weight is recomputed from its χ²
//! at the current poses; odometry keeps weight 1.

use super::stretch::Stretch;
use super::{Backend, Basis, Solved};
use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::solve::linear::SparseSystem;
use crate::solve::{optimize_keeping, IterationInfo, Observer, Options, Problem};
use crate::Result;

/// A method that reweights loop closures by their χ².
pub(crate) trait Reweighting {
    /// The information weight of a loop closure with this χ² (never NaN; `dof` is the error's
    /// dimension).
    fn weight(&self, chi2: f64, dof: usize) -> f64;
    /// What the verdicts are read from.
    fn basis(&self) -> Basis {
        Basis::Weight
    }
    /// The verdict's basis of a loop closure with this final weight.
    fn basis_of(&self, weight: f64) -> f64 {
        weight
    }
    /// The verdict.
    fn accepts(&self, basis: f64) -> bool {
        basis > 0.5
    }
    /// The cost constant (χ² units) a loop closure at this weight adds (max-mixtures' null
    /// component; 0 for the kernels).
    fn cost_offset(&self, _weight: f64, _dof: usize) -> f64 {
        0.0
    }
    /// The robust loss ρ(χ²) whose reweighting this is (`weight` = ρ′ where ρ is smooth): the
    /// objective the step extrapolation checks.
    fn rho(&self, chi2: f64, dof: usize) -> f64;
    /// The scale of a loop closure this method has switched off, when that is not ~0
    /// (max-mixtures' null component: its information scale); pruning counts a loop closure as
    /// off at or below the larger of this and [`crate::solve::Prune::threshold`].
    fn off_scale(&self) -> f64 {
        0.0
    }
}

/// The weight a kernel gives: never NaN, within [0, 1], 0 for a non-finite value.
pub(crate) fn finite_weight(w: f64) -> f64 {
    if w.is_finite() {
        w.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// A χ² that is NaN (non-finite poses) counts as infinitely large.
fn nan_as_infinite(chi2: f64) -> f64 {
    if chi2.is_nan() {
        f64::INFINITY
    } else {
        chi2
    }
}

struct Reweight<'f, R, P, const D: usize> {
    rule: &'f R,
    loop_closures: &'f [usize],
    is_loop_closure: Vec<bool>,
    progress: &'f mut dyn FnMut(&IterationInfo) -> bool,
    stretch: Stretch<P>,
}

impl<R: Reweighting, P: Pose<D>, const D: usize> Reweight<'_, R, P, D> {
    fn apply(&self, problem: &mut Problem<'_, P, D>) {
        for &k in self.loop_closures {
            problem.weights[k] = self.rule.weight(nan_as_infinite(problem.edge_chi2(k)), D);
        }
    }

    fn offsets(&self, problem: &Problem<'_, P, D>) -> f64 {
        self.loop_closures
            .iter()
            .map(|&k| self.rule.cost_offset(problem.weights[k], D))
            .sum()
    }

    /// Σ odometry χ² + Σ loop closures ρ(χ²) at `poses` (∞ when not finite).
    fn objective(rule: &R, is_loop_closure: &[bool], problem: &Problem<'_, P, D>, poses: &[P]) -> f64 {
        let mut f = 0.0;
        for (k, &lc) in is_loop_closure.iter().enumerate() {
            let chi2 = problem.edge_chi2_at(poses, k);
            f += if lc {
                rule.rho(nan_as_infinite(chi2), D)
            } else {
                chi2
            };
        }
        if f.is_finite() {
            f
        } else {
            f64::INFINITY
        }
    }
}

impl<R: Reweighting, P: Pose<D>, const D: usize> Observer<P, D> for Reweight<'_, R, P, D> {
    fn before_iteration(&mut self, _iteration: usize, problem: &mut Problem<'_, P, D>) {
        let (rule, is_lc) = (self.rule, &self.is_loop_closure);
        self.stretch
            .apply(problem, |p, poses, _| Self::objective(rule, is_lc, p, poses));
        self.apply(problem);
    }
    fn after_iteration(&mut self, info: &IterationInfo) -> bool {
        (self.progress)(info)
    }
}

/// Solves `g` with `rule`'s weights recomputed before every linearisation; the reported costs
/// are at the initial and final weights, with the rule's cost constants.
pub(crate) fn solve<R: Reweighting, P: Pose<D>, const D: usize>(
    rule: &R,
    g: &PoseGraph<P, D>,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    kept: &mut Option<SparseSystem>,
) -> Result<Solved<P, D>> {
    let lcs = g.loop_closures();
    let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
    let mut is_loop_closure = vec![false; g.edges.len()];
    for &k in &lcs {
        is_loop_closure[k] = true;
    }
    let mut observer = Reweight::<R, P, D> {
        rule,
        loop_closures: &lcs,
        is_loop_closure,
        progress,
        stretch: Stretch::new(),
    };
    // weights of the initial state, so that the reported initial cost is the method's
    observer.apply(&mut problem);
    let initial_offset = observer.offsets(&problem);
    let opts = opts.with_off_scale(rule.off_scale());
    let mut report = optimize_keeping(&mut problem, &opts, &mut observer, kept)?;
    // weights, verdicts and cost at the final poses
    observer.apply(&mut problem);
    report.final_cost = problem.cost() + observer.offsets(&problem);
    report.initial_cost += initial_offset;
    Ok(Solved::at(
        g,
        problem,
        report,
        &lcs,
        |_, _, w| rule.basis_of(w),
        |b| rule.accepts(b),
    ))
}

/// Every reweighting rule is a back-end: the shared solve above.
impl<R: Reweighting> Backend for R {
    fn basis(&self) -> Basis {
        Reweighting::basis(self)
    }
    fn solve_keeping<P: Pose<D>, const D: usize>(
        &self,
        g: &PoseGraph<P, D>,
        opts: &Options,
        progress: &mut dyn FnMut(&IterationInfo) -> bool,
        kept: &mut Option<SparseSystem>,
    ) -> Result<Solved<P, D>> {
        solve(self, g, opts, progress, kept)
    }
}

#[cfg(test)]
mod tests {
    use super::super::dcs::Dcs;
    use super::super::testutil::square;
    use super::super::Value;
    use super::*;
    use crate::geometry::{SE2, SE3};
    use crate::solve::optimize;

    /// Plain reweighting, no extrapolation: the reference fixed point.
    struct Plain<'f, R>(&'f R, &'f [usize]);
    impl<R: Reweighting, P: Pose<D>, const D: usize> Observer<P, D> for Plain<'_, R> {
        fn before_iteration(&mut self, _iteration: usize, problem: &mut Problem<'_, P, D>) {
            for &k in self.1 {
                problem.weights[k] = self.0.weight(problem.edge_chi2(k), D);
            }
        }
    }

    /// With the stretched steps, the solve reaches plain reweighting's fixed point (the speed-up
    /// shows on larger graphs: tests/test_methods.py).
    fn same_fixed_point<P: Pose<D>, const D: usize>(wrong: f64, phi: f64) {
        let (g, _) = square::<P, D>(wrong, 11);
        let given = [("phi".to_string(), Value::Float(phi))];
        let dcs = Dcs::of(&crate::pipeline::params("dcs", &given).unwrap()).unwrap();
        let tight = Options {
            relative_cost_tolerance: 0.0,
            step_tolerance: 1e-12,
            max_iterations: 5000,
            ..Options::default()
        };
        let lcs = g.loop_closures();
        let mut plain = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        let reference = optimize(&mut plain, &tight, &mut Plain(&dcs, &lcs)).unwrap();
        let mut calls = 0;
        let ours = solve(
            &dcs,
            &g,
            &tight,
            &mut |_| {
                calls += 1;
                true
            },
            &mut None,
        )
        .unwrap();
        let gap = ours
            .graph
            .poses
            .iter()
            .zip(&plain.poses)
            .map(|(a, b)| a.between(b).log().amax())
            .fold(0.0, f64::max);
        assert!(
            gap < 1e-8,
            "{} {wrong} m, Φ {phi}: {gap} from the plain fixed point",
            P::NAME
        );
        assert!(reference.converged && ours.report.converged);
        assert!(calls > 0 && calls <= ours.report.iterations);
    }

    #[test]
    fn same_fixed_point_as_plain_reweighting_2d_3d() {
        for (wrong, phi) in [(1.5, 5.0), (2.0, 5.0), (3.0, 20.0), (20.0, 1.0)] {
            same_fixed_point::<SE2, 3>(wrong, phi);
            same_fixed_point::<SE3, 6>(wrong, phi);
        }
    }
}
