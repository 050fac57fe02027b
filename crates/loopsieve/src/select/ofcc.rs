//! OFCC (Bai et al., IROS 2018) as the CPS paper's baseline: no clustering; all loop closures are
//! walked in replay order on the whole graph (odometry always present, poses dead-reckoned); before
//! each one the current system (odometry + the loop closures added so far) is optimised with up to
//! `gn_iterations` Gauss–Newton steps, and the loop closure is added iff `|Δf| < χ²_d(confidence)`.
//! Decisions are never revisited. (The `ofcc` pipeline optimises the accepted graph once more at
//! the end, `final_optimization`, unlike the authors' baseline.)
//!
//! The system holds the poses up to the newest one walked so far (plus up to [`CHUNK`] dangling
//! ones, which change nothing; with folded updates as many as it holds, so the horizon doubles)
//! and only the odometry and the accepted loop closures: rejected candidates never enter its
//! structure, so false loop closures add no fill. It is re-analysed when an acceptance adds an
//! edge (warm-started from the current optimum) and rebuilt when the walk passes its last pose;
//! a rejected candidate costs only the `d` solves of its test.

use super::cps::consistency::{replay_order, Decision, System, TestSettings, Tester};
use crate::geometry::Pose;
use crate::graph::Edge;
use crate::graph::PoseGraph;
use crate::odometry::Chain;
use crate::Result;
use std::time::Instant;

/// Dangling poses added beyond the newest walked one, so the system is not rebuilt for every pose.
/// A walk that folds accepted loop closures in ([`TestSettings::updates`]) adds at least as many
/// as it holds (the horizon doubles): the fold budget then spans chunk boundaries instead of
/// being cut by a new system every [`CHUNK`] poses.
pub const CHUNK: usize = 64;

/// Poses `0..horizon` at `estimates`, their odometry (and known inliers) and the accepted loop
/// closures (always active), then the loop closures `pending` (graph edge indices) switched off,
/// for the walk to test and activate: edge `always.len() − pending.len() + i` is `pending[i]`.
fn prefix_system<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    horizon: usize,
    estimates: &[P],
    accepted: &[usize],
    pending: &[usize],
) -> System<P, D> {
    let mut edges: Vec<Edge<P, D>> = g
        .edges
        .iter()
        // priors are no part of the walk (it tests loop closures against the odometry): they
        // enter the final least squares
        .filter(|e| !e.is_loop_closure() && !e.is_prior() && e.from.max(e.to) < horizon)
        .cloned()
        .collect();
    edges.extend(accepted.iter().map(|&k| g.edges[k].clone()));
    let mut always = vec![true; edges.len()];
    edges.extend(pending.iter().map(|&k| g.edges[k].clone()));
    always.resize(edges.len(), false);
    System {
        ids: g.ids[..horizon].to_vec(),
        initial: estimates[..horizon].to_vec(),
        always,
        edges,
        chain: false,
    }
}

/// The OFCC walk as a [`super::Selector`], with the tests' `settings`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ofcc {
    pub settings: TestSettings,
}

/// What the walk decided.
#[derive(Clone, Debug, PartialEq)]
pub struct OfccWalk<P> {
    /// Per edge: the test of a loop closure (`None` for other edges).
    pub decided: Vec<Option<Decision>>,
    /// Per edge: not a loop closure, or added by the walk.
    pub keep: Vec<bool>,
    /// The walk's poses in the frame of its first vertex, up to the newest one walked.
    pub estimates: Vec<P>,
    /// The odometry chain's dead-reckoned poses (to extend `estimates` past the last walked pose).
    pub dead_reckoned: Vec<P>,
    /// Gauss–Newton steps and factorisations of the tests.
    pub steps: usize,
    pub factorizations: usize,
    /// Accepted loop closures folded in by low-rank updates ([`TestSettings::updates`]).
    pub folds: usize,
    /// Borderline tests taken again on the re-optimised system ([`TestSettings::recheck`]).
    pub rechecks: usize,
    pub seconds: f64,
}

impl<P> super::Selected for OfccWalk<P> {
    fn keep(&self) -> &[bool] {
        &self.keep
    }
}

