//! The pose graph: vertices (poses with their ids as given, kept ascending and mapped to dense
//! indices `0..N`) and edges (relative-pose measurements with information matrices), each with
//! its [`Role`].
//!
//! Roles are data: readers assign them by [`Role::by_order`] — an edge from the vertex at index
//! `k` to the one at index `k + 1` (consecutive in ascending id order, whatever the ids are:
//! gaps, an offset, negative or robot-prefixed keys) is odometry, every other edge a loop
//! closure — and a caller may set any edge's role explicitly. A prior (a unary edge: an absolute
//! pose or position measurement of one vertex) has `from == to` and the role [`Role::Prior`].

use crate::geometry::{Matrix, Pose, SE2, SE3};
use crate::{Error, Result};
use std::collections::HashMap;

/// What an edge is to the robust methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// A step of the odometry chain: Gaussian, always kept, used to initialise and to predict.
    Odometry,
    /// A loop closure: judged by the robust methods, each gets a verdict.
    LoopClosure,
    /// A loop closure known to be correct: Gaussian and always kept like odometry, but not part
    /// of the odometry chain, and not judged.
    KnownInlier,
    /// A prior: a unary edge (`from == to`) measuring the absolute pose (or position) of one
    /// vertex. Gaussian and always kept, never judged, not a chain step; without `FIX` vertices
    /// the priors fix the gauge (no vertex is held).
    Prior,
}

impl Role {
    /// Every role, in the order of [`Role::code`].
    pub const ALL: [Role; 4] = [Role::Odometry, Role::LoopClosure, Role::KnownInlier, Role::Prior];

    /// The readers' rule: odometry when `to` is the vertex right after `from` in ascending id
    /// order (dense indices `to == from + 1`), a prior when `from == to` (a unary edge), else a
    /// loop closure. Priors are edges, not vertices: they do not change which vertices are
    /// consecutive.
    pub fn by_order(from: usize, to: usize) -> Role {
        if from.checked_add(1) == Some(to) {
            Role::Odometry
        } else if from == to {
            Role::Prior
        } else {
            Role::LoopClosure
        }
    }

    /// `odometry`, `loop_closure`, `known_inlier`, `prior`.
    pub fn name(self) -> &'static str {
        match self {
            Role::Odometry => "odometry",
            Role::LoopClosure => "loop_closure",
            Role::KnownInlier => "known_inlier",
            Role::Prior => "prior",
        }
    }

    /// 0, 1, 2, 3 (the bindings' array encoding).
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(code: u8) -> Option<Role> {
        Role::ALL.get(code as usize).copied()
    }

    pub fn from_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }
}

/// What the file said about an edge beyond its measurement and information: the line it came
/// from, so that a writer can say it back, and the robust-extension values of Vertigo's files.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Origin {
    /// A plain edge (g2o's `EDGE_SE2` / `EDGE_SE3:QUAT`, TORO's, or one built in code).
    Plain,
    /// A pose prior: g2o's `EDGE_PRIOR_SE2`, or `EDGE_SE3_PRIOR` with the id of its
    /// `PARAMS_SE3OFFSET` parameter (`parameter`, 0 in 2D).
    PosePrior { parameter: i64 },
    /// A position prior (GPS-like): g2o's `EDGE_PRIOR_SE2_XY` or `EDGE_SE3_XYZ_PRIOR` (with its
    /// parameter id). Kept as a pose prior with an identity rotation and a zero rotational
    /// information block.
    PositionPrior { parameter: i64 },
    /// Vertigo's switchable loop closure (`EDGE_SE2_SWITCHABLE` / `EDGE_SE3_SWITCHABLE`): its
    /// switch's id, the switch vertex's initial value and, when the file has an
    /// `EDGE_SWITCH_PRIOR` for it, that prior's mean and information (1/σ²).
    Switchable {
        switch: i64,
        initial: f64,
        prior: Option<(f64, f64)>,
    },
    /// Vertigo's max-mixture loop closure (`EDGE_SE2_MAXMIX`) with the weight of its null
    /// hypothesis (the information scale of the wide mode).
    MaxMixture { weight: f64 },
}

/// One relative-pose measurement: the pose of `to` in the frame of `from`; or, when
/// `from == to` and the role is [`Role::Prior`], the absolute pose of that vertex.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge<P, const D: usize> {
    /// Index of the source vertex in [`PoseGraph::poses`] (not its id).
    pub from: usize,
    /// Index of the target vertex (`from` for a prior).
    pub to: usize,
    pub measurement: P,
    /// Information matrix (inverse covariance) in the tangent order of [`crate::geometry`].
    /// Positive definite, except that a position prior's rotational rows and columns are zero.
    pub information: Matrix<D>,
    pub role: Role,
    /// Where the edge came from ([`Origin::Plain`] unless a reader says otherwise).
    pub origin: Origin,
}

impl<P, const D: usize> Edge<P, D> {
    /// An edge whose role follows the readers' rule ([`Role::by_order`]; `from == to` is a
    /// prior).
    pub fn new(from: usize, to: usize, measurement: P, information: Matrix<D>) -> Self {
        Edge {
            from,
            to,
            measurement,
            information,
            role: Role::by_order(from, to),
            origin: Origin::Plain,
        }
    }

    /// A pose prior on vertex `vertex` (index): its absolute pose `measurement`.
    pub fn prior(vertex: usize, measurement: P, information: Matrix<D>) -> Self {
        Edge {
            from: vertex,
            to: vertex,
            measurement,
            information,
            role: Role::Prior,
            origin: Origin::PosePrior { parameter: 0 },
        }
    }

    /// A prior (unary edge).
    pub fn is_prior(&self) -> bool {
        self.role == Role::Prior
    }

