//! Test graphs and helpers shared by the method files' tests.

use super::{Backend, Named, Solved, Value};
use crate::geometry::testutil::Rng;
use crate::geometry::{Matrix, Pose, Vector};
use crate::graph::{Edge, PoseGraph};
use std::f64::consts::FRAC_PI_2;

/// Two laps around a 10 m square (1 m odometry steps with noise), true loop closures from
/// the second lap to the first every 4 poses, and one false loop closure whose measurement
/// is off by `wrong` metres (none if 0). Returns the graph and the false edge's index.
pub(crate) fn square<P: Pose<D>, const D: usize>(wrong: f64, seed: u64) -> (PoseGraph<P, D>, Option<usize>) {
    let mut rng = Rng(seed);
    let mut noise = |scale: f64| rng.pose_noise::<P, D>(scale);
    let n = 80;
    let mut truth = vec![P::identity()];
    for k in 1..n {
        let mut step = Vector::<D>::zeros();
        step[0] = 1.0;
        if k % 10 == 0 {
            step[D - 1] = FRAC_PI_2;
        }
        truth.push(truth[k - 1].compose(&P::exp(&step)));
    }
    let mut g = PoseGraph::<P, D>::new();
    g.ids = (0..n as i64).collect();
    let info = Matrix::<D>::identity() * 100.0;
    for k in 1..n {
        g.edges.push(Edge::new(
            k - 1,
            k,
            truth[k - 1].between(&truth[k]).compose(&noise(0.01)),
            info,
        ));
    }
    for k in (41..n).step_by(4) {
        g.edges.push(Edge::new(
            k,
            k - 40,
            truth[k].between(&truth[k - 40]).compose(&noise(0.01)),
            info,
        ));
    }
    let mut false_lc = None;
    if wrong != 0.0 {
        let mut off = Vector::<D>::zeros();
        off[0] = wrong;
        off[1] = -0.3 * wrong;
        false_lc = Some(g.edges.len());
        g.edges.push(Edge::new(
            67,
            14,
            truth[67].between(&truth[14]).compose(&P::exp(&off)),
            info,
        ));
    }
    g.poses = truth;
    crate::init::spanning_tree(&mut g).unwrap();
    (g, false_lc)
}

/// Runs `method` through the same path as [`super::run`] (parameters resolved, back-end, options).
pub(crate) fn run_on<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    method: &str,
    params: &[(&str, Value)],
) -> Solved<P, D> {
    let given: Vec<(String, Value)> = params.iter().map(|(n, v)| (n.to_string(), v.clone())).collect();
    let p = crate::pipeline::params(method, &given).unwrap();
    let backend = Named::of(&p).unwrap();
    backend
        .solve(g, &p.solver_options().unwrap(), &mut |_| true)
        .unwrap()
}

pub(crate) fn lcs<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>) -> Vec<usize> {
    (0..g.edges.len())
        .filter(|&k| g.edges[k].is_loop_closure())
        .collect()
}

pub(crate) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

pub(crate) fn chi2_at<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, poses: &[P], k: usize) -> f64 {
    let e = &g.edges[k];
    let r = P::edge_error(&poses[e.from], &poses[e.to], &e.measurement);
    r.dot(&(e.information * r))
}
