//! `l2`: plain least squares, every edge Gaussian, every loop closure accepted.

use super::{Backend, Basis, Solved};
use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::params::{solver_params, MethodDoc};
use crate::solve::linear::SparseSystem;
use crate::solve::{optimize_keeping, Callback, IterationInfo, Options, Problem};
use crate::Result;

pub(crate) fn doc() -> MethodDoc {
    MethodDoc {
        name: "l2",
        summary: "plain least squares: every edge Gaussian, every loop closure accepted",
        reference: "Kümmerle et al., g2o, ICRA 2011 (error convention)",
        verdict: "weight > 0.5 (always 1)",
        params: solver_params(),
    }
}

/// Plain least squares.
pub(crate) struct L2;

impl Backend for L2 {
    fn basis(&self) -> Basis {
        Basis::Weight
    }

    fn solve_keeping<P: Pose<D>, const D: usize>(
        &self,
        g: &PoseGraph<P, D>,
        opts: &Options,
        progress: &mut dyn FnMut(&IterationInfo) -> bool,
        kept: &mut Option<SparseSystem>,
    ) -> Result<Solved<P, D>> {
        let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        let report = optimize_keeping(&mut problem, opts, &mut Callback(progress), kept)?;
        Ok(Solved::at(g, problem, report, &[], |_, _, w| w, |b| b > 0.5))
    }
}
