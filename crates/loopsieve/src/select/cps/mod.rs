//! CPS's stage A (Wu & Beltrame, "Cluster-based penalty scaling for robust pose graph
//! optimization", RA-L 2020): the loop closures are clustered ([`clustering`]) and each cluster is
//! tested against the odometry with the predicted objective change ([`consistency`],
//! [`stage_a`]). Stage B is a back-end ([`crate::backend::cps_switchable`]); the `cps` pipeline
//! joins them ([`crate::pipeline`]).
//!
//! Units: `Δf` is a χ² value (the cost is `Σ eᵀΩe`); the Gauss–Newton tolerance of the tests is
//! the Euclidean norm of the step (metres and radians mixed, as the authors' code).

pub mod clustering;
pub mod consistency;
pub mod stage_a;

pub use consistency::TestSettings;
pub use stage_a::{Class, ClusterReport, StageA, TestCache};

use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::odometry::Chain;
use crate::Result;
use std::time::Instant;

/// Stage A as a [`super::Selector`]: clusters with index window `window`, tests with `settings`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageASelector {
    pub window: usize,
    pub settings: TestSettings,
}

impl<P: Pose<D>, const D: usize> super::Selector<P, D> for StageASelector {
    type Selection = StageA;
    fn select(&self, g: &PoseGraph<P, D>) -> Result<StageA> {
        self.select_cached(g, &mut TestCache::default())
    }
}

impl StageASelector {
    /// [`Selector::select`](super::Selector::select), re-using `cache`'s verdicts for clusters
    /// whose members were tested before (same settings, the graph grown by appending).
    pub fn select_cached<P: Pose<D>, const D: usize>(
        &self,
        g: &PoseGraph<P, D>,
        cache: &mut TestCache,
    ) -> Result<StageA> {
        let t0 = Instant::now();
        // the last run's chain, extended (an online update: the graph grew by appending)
        let previous = cache.chain.take().and_then(|c| c.take::<Chain<P, D>>());
        let chain = Chain::extend(g, "CPS", previous)?;
        let lcs = g.loop_closures();
        let chain_seconds = t0.elapsed().as_secs_f64();
        let mut a = stage_a::run(g, &chain, &lcs, self.window, self.settings, cache)?;
        a.chain_seconds = chain_seconds;
        cache.chain = Some(crate::kept::Kept::new(chain));
        Ok(a)
    }
}

impl super::Selected for StageA {
    fn keep(&self) -> &[bool] {
        &self.keep
    }
}