    /// A step of the odometry chain.
    pub fn is_odometry(&self) -> bool {
        self.role == Role::Odometry
    }

    /// Judged by the robust methods (not odometry, not a known inlier).
    pub fn is_loop_closure(&self) -> bool {
        self.role == Role::LoopClosure
    }
}

/// A pose graph of poses `P` with tangent dimension `D`.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraph<P, const D: usize> {
    /// Ids of the vertices as given, strictly increasing; `poses[k]` is vertex `ids[k]`.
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

/// The 2D/3D dispatch point: evaluates `$body` with `$g` bound to the graph inside the
/// [`AnyGraph`] `$any` (a reference gives a reference), once per pose type, so generic code over
/// [`PoseGraph<P, D>`] serves both.
///
/// ```
/// use loopsieve::{on_graph, AnyGraph, Graph2};
/// let any = AnyGraph::Planar(Graph2::new());
/// assert_eq!(on_graph!(&any, g => g.edges.len()), 0);
/// ```
#[macro_export]
macro_rules! on_graph {
    ($any:expr, $g:ident => $body:expr) => {
        match $any {
            $crate::graph::AnyGraph::Planar($g) => $body,
            $crate::graph::AnyGraph::Spatial($g) => $body,
        }
    };
}

/// As [`on_graph!`], with `$body` giving a graph of the same pose type, wrapped back into the
/// variant it came from.
#[macro_export]
macro_rules! map_graph {
    ($any:expr, $g:ident => $body:expr) => {
        match $any {
            $crate::graph::AnyGraph::Planar($g) => $crate::graph::AnyGraph::Planar($body),
            $crate::graph::AnyGraph::Spatial($g) => $crate::graph::AnyGraph::Spatial($body),
        }
    };
}

impl From<Graph2> for AnyGraph {
    fn from(g: Graph2) -> Self {
        AnyGraph::Planar(g)
    }
}

impl From<Graph3> for AnyGraph {
    fn from(g: Graph3) -> Self {
        AnyGraph::Spatial(g)
    }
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
        on_graph!(self, g => g.poses.len())
    }
    pub fn num_edges(&self) -> usize {
        on_graph!(self, g => g.edges.len())
    }
    /// Vertex ids, ascending.
    pub fn ids(&self) -> &[i64] {
        on_graph!(self, g => &g.ids)
    }
    /// Every edge's role, in edge order.
    pub fn roles(&self) -> Vec<Role> {
        on_graph!(self, g => g.edges.iter().map(|e| e.role).collect())
    }
    /// Sets every edge's role (one per edge, in edge order).
    pub fn set_roles(&mut self, roles: &[Role]) -> Result<()> {
        on_graph!(self, g => g.set_roles(roles))
    }
    /// Every edge's origin, in edge order.
    pub fn origins(&self) -> Vec<Origin> {
        on_graph!(self, g => g.edges.iter().map(|e| e.origin).collect())
    }
    /// [`PoseGraph::scale_information`].
    pub fn scale_information(&mut self, factor: f64) {
        on_graph!(self, g => g.scale_information(factor))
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

    /// Sets every edge's role (one per edge, in edge order). An odometry edge that does not join
    /// consecutive vertices is kept Gaussian but is no step of the odometry chain. A prior is an
    /// edge of one vertex: [`Role::Prior`] is refused for an edge between two vertices, and any
    /// other role for a prior.
    pub fn set_roles(&mut self, roles: &[Role]) -> Result<()> {
        if roles.len() != self.edges.len() {
            return Err(Error::Graph(format!(
                "{} roles given for {} edges; expected one role per edge",
                roles.len(),
                self.edges.len()
            )));
        }
        for (k, (e, &r)) in self.edges.iter().zip(roles).enumerate() {
            let unary = e.from == e.to;
            if unary != (r == Role::Prior) {
                let (a, b) = self.edge_ids(k);
                return Err(Error::Graph(if unary {
                    format!(
                        "edge {k} ({a} → {b}) is a prior (an edge of one vertex) and cannot be given the \
                         role {}; expected the role prior for it",
                        r.name()
                    )
                } else {
                    format!(
                        "edge {k} ({a} → {b}) joins two vertices and cannot be a prior; expected the \
                         role prior only for an edge of one vertex (from == to)"
                    )
                }));
            }
        }
        for (e, &r) in self.edges.iter_mut().zip(roles) {
            e.role = r;
        }
        Ok(())
    }

    /// Indices of the priors (edges with [`Role::Prior`]), in edge order.
    pub fn priors(&self) -> Vec<usize> {
        (0..self.edges.len())
            .filter(|&k| self.edges[k].is_prior())
            .collect()
    }

    pub fn num_priors(&self) -> usize {
        self.edges.iter().filter(|e| e.is_prior()).count()
    }

    /// Multiplies every edge's information by `factor` (its covariance by 1 / `factor`).
    pub fn scale_information(&mut self, factor: f64) {
        for e in &mut self.edges {
            e.information *= factor;
        }
    }

    /// Indices of the loop closures (edges with [`Role::LoopClosure`]), in edge order.
    pub fn loop_closures(&self) -> Vec<usize> {
        (0..self.edges.len())
            .filter(|&k| self.edges[k].is_loop_closure())
            .collect()
    }

    /// Map from file id to vertex index.
    pub fn index_of(&self) -> HashMap<i64, usize> {
        self.ids.iter().enumerate().map(|(k, &id)| (id, k)).collect()
    }

    pub fn num_loop_closures(&self) -> usize {
        self.edges.iter().filter(|e| e.is_loop_closure()).count()
    }

    /// Edge `k` as vertex ids `(from, to)`.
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
