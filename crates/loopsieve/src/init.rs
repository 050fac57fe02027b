//! Initial estimates: dead reckoning along the odometry chain, and a spanning tree that
//! crosses to other odometry segments through loop closures when the chain is broken.

use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::{Error, Result};
use std::collections::VecDeque;

/// How a vertex got its initial value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InitSource {
    Root,
    Odometry,
    LoopClosure,
}

/// Summary of an initialisation.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct InitReport {
    /// Loop closures the spanning tree had to use (0 when the odometry chain is whole).
    pub loop_closures_used: usize,
    /// Number of odometry segments (maximal runs of consecutive ids joined by odometry).
    pub segments: usize,
}

/// Overwrites every pose with the composition of measurements along a spanning tree rooted
/// at vertex index 0 that uses as few loop closures as possible (a 0-1 breadth-first search:
/// odometry edges cost 0, loop closures 1). With an unbroken odometry chain this is plain
/// dead reckoning. Priors are not used. Fails, naming a vertex, when some vertex is not connected
/// to the root.
pub fn spanning_tree<P: Pose<D>, const D: usize>(graph: &mut PoseGraph<P, D>) -> Result<InitReport> {
    let n = graph.poses.len();
    if n == 0 {
        return Ok(InitReport::default());
    }
    // adjacency: (neighbour, edge index, forward?)
    let mut adj: Vec<Vec<(usize, usize, bool)>> = vec![Vec::new(); n];
    for (k, e) in graph.edges.iter().enumerate().filter(|(_, e)| !e.is_prior()) {
        adj[e.from].push((e.to, k, true));
        adj[e.to].push((e.from, k, false));
    }
    let mut dist = vec![usize::MAX; n];
    let mut source = vec![None::<(usize, usize, bool)>; n]; // (parent, edge, forward)
    let mut done = vec![false; n];
    let mut queue = VecDeque::new();
    dist[0] = 0;
    queue.push_back(0usize);
    let mut order = Vec::with_capacity(n);
    while let Some(v) = queue.pop_front() {
        if done[v] {
            continue;
        }
        done[v] = true;
        order.push(v);
        for &(u, k, fwd) in &adj[v] {
            let cost = if graph.edges[k].is_odometry() { 0 } else { 1 };
            let d = dist[v] + cost;
            if !done[u] && d < dist[u] {
                dist[u] = d;
                source[u] = Some((v, k, fwd));
                if cost == 0 {
                    queue.push_front(u);
                } else {
                    queue.push_back(u);
                }
            }
        }
    }
    if let Some(v) = (0..n).find(|&v| !done[v]) {
        return Err(Error::Graph(format!(
            "vertex {} is not connected to vertex {} by any chain of edges: it cannot be initialised \
             (and its pose would be unconstrained)",
            graph.ids[v], graph.ids[0]
        )));
    }
    let mut report = InitReport {
        loop_closures_used: 0,
        segments: 1,
    };
    // count odometry segments cheaply: consecutive indices joined by an odometry edge
    let mut joined = vec![false; n];
    for e in &graph.edges {
        if e.is_odometry() && e.to == e.from + 1 {
            joined[e.from] = true;
        }
    }
    report.segments = 1 + (0..n.saturating_sub(1)).filter(|&k| !joined[k]).count();
    for &v in order.iter().skip(1) {
        let (parent, k, fwd) = source[v].expect("every visited vertex but the root has a parent");
        let e = &graph.edges[k];
        if !e.is_odometry() {
            report.loop_closures_used += 1;
        }
        let z = if fwd {
            e.measurement
        } else {
            e.measurement.inverse()
        };
        graph.poses[v] = graph.poses[parent].compose(&z);
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Matrix, SE2};
    use crate::graph::{Edge, Graph2};

    fn edge(from: usize, to: usize, z: SE2) -> Edge<SE2, 3> {
        Edge::new(from, to, z, Matrix::<3>::identity())
    }

    #[test]
    fn dead_reckoning_and_bridge_through_loop_closure() {
        // 0→1→2 odometry, 3→4 odometry, the segments joined only by a loop closure 4 → 1
        let mut g = Graph2::new();
        g.ids = (0..5).collect();
        g.poses = vec![SE2::new(9.0, 9.0, 1.0); 5];
        g.poses[0] = SE2::new(0.0, 0.0, 0.0);
        let step = SE2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2);
        g.edges = vec![
            edge(0, 1, step),
            edge(1, 2, step),
            edge(3, 4, step),
            edge(4, 1, SE2::new(0.0, 2.0, 0.0)),
        ];
        let r = spanning_tree(&mut g).unwrap();
        assert_eq!(r.loop_closures_used, 1);
        assert_eq!(r.segments, 2);
        let x1 = g.poses[0].compose(&step);
        assert!((g.poses[1].x - x1.x).abs() < 1e-12 && (g.poses[1].y - x1.y).abs() < 1e-12);
        // every edge of the tree is satisfied exactly
        for e in &g.edges[..3] {
            let err = SE2::edge_error(&g.poses[e.from], &g.poses[e.to], &e.measurement);
            assert!(err.norm() < 1e-12);
        }
        let e = &g.edges[3];
        assert!(SE2::edge_error(&g.poses[e.from], &g.poses[e.to], &e.measurement).norm() < 1e-12);
    }

    #[test]
    fn disconnected_vertex_is_named() {
        let mut g = Graph2::new();
        g.ids = vec![0, 1, 7];
        g.poses = vec![SE2::identity(); 3];
        g.edges = vec![edge(0, 1, SE2::new(1.0, 0.0, 0.0))];
        let err = spanning_tree(&mut g).unwrap_err().to_string();
        assert!(err.contains("vertex 7"), "{err}");
    }
}
