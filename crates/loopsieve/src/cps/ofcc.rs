//! OFCC (Bai et al., IROS 2018) as the CPS paper's baseline: no clustering; all loop closures are
//! walked in replay order on the whole graph (odometry always present, poses dead-reckoned); before
//! each one the current system (odometry + the loop closures added so far) is optimised with up to
//! `gn_iterations` Gauss–Newton steps, and the loop closure is added iff `|Δf| < χ²_d(confidence)`.
//! Decisions are never revisited. Unlike the authors' baseline, the accepted graph is optimised
//! once more at the end (`final_optimization`), from the graph's own poses.
//!
//! The system holds the poses up to the newest one walked so far (plus up to [`CHUNK`] dangling
//! ones, which change nothing) and only the odometry and the accepted loop closures: rejected
//! candidates never enter its structure, so false loop closures add no fill. It is rebuilt after
//! every acceptance (warm-started from the current optimum) and when the walk passes its last pose;
//! a rejected candidate costs only the `d` solves of its test.

use super::consistency::{replay_order, System, Tester};
use super::{loop_closures, test_settings, Diagnostics, LcDiagnostics, Typed};
use crate::geometry::Pose;
use crate::graph::Edge;
use crate::graph::PoseGraph;
use crate::methods::Params;
use crate::odometry::Chain;
use crate::solve::{optimize, Callback, IterationInfo, Problem, Report, Timings};
use crate::Result;
use std::time::Instant;

/// Dangling poses added beyond the newest walked one, so the system is not rebuilt for every pose.
pub const CHUNK: usize = 64;

/// Poses `0..horizon` at `estimates`, their odometry and the accepted loop closures.
fn prefix_system<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    horizon: usize,
    estimates: &[P],
    accepted: &[usize],
) -> System<P, D> {
    let mut edges: Vec<Edge<P, D>> = g
        .edges
        .iter()
        .filter(|e| g.is_odometry(e) && e.from.max(e.to) < horizon)
        .cloned()
        .collect();
    edges.extend(accepted.iter().map(|&k| g.edges[k].clone()));
    System {
        ids: g.ids[..horizon].to_vec(),
        initial: estimates[..horizon].to_vec(),
        always: vec![true; edges.len()],
        edges,
    }
}

pub(crate) fn run<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    p: &Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Typed<P, D>> {
    let t0 = Instant::now();
    let settings = test_settings(p, D)?;
    let opts = p.solver_options()?;
    let final_optimization = p.flag("final_optimization")?;
    let chain = Chain::new(g, "OFCC")?;
    let mut order = loop_closures(g);
    let lcs = order.clone();
    replay_order(&g.edges, &mut order);
    let n = g.poses.len();
    let mut accepted: Vec<usize> = Vec::new();
    let mut horizon = 0;
    let mut estimates: Vec<P> = Vec::with_capacity(n);
    let mut decided = vec![None; g.edges.len()];
    let (mut steps, mut factorizations) = (0, 0);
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
        let sys = prefix_system(g, horizon, &estimates, &accepted);
        let mut tester = Tester::new(&sys, settings)?;
        while next < order.len() {
            let k = order[next];
            let e = &g.edges[k];
            if e.from.max(e.to) >= horizon {
                break;
            }
            let d = tester.decide(e)?;
            decided[k] = Some(d);
            next += 1;
            if d.passed {
                accepted.push(k);
                break;
            }
        }
        estimates.clear();
        estimates.extend_from_slice(tester.poses());
        steps += tester.steps;
        factorizations += tester.factorizations;
    }
    let walk_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    // odometry + the accepted loop closures; the rejected ones leave the structure (no fill)
    let mut accepted = vec![true; g.edges.len()];
    for &k in &lcs {
        accepted[k] = decided[k].is_some_and(|d| d.passed);
    }
    let edges = g.edges_where(&accepted);
    let mut problem = Problem::new(&g.ids, g.poses.clone(), &edges, &g.fixed);
    let mut report = if final_optimization {
        optimize(&mut problem, &opts, &mut Callback(progress))?
    } else {
        // the walk's poses, moved into the graph's frame (its vertex 0)
        let origin = g.poses.first().copied().unwrap_or_else(P::identity);
        let mut walked: Vec<P> = estimates.iter().map(|x| origin.compose(x)).collect();
        // poses after the last loop closure: dead reckoning from the last one walked
        for v in walked.len()..n {
            let x = match v {
                0 => origin,
                _ => walked[v - 1].compose(&chain.x[v - 1].between(&chain.x[v])),
            };
            walked.push(x);
        }
        problem.poses = walked;
        let cost = problem.cost();
        Report {
            initial_cost: cost,
            final_cost: cost,
            iterations: 0,
            rejected_steps: 0,
            converged: true,
            termination: "no final optimisation (final_optimization = false)".into(),
            timings: Timings::default(),
            system_dim: 0,
            hessian_nnz: 0,
            factor_nnz: 0,
        }
    };
    let final_seconds = t1.elapsed().as_secs_f64();
    report.timings.setup += walk_seconds;
    report.timings.total = walk_seconds + final_seconds;
    let weights: Vec<f64> = accepted.iter().map(|&a| if a { 1.0 } else { 0.0 }).collect();
    let rows = lcs
        .iter()
        .map(|&k| {
            let d = decided[k].expect("every loop closure is walked");
            LcDiagnostics {
                edge: k,
                cluster: None,
                class: None,
                test: 1,
                ofc: d.ofc,
                score: d.score,
                passed: d.passed,
                switch: None,
            }
        })
        .collect();
    let mut out = g.clone();
    out.poses = problem.poses;
    Ok(Typed {
        graph: out,
        report,
        basis: weights.clone(),
        weights,
        accepted,
        diagnostics: Diagnostics {
            lcs: rows,
            clusters: Vec::new(),
            threshold: settings.threshold,
            stage_seconds: vec![("walk", walk_seconds), ("final optimisation", final_seconds)],
            test_steps: steps,
            test_factorizations: factorizations,
            cluster_factors: 0,
        },
    })
}
