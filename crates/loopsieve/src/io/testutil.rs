//! Random graphs for the round-trip tests, and helpers of the reader tests.

use super::{read_str, ReadOptions, ReadReport};
use crate::geometry::testutil::Rng;
use crate::geometry::{Matrix, SE2, SE3};
use crate::graph::AnyGraph;
use crate::graph::{Edge, Graph2, Graph3, PoseGraph};
use crate::Result;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// A random SPD matrix with non-zero off-diagonal entries of assorted magnitudes.
pub fn random_spd<const D: usize>(rng: &mut Rng) -> Matrix<D> {
    let a = Matrix::<D>::from_fn(|_, _| rng.uniform(-2.0, 2.0));
    let scale = 10f64.powf(rng.uniform(-3.0, 5.0));
    (a * a.transpose() + Matrix::<D>::identity() * 0.1) * scale
}

pub fn random_quaternion(rng: &mut Rng) -> UnitQuaternion<f64> {
    loop {
        let q = Quaternion::new(
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
        );
        if q.norm() > 0.2 {
            return UnitQuaternion::new_normalize(q);
        }
    }
}

/// Ids `start, start + step, …` with odometry between neighbours and `loops` random
/// loop closures, a random `FIX`.
fn skeleton<P: Copy, const D: usize>(
    rng: &mut Rng,
    n: usize,
    loops: usize,
    pose: &mut dyn FnMut(&mut Rng) -> P,
) -> PoseGraph<P, D> {
    let start = rng.uniform(-50.0, 50.0) as i64;
    let step = 1 + (rng.next_u64() % 3) as i64;
    let ids: Vec<i64> = (0..n as i64).map(|k| start + k * step).collect();
    let poses = (0..n).map(|_| pose(rng)).collect();
    let mut edges = Vec::new();
    for k in 0..n - 1 {
        edges.push(Edge::new(k, k + 1, pose(rng), random_spd(rng)));
    }
    for _ in 0..loops {
        let a = (rng.next_u64() % n as u64) as usize;
        let b = (a + 1 + (rng.next_u64() % (n as u64 - 1)) as usize) % n;
        edges.push(Edge::new(a, b, pose(rng), random_spd(rng)));
    }
    let fixed = vec![(rng.next_u64() % n as u64) as usize];
    PoseGraph {
        ids,
        poses,
        edges,
        fixed,
    }
}

pub fn random_graph2(rng: &mut Rng, n: usize, loops: usize) -> Graph2 {
    skeleton(rng, n, loops, &mut |r: &mut Rng| {
        SE2::new(
            r.uniform(-100.0, 100.0),
            r.uniform(-100.0, 100.0),
            r.uniform(-PI, PI),
        )
    })
}

pub fn random_graph3(rng: &mut Rng, n: usize, loops: usize) -> Graph3 {
    skeleton(rng, n, loops, &mut |r: &mut Rng| {
        let t = Vector3::new(
            r.uniform(-100.0, 100.0),
            r.uniform(-100.0, 100.0),
            r.uniform(-1.0, 1.0),
        );
        SE3::new(t, random_quaternion(r))
    })
}

pub fn opts() -> ReadOptions {
    ReadOptions::default()
}

pub fn read(text: &str) -> Result<ReadReport> {
    read_str(text, "t.g2o", None, &opts())
}

/// The error of reading `text` as `t.g2o` (format by content), as `path:line: message`.
pub fn fails(text: &str) -> String {
    match read(text) {
        Ok(r) => panic!("expected an error, got a graph of {} poses", r.graph.num_poses()),
        Err(e) => e.to_string(),
    }
}

pub fn assert_has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message `{msg}` lacks `{p}`");
    }
}

/// An identity information matrix of an `EDGE_SE2` line.
pub const INFO: &str = "1 0 0 1 0 1";

pub fn planar(r: &ReadReport) -> &Graph2 {
    match &r.graph {
        AnyGraph::Planar(g) => g,
        AnyGraph::Spatial(_) => panic!("expected a 2D graph"),
    }
}
