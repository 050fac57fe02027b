//! Stage B of CPS: switchable constraints with penalty-scaled switch priors and cluster factors.
//!
//! Minimises `Σ_odo ‖e‖²_Ω + Σ_LC f(s_i)² ‖e_i‖²_Ω + Σ_LC (s_i − s₀)²/σ_i² +
//! Σ_clusters Σ_pairs (f(s_i) − f(s_j))²/σ_c²` over the poses and one switch per loop closure that
//! survived stage A (rejected ones get no factor), with `σ_i = σ_ip` for pro-odometry clusters and
//! `σ_against` otherwise, and `σ_c = c_p (D_m − 1)/2` for clusters with `D_m ≥ 2` survivors.

use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::select::cps::{Class, StageA};
use crate::solve::linear::SparseSystem;
use crate::solve::{
    optimize_keeping, Callback, IterationInfo, Options, Problem, Report, ScalarFactor, SwitchFunction,
};
use crate::Result;

/// Stage B's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Penalties {
    pub function: SwitchFunction,
    /// Prior standard deviation of pro-odometry switches (σ_ip).
    pub sigma_pro: f64,
    /// Prior standard deviation of against-odometry and singleton switches.
    pub sigma_against: f64,
    /// c_p.
    pub cluster_penalty: f64,
    pub cluster_factors: bool,
    /// All pairs of a cluster (true) or consecutive ones (in visiting order).
    pub dense: bool,
    /// Dense: the pairs as one factor per switch to an auxiliary cluster mean (the same objective,
    /// [`ScalarFactor::ToMean`]) instead of the pairs themselves.
    pub star: bool,
}

/// The optimised poses, the report and per edge its switch (`None`: odometry or rejected).
pub struct StageB<P> {
    pub poses: Vec<P>,
    pub report: Report,
    pub switch: Vec<Option<f64>>,
    /// Per edge: the switch variable `s` itself (`None`: odometry or rejected).
    pub variable: Vec<Option<f64>>,
    pub weights: Vec<f64>,
    /// Pairs of switches tied by cluster factors (with the cluster mean, the pairs it represents).
    pub cluster_factors: usize,
    /// The analysed structure the solve ended on: the accepted loop closures' blocks are in it
    /// (their switches are far from off), so an online update's final least squares needs no
    /// analysis of its own ([`crate::solve::optimize_keeping`]; `pipeline::cps`).
    pub structure: Option<SparseSystem>,
}

/// What an online session's previous update hands to stage B ([`run`]).
pub struct Warm<'a, P> {
    /// Per edge, a switch variable to start from instead of the prior mean (loop closures without
    /// one start at the mean).
    pub switches: &'a std::collections::HashMap<usize, f64>,
    /// Other poses to start from where stage B's cost is lower there (the previous stage B,
    /// continued).
    pub poses: Option<&'a [P]>,
    /// The structure the previous update ended on: the solve takes it when it holds this one's
    /// pattern ([`crate::solve::optimize_keeping`]: an update that only continues the last needs
    /// no analysis).
    pub structure: Option<SparseSystem>,
}

/// Runs stage B on `graph` (from its current poses, or from `warm.poses` where stage B's cost is
/// lower there) with stage A's verdicts on the loop closures, from `warm`'s switches (a batch run:
/// none).
pub fn run<P: Pose<D>, const D: usize>(
    graph: &PoseGraph<P, D>,
    stage_a: &StageA,
    pen: &Penalties,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    warm: Warm<'_, P>,
) -> Result<StageB<P>> {
    let Warm {
        switches: warm,
        poses: start,
        structure: mut kept,
    } = warm;
    // stage A's rejections get no factor: they leave the structure too (their fill would cost
    // every factorisation)
    let rejected: Vec<bool> = {
        let mut r = vec![false; graph.edges.len()];
        for lc in &stage_a.lcs {
            r[lc.edge] = lc.class.is_none();
        }
        r
    };
    let keep: Vec<bool> = rejected.iter().map(|&r| !r).collect();
    let edges = graph.edges_where(&keep);
    let mut local = vec![None; graph.edges.len()];
    for (i, k) in (0..graph.edges.len()).filter(|&k| keep[k]).enumerate() {
        local[k] = Some(i);
    }
    let mut problem = Problem::new(&graph.ids, graph.poses.clone(), &edges, &graph.fixed);
    problem.switch_function = pen.function;
    let mut var_of_edge: Vec<Option<usize>> = vec![None; graph.edges.len()];
    for lc in &stage_a.lcs {
        if let (Some(class), Some(i)) = (lc.class, local[lc.edge]) {
            let sigma = match class {
                Class::Pro => pen.sigma_pro,
                Class::Against | Class::Singleton => pen.sigma_against,
            };
            let v = problem.add_switch(i, sigma);
            if let Some(&s0) = warm.get(&lc.edge) {
                let (_, (lo, hi)) = pen.function.start_and_bounds();
                problem.scalars[v] = s0.clamp(lo, hi);
            }
            var_of_edge[lc.edge] = Some(v);
        }
    }
    let mut n_factors = 0;
    if pen.cluster_factors {
        for c in &stage_a.clusters {
            let vars: Vec<usize> = c.members.iter().filter_map(|&k| var_of_edge[k]).collect();
            let d = vars.len();
            if d < 2 {
                continue;
            }
            let sigma = pen.cluster_penalty * (d as f64 - 1.0) / 2.0;
            if pen.dense && pen.star {
                // Σ_{i<j} (f_i − f_j)²/σ² = min_m Σ_i (f_i − m)² / (σ²/d): d factors instead of d(d−1)/2,
                // no dense block in the normal equations; m starts at the mean, where both agree
                let start = vars
                    .iter()
                    .map(|&v| pen.function.value(problem.scalars[v]))
                    .sum::<f64>()
                    / d as f64;
                let mean = problem.add_scalar(start, (f64::NEG_INFINITY, f64::INFINITY));
                for &v in &vars {
                    problem.scalar_factors.push(ScalarFactor::ToMean {
                        a: v,
                        mean,
                        sigma: sigma / (d as f64).sqrt(),
                    });
                }
                n_factors += d * (d - 1) / 2;
                continue;
            }
            for i in 0..d {
                let partners = if pen.dense {
                    i + 1..d
                } else {
                    i + 1..(i + 2).min(d)
                };
                for j in partners {
                    problem.scalar_factors.push(ScalarFactor::Difference {
                        a: vars[i],
                        b: vars[j],
                        sigma,
                    });
                    n_factors += 1;
                }
            }
        }
    }
    if let Some(alt) = start {
        problem.start_at_lower(alt);
    }
    let report = optimize_keeping(&mut problem, opts, &mut Callback(progress), &mut kept)?;
    let variable: Vec<Option<f64>> = var_of_edge
        .iter()
        .map(|v| v.map(|s| problem.scalars[s]))
        .collect();
    let switch = variable
        .iter()
        .map(|v| v.map(|s| pen.function.value(s)))
        .collect();
    let weights = local
        .iter()
        .map(|l| l.map_or(0.0, |i| problem.edge_scale(i)))
        .collect();
    Ok(StageB {
        poses: problem.poses,
        report,
        switch,
        variable,
        weights,
        cluster_factors: n_factors,
        structure: kept,
    })
}
