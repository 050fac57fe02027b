//! OFCC (Bai et al., IROS 2018) as the CPS paper's baseline: no clustering; all loop closures are
//! walked in replay order on the whole graph (odometry always present, poses dead-reckoned); before
//! each one the current system (odometry + the loop closures added so far) is optimised with up to
//! `gn_iterations` Gauss–Newton steps, and the loop closure is added iff `|Δf| < χ²_d(confidence)`.
//! Decisions are never revisited. (The `ofcc` pipeline optimises the accepted graph once more at
//! the end, `final_optimization`, unlike the authors' baseline.)
//!
//! The system holds the poses up to the newest one walked so far (plus up to [`CHUNK`] dangling
//! ones, which change nothing) and only the odometry and the accepted loop closures: rejected
//! candidates never enter its structure, so false loop closures add no fill. It is rebuilt after
//! every acceptance (warm-started from the current optimum) and when the walk passes its last pose;
//! a rejected candidate costs only the `d` solves of its test.

use super::cps::consistency::{replay_order, Decision, System, TestSettings, Tester};
use crate::geometry::Pose;
use crate::graph::Edge;
use crate::graph::PoseGraph;
use crate::odometry::Chain;
use crate::Result;
use std::time::Instant;

/// Dangling poses added beyond the newest walked one, so the system is not rebuilt for every pose.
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
    let (mut steps, mut factorizations, mut folds) = (0, 0, 0);
    let mut next = 0;
    while next < order.len() {
        let e = &g.edges[order[next]];
        let need = e.from.max(e.to) + 1;
        if need > horizon {
            let h = need.max(horizon + CHUNK).min(n);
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
        seconds: t0.elapsed().as_secs_f64(),
    })
}
