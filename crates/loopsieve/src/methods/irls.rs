//! Iteratively reweighted least squares, shared by the M-estimators, DCS and max-mixtures:
//! before every linearisation each loop closure's information weight is recomputed from its χ²
//! at the current poses; odometry keeps weight 1.

use super::{loop_closures, Basis, Solved};
use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::solve::{optimize, IterationInfo, Observer, Options, Problem};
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
}

/// The weight a kernel gives: never NaN, within [0, 1], 0 for a non-finite value.
pub(crate) fn finite_weight(w: f64) -> f64 {
    if w.is_finite() {
        w.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

struct Reweight<'f, R> {
    rule: &'f R,
    loop_closures: &'f [usize],
    progress: &'f mut dyn FnMut(&IterationInfo) -> bool,
}

impl<R: Reweighting> Reweight<'_, R> {
    fn apply<P: Pose<D>, const D: usize>(&self, problem: &mut Problem<'_, P, D>) {
        for &k in self.loop_closures {
            let chi2 = problem.edge_chi2(k);
            let chi2 = if chi2.is_nan() { f64::INFINITY } else { chi2 };
            problem.weights[k] = self.rule.weight(chi2, D);
        }
    }

    fn offsets<P: Pose<D>, const D: usize>(&self, problem: &Problem<'_, P, D>) -> f64 {
        self.loop_closures
            .iter()
            .map(|&k| self.rule.cost_offset(problem.weights[k], D))
            .sum()
    }
}

impl<R: Reweighting, P: Pose<D>, const D: usize> Observer<P, D> for Reweight<'_, R> {
    fn before_iteration(&mut self, _iteration: usize, problem: &mut Problem<'_, P, D>) {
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
) -> Result<Solved<P, D>> {
    let lcs = loop_closures(g);
    let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
    let mut observer = Reweight {
        rule,
        loop_closures: &lcs,
        progress,
    };
    // weights of the initial state, so that the reported initial cost is the method's
    observer.apply(&mut problem);
    let initial_offset = observer.offsets(&problem);
    let mut report = optimize(&mut problem, opts, &mut observer)?;
    // weights, verdicts and cost at the final poses
    observer.apply(&mut problem);
    report.final_cost = problem.cost() + observer.offsets(&problem);
    report.initial_cost += initial_offset;
    let weights: Vec<f64> = (0..g.edges.len()).map(|k| problem.edge_scale(k)).collect();
    let mut basis = weights.clone();
    let mut accepted = vec![true; g.edges.len()];
    for &k in &lcs {
        basis[k] = rule.basis_of(weights[k]);
        accepted[k] = rule.accepts(basis[k]);
    }
    let mut out = g.clone();
    out.poses = problem.poses;
    Ok(Solved {
        graph: out,
        report,
        weights,
        basis,
        accepted,
    })
}