impl<P: Pose<D>, const D: usize> super::Selector<P, D> for Ofcc {
    type Selection = OfccWalk<P>;
    fn select(&self, g: &PoseGraph<P, D>) -> Result<OfccWalk<P>> {
        walk(g, self.settings)
    }
}

fn walk<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, settings: TestSettings) -> Result<OfccWalk<P>> {
    let t0 = Instant::now();
    let chain = Chain::new(g, "OFCC")?;
    let mut order = g.loop_closures();
    replay_order(&g.edges, &mut order);
    let n = g.poses.len();
    let mut accepted: Vec<usize> = Vec::new();
    let mut horizon = 0;
    let mut estimates: Vec<P> = Vec::with_capacity(n);
    let mut decided = vec![None; g.edges.len()];
    let (mut steps, mut factorizations, mut folds, mut rechecks) = (0, 0, 0, 0);
    let mut next = 0;
    while next < order.len() {
        let e = &g.edges[order[next]];
        let need = e.from.max(e.to) + 1;
        if need > horizon {
            let chunk = if settings.updates > 0 {
                CHUNK.max(horizon)
            } else {
                CHUNK
            };
            let h = need.max(horizon + chunk).min(n);
            for v in horizon..h {
                let x = match v {
                    0 => chain.x[0],
                    _ => estimates[v - 1].compose(&chain.x[v - 1].between(&chain.x[v])),
                };
                estimates.push(x);
            }
            horizon = h;
        }
        // the loop closures the walk reaches inside this horizon, tested on one system: an
        // accepted one is folded in (settings.updates) or re-optimised before the next test
        let first = next;
        let mut last = next;
        while last < order.len() && g.edges[order[last]].from.max(g.edges[order[last]].to) < horizon {
            last += 1;
        }
        let sys = prefix_system(g, horizon, &estimates, &accepted, &order[first..last]);
        let offset = sys.edges.len() - (last - first);
        let mut tester = Tester::new(&sys, settings)?;
        while next < last {
            let k = order[next];
            let d = tester.test(offset + next - first, false)?;
            decided[k] = Some(d);
            next += 1;
            if d.passed {
                accepted.push(k);
            }
        }
        estimates.clear();
        estimates.extend_from_slice(tester.poses()?);
        steps += tester.steps;
        factorizations += tester.factorizations;
        folds += tester.folds;
        rechecks += tester.rechecks;
    }
    let keep = super::keep_mask(g, |k| decided[k].is_some_and(|d: Decision| d.passed));
    Ok(OfccWalk {
        decided,
        keep,
        estimates,
        dead_reckoned: chain.x,
        steps,
        factorizations,
        folds,
        rechecks,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::super::cps::consistency::tests::chain_graph;
    use super::*;
    use crate::geometry::SE2;

    fn settings(updates: usize) -> TestSettings {
        TestSettings {
            threshold: 7.815,
            max_iterations: 30,
            tolerance: 0.01,
            updates,
            recheck: 0.0,
        }
    }

    /// 500 poses with a revisit every 3 (about 21 loop closures per 64 poses): with a fold
    /// budget of 32, a system of 64 poses would hold too few loop closures to fold any (each
    /// acceptance re-optimised, as without updates). The folded walk's horizon doubles, so it folds
    /// most acceptances, and takes the plain walk's decisions with a fraction of its
    /// factorisations.
    #[test]
    fn a_folded_walk_folds_across_what_were_chunk_boundaries() {
        let lcs: Vec<(usize, usize)> = (50..500).step_by(3).map(|b| (b - 45, b)).collect();
        let g = chain_graph::<SE2, 3>(500, &lcs, 7);
        assert!(lcs.len() * CHUNK / 500 <= 32);
        let plain = walk(&g, settings(0)).unwrap();
        let folded = walk(&g, settings(32)).unwrap();
        assert_eq!(plain.folds, 0);
        assert!(folded.folds * 2 > lcs.len(), "{} of {}", folded.folds, lcs.len());
        assert!(folded.factorizations * 3 < plain.factorizations);
        assert_eq!(plain.keep, folded.keep);
        assert!(plain.keep.iter().all(|&k| k), "every loop closure here is true");
    }
}
