//! The registry of optimisation methods. Each method takes a graph and returns the
//! optimised poses, the solver's report and a per-edge weight (the verdict's basis).
//! Issue-level methods (robust kernels, switchable constraints, CPS, …) plug in here.

use crate::geometry::Pose;
use crate::graph::{AnyGraph, PoseGraph};
use crate::solve::{optimize, IterationInfo, Observer, Options, Problem, Report};
use crate::Result;

/// Documentation of one parameter: name, unit, default, meaning.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamDoc {
    pub name: &'static str,
    pub unit: &'static str,
    pub default: &'static str,
    pub help: &'static str,
}

/// Documentation of one method.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodDoc {
    pub name: &'static str,
    pub summary: &'static str,
    pub reference: &'static str,
    pub params: Vec<ParamDoc>,
}

/// Parameters every method shares: the solver's.
pub fn solver_params() -> Vec<ParamDoc> {
    vec![
        ParamDoc {
            name: "solver",
            unit: "auto | lm | gn",
            default: "auto",
            help: "auto: Gauss–Newton, falling back to Levenberg–Marquardt when a step fails or raises the \
                   cost after the grace iterations; lm: Levenberg–Marquardt; gn: undamped Gauss–Newton",
        },
        ParamDoc {
            name: "max_iterations",
            unit: "count",
            default: "100",
            help: "most linearisations",
        },
        ParamDoc {
            name: "relative_cost_tolerance",
            unit: "fraction",
            default: "1e-10",
            help: "stop when an accepted step lowers the χ² cost by less than this fraction",
        },
        ParamDoc {
            name: "step_tolerance",
            unit: "m, rad (∞-norm)",
            default: "1e-10",
            help: "stop when the largest step component is below this",
        },
        ParamDoc {
            name: "initial_lambda",
            unit: "1 (relative to diag H)",
            default: "1e-5",
            help: "initial LM damping",
        },
        ParamDoc {
            name: "fixed_iterations",
            unit: "bool",
            default: "false",
            help: "run exactly max_iterations iterations (e.g. the CPS paper's 30 GN iterations)",
        },
        ParamDoc {
            name: "gn_grace_iterations",
            unit: "count",
            default: "5",
            help: "solver auto: first iterations whose Gauss–Newton steps are taken even if the cost rises",
        },
    ]
}

/// Every registered method.
pub fn registry() -> Vec<MethodDoc> {
    vec![MethodDoc {
        name: "l2",
        summary: "plain least squares: every edge Gaussian, every loop closure accepted",
        reference: "Kümmerle et al., g2o, ICRA 2011 (error convention)",
        params: solver_params(),
    }]
}

/// The result of running a method.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The input graph with optimised poses.
    pub graph: AnyGraph,
    pub report: Report,
    /// Final per-edge scale of the information (1 for plain least squares).
    pub weights: Vec<f64>,
}

struct Progress<'f>(&'f mut dyn FnMut(&IterationInfo) -> bool);
impl<P: Pose<D>, const D: usize> Observer<P, D> for Progress<'_> {
    fn after_iteration(&mut self, info: &IterationInfo) -> bool {
        (self.0)(info)
    }
}

fn l2<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<(PoseGraph<P, D>, Report, Vec<f64>)> {
    let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
    let report = optimize(&mut problem, opts, &mut Progress(progress))?;
    let weights = (0..g.edges.len()).map(|k| problem.edge_scale(k)).collect();
    let mut out = g.clone();
    out.poses = problem.poses;
    Ok((out, report, weights))
}

/// Plain least squares (`l2`) from the graph's current poses.
pub fn least_squares(
    graph: &AnyGraph,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    Ok(match graph {
        AnyGraph::Planar(g) => {
            let (g, report, weights) = l2(g, opts, progress)?;
            Outcome {
                graph: AnyGraph::Planar(g),
                report,
                weights,
            }
        }
        AnyGraph::Spatial(g) => {
            let (g, report, weights) = l2(g, opts, progress)?;
            Outcome {
                graph: AnyGraph::Spatial(g),
                report,
                weights,
            }
        }
    })
}

/// χ² cost of the graph at its current poses (every edge weight 1).
pub fn cost(graph: &AnyGraph) -> f64 {
    fn c<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>) -> f64 {
        Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed).cost()
    }
    match graph {
        AnyGraph::Planar(g) => c(g),
        AnyGraph::Spatial(g) => c(g),
    }
}
