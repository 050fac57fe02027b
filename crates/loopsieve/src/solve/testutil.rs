//! Test problems of the solver tests.

use crate::geometry::testutil::Rng;
use crate::geometry::{Matrix, Pose, Vector};
use crate::graph::{Edge, PoseGraph};

/// A `w × h` grid graph's strictly upper pairs (4-neighbours), sorted by (column, row): a mesh,
/// whose elimination tree has large subtrees under a dense top.
pub fn grid_pairs(w: usize, h: usize) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let v = y * w + x;
            if x + 1 < w {
                pairs.push((v, v + 1));
            }
            if y + 1 < h {
                pairs.push((v, v + w));
            }
        }
    }
    pairs.sort_unstable_by_key(|&(r, c)| (c, r));
    pairs
}

/// A noisy square-ish trajectory with loop closures, and the true poses.
pub fn synthetic<P: Pose<D>, const D: usize>(n: usize, seed: u64) -> (PoseGraph<P, D>, Vec<P>) {
    let mut rng = Rng(seed);
    let mut noise = |scale: f64| rng.pose_noise::<P, D>(scale);
    let mut truth = vec![P::identity()];
    for k in 1..n {
        let mut step = Vector::<D>::zeros();
        step[0] = 1.0;
        step[D - 1] = if k % 10 == 0 { 1.2 } else { 0.05 };
        truth.push(truth[k - 1].compose(&P::exp(&step)));
    }
    let mut g = PoseGraph::<P, D>::new();
    g.ids = (0..n as i64).collect();
    let info = Matrix::<D>::identity() * 50.0;
    for k in 1..n {
        let z = truth[k - 1].between(&truth[k]).compose(&noise(0.02));
        g.edges.push(Edge::new(k - 1, k, z, info));
    }
    for k in (12..n).step_by(3) {
        let j = k - 11;
        let z = truth[k].between(&truth[j]).compose(&noise(0.02));
        g.edges.push(Edge::new(k, j, z, info));
    }
    g.poses = truth.clone();
    crate::init::spanning_tree(&mut g).unwrap();
    (g, truth)
}
