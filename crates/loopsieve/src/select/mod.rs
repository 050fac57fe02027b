//! Selectors: they decide, before a back-end runs, which loop closures go on, and report per
//! loop closure why. PCM ([`pcm`]: odometry and pairwise consistency, maximum clique), CPS's
//! stage A ([`cps`]: clusters tested against the odometry by predicted objective change) and the
//! OFCC walk ([`ofcc`]). The pipelines ([`crate::pipeline`]) put them before a back-end.

pub mod cps;
pub mod ofcc;
pub mod pcm;

use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::Result;

/// What a selection keeps.
pub trait Selected {
    /// Per edge of the graph it was made on: kept (odometry and known inliers always are).
    fn keep(&self) -> &[bool];
}

/// A selector over graphs of pose type `P`.
pub trait Selector<P: Pose<D>, const D: usize> {
    /// The selection with its per-loop-closure report.
    type Selection: Selected;
    /// Selects from `g`'s measurements (its poses are not used).
    fn select(&self, g: &PoseGraph<P, D>) -> Result<Self::Selection>;
}

/// `keep` for a graph's edges: every edge that is not a loop closure, and the loop closures
/// `kept(k)` says.
pub(crate) fn keep_mask<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    kept: impl Fn(usize) -> bool,
) -> Vec<bool> {
    (0..g.edges.len())
        .map(|k| !g.edges[k].is_loop_closure() || kept(k))
        .collect()
}
