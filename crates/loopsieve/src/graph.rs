//! The pose graph: vertices (poses with their file ids) and edges (relative-pose
//! measurements with information matrices). An edge is odometry when its target id is its
//! source id plus one; every other edge is a loop closure.

use crate::geometry::{Matrix, Pose, SE2, SE3};
use std::collections::HashMap;

/// One relative-pose measurement: the pose of `to` in the frame of `from`.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge<P, const D: usize> {
    /// Index of the source vertex in [`PoseGraph::poses`] (not its file id).
    pub from: usize,
    /// Index of the target vertex.
    pub to: usize,
    pub measurement: P,
    /// Information matrix (inverse covariance) in the tangent order of [`crate::geometry`].
    pub information: Matrix<D>,
}

/// A pose graph of poses `P` with tangent dimension `D`.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraph<P, const D: usize> {
    /// File ids of the vertices, strictly increasing; `poses[k]` is vertex `ids[k]`.
    pub ids: Vec<i64>,
    pub poses: Vec<P>,
    pub edges: Vec<Edge<P, D>>,
    /// Indices of vertices the file marked `FIX`.
    pub fixed: Vec<usize>,
}

pub type Graph2 = PoseGraph<SE2, 3>;
pub type Graph3 = PoseGraph<SE3, 6>;

/// A 2D or a 3D graph, as read from a file.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyGraph {
    Planar(Graph2),
    Spatial(Graph3),
}

impl AnyGraph {
    /// 2 or 3.
    pub fn dimension(&self) -> usize {
        match self {
            AnyGraph::Planar(_) => 2,
            AnyGraph::Spatial(_) => 3,
        }
    }
    pub fn num_poses(&self) -> usize {
        match self {
            AnyGraph::Planar(g) => g.poses.len(),
            AnyGraph::Spatial(g) => g.poses.len(),
        }
    }
    pub fn num_edges(&self) -> usize {
        match self {
            AnyGraph::Planar(g) => g.edges.len(),
            AnyGraph::Spatial(g) => g.edges.len(),
        }
    }
}

impl<P: Pose<D>, const D: usize> PoseGraph<P, D> {
    /// An empty graph.
    pub fn new() -> Self {
        PoseGraph {
            ids: Vec::new(),
            poses: Vec::new(),
            edges: Vec::new(),
            fixed: Vec::new(),
        }
    }

    /// Copies of the edges with `keep[k]` (e.g. odometry + the accepted loop closures), in order;
    /// edges left out do not enter a solver's structure (no fill), unlike a weight of 0.
    pub fn edges_where(&self, keep: &[bool]) -> Vec<Edge<P, D>> {
        self.edges
            .iter()
            .zip(keep)
            .filter(|(_, &k)| k)
            .map(|(e, _)| e.clone())
            .collect()
    }

    /// True when the edge joins consecutive file ids (`to == from + 1`).
    pub fn is_odometry(&self, e: &Edge<P, D>) -> bool {
        self.ids[e.to] == self.ids[e.from] + 1
    }

    /// Map from file id to vertex index.
    pub fn index_of(&self) -> HashMap<i64, usize> {
        self.ids.iter().enumerate().map(|(k, &id)| (id, k)).collect()
    }

    pub fn num_loop_closures(&self) -> usize {
        self.edges.iter().filter(|e| !self.is_odometry(e)).count()
    }

    /// Edge `k` as file ids `(from, to)`.
    pub fn edge_ids(&self, k: usize) -> (i64, i64) {
        (self.ids[self.edges[k].from], self.ids[self.edges[k].to])
    }

    /// Bounding-box diagonal of the positions: the trajectory's extent.
    pub fn extent(&self) -> f64 {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &self.poses {
            let q = p.position();
            for k in 0..3 {
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
        }
        if self.poses.is_empty() {
            return 0.0;
        }
        (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt()
    }
}

impl<P: Pose<D>, const D: usize> Default for PoseGraph<P, D> {
    fn default() -> Self {
        Self::new()
    }
}
