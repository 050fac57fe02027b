//! The least-squares problem over poses and optional scalar variables (switches).
//!
//! Cost (a sum of squared whitened residuals, g2o's χ² convention — GTSAM reports half):
//!
//! ```text
//! Σ_k  w_k · f(s_k)² · e_kᵀ Ω_k e_k        every edge; f(s) = 1 without a switch
//! + Σ   ((s − μ) / σ)²                     scalar priors
//! + Σ   ((f(s_a) − f(s_b)) / σ)²            scalar differences (e.g. cluster ties)
//! ```
//!
//! `w_k` is a per-edge weight a robust method may change between iterations (it scales the
//! information). Anchored poses are constants, which fixes the gauge. A prior (an edge with
//! [`crate::Role::Prior`], `from == to`) contributes `e = err(Z⁻¹·X)` of its one vertex.

use crate::geometry::{Matrix, Pose, Vector};
use crate::graph::Edge;

/// How a switch variable scales its edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SwitchFunction {
    /// `f(s) = s`, with `s` clamped to `[0, 1]` after every update.
    Linear,
    /// `f(s) = 1 / (1 + e^(−s))`.
    Sigmoid,
}

impl SwitchFunction {
    /// The switch's "on" value (its start and its prior's mean) and its bounds: linear 1 in
    /// [0, 1]; sigmoid 10 in [−10, 10].
    pub fn start_and_bounds(self) -> (f64, (f64, f64)) {
        match self {
            SwitchFunction::Linear => (1.0, (0.0, 1.0)),
            SwitchFunction::Sigmoid => (10.0, (-10.0, 10.0)),
        }
    }

    #[inline]
    pub fn value(self, s: f64) -> f64 {
        match self {
            SwitchFunction::Linear => s,
            SwitchFunction::Sigmoid => 1.0 / (1.0 + (-s).exp()),
        }
    }
    #[inline]
    pub fn derivative(self, s: f64) -> f64 {
        match self {
            SwitchFunction::Linear => 1.0,
            SwitchFunction::Sigmoid => {
                let f = self.value(s);
                f * (1.0 - f)
            }
        }
    }
}

/// A residual on scalar variables only.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScalarFactor {
    /// `(s − mean) / sigma`; `sigma` is a standard deviation.
    Prior { var: usize, mean: f64, sigma: f64 },
    /// `(f(s_a) − f(s_b)) / sigma` with `f` the problem's switch function.
    Difference { a: usize, b: usize, sigma: f64 },
    /// `(f(s_a) − m) / sigma` with `m` the plain scalar `mean` (no switch function): a cluster's
    /// all-pairs [`ScalarFactor::Difference`]s as a star, `Σ_{i<j} (f_i − f_j)² / σ² =
    /// min_m Σ_i (f_i − m)² / (σ² / n)` over a cluster of `n`.
    ToMean { a: usize, mean: usize, sigma: f64 },
}

/// A least-squares problem built on the edges of a pose graph.
pub struct Problem<'a, P, const D: usize> {
    pub ids: &'a [i64],
    pub edges: &'a [Edge<P, D>],
    /// Current pose estimates (the solver updates them).
    pub poses: Vec<P>,
    /// Poses held constant.
    pub anchored: Vec<bool>,
    /// Per-edge information scale, ≥ 0.
    pub weights: Vec<f64>,
    /// Scalar variable that switches each edge, if any.
    pub edge_switch: Vec<Option<usize>>,
    pub switch_function: SwitchFunction,
    pub scalars: Vec<f64>,
    /// Box bounds applied to each scalar after every update.
    pub scalar_bounds: Vec<(f64, f64)>,
    pub scalar_factors: Vec<ScalarFactor>,
}

impl<'a, P: Pose<D>, const D: usize> Problem<'a, P, D> {
    /// Plain least squares over the graph's edges, anchoring `anchors`; when `anchors` is empty,
    /// vertex 0 — unless the edges include a prior, which then fixes the gauge (nothing is held).
    pub fn new(ids: &'a [i64], poses: Vec<P>, edges: &'a [Edge<P, D>], anchors: &[usize]) -> Self {
        let mut anchored = vec![false; poses.len()];
        if anchors.is_empty() && edges.iter().any(|e| e.is_prior()) {
            // the priors fix the gauge
        } else if anchors.is_empty() {
            if let Some(a) = anchored.first_mut() {
                *a = true;
            }
        } else {
            for &k in anchors {
                anchored[k] = true;
            }
        }
        Problem {
            ids,
            edges,
            anchored,
            weights: vec![1.0; edges.len()],
            edge_switch: vec![None; edges.len()],
            switch_function: SwitchFunction::Linear,
            poses,
            scalars: Vec::new(),
            scalar_bounds: Vec::new(),
            scalar_factors: Vec::new(),
        }
    }

    /// Adds a switch for edge `k` (the switch function [`Problem::switch_function`]): a scalar at
    /// the function's "on" value within its bounds ([`SwitchFunction::start_and_bounds`]), with a
    /// prior of standard deviation `sigma` towards "on"; returns the scalar's index.
    pub fn add_switch(&mut self, k: usize, sigma: f64) -> usize {
        let (start, bounds) = self.switch_function.start_and_bounds();
        let s = self.add_scalar(start, bounds);
        self.edge_switch[k] = Some(s);
        self.scalar_factors.push(ScalarFactor::Prior {
            var: s,
            mean: start,
            sigma,
        });
        s
    }

    /// Adds a scalar variable with bounds; returns its index.
    pub fn add_scalar(&mut self, value: f64, bounds: (f64, f64)) -> usize {
        self.scalars.push(value.clamp(bounds.0, bounds.1));
        self.scalar_bounds.push(bounds);
        self.scalars.len() - 1
    }

    /// `e_kᵀ Ω_k e_k` of edge `k` at the current poses (unweighted, unswitched).
    pub fn edge_chi2(&self, k: usize) -> f64 {
        self.edge_chi2_at(&self.poses, k)
    }

    /// `e_kᵀ Ω_k e_k` of edge `k` at the given poses (unweighted, unswitched).
    pub fn edge_chi2_at(&self, poses: &[P], k: usize) -> f64 {
        let e = &self.edges[k];
        let r = if e.is_prior() {
            P::prior_error(&poses[e.from], &e.measurement)
        } else {
            P::edge_error(&poses[e.from], &poses[e.to], &e.measurement)
        };
        r.dot(&(e.information * r))
    }

    /// The scale `w_k · f(s_k)²` edge `k` currently carries.
    pub fn edge_scale(&self, k: usize) -> f64 {
        let f = match self.edge_switch[k] {
            Some(s) => self.switch_function.value(self.scalars[s]),
            None => 1.0,
        };
        self.weights[k] * f * f
    }

    fn scalar_factor_residual(&self, f: &ScalarFactor, scalars: &[f64]) -> f64 {
        match *f {
            ScalarFactor::Prior { var, mean, sigma } => (scalars[var] - mean) / sigma,
            ScalarFactor::Difference { a, b, sigma } => {
                (self.switch_function.value(scalars[a]) - self.switch_function.value(scalars[b])) / sigma
            }
            ScalarFactor::ToMean { a, mean, sigma } => {
                (self.switch_function.value(scalars[a]) - scalars[mean]) / sigma
            }
        }
    }

    /// Total cost at the given state.
    pub fn cost_at(&self, poses: &[P], scalars: &[f64]) -> f64 {
        let mut c = 0.0;
        for k in 0..self.edges.len() {
            let w = self.weights[k];
            if w == 0.0 {
                continue;
            }
            let f = match self.edge_switch[k] {
                Some(s) => self.switch_function.value(scalars[s]),
                None => 1.0,
            };
            c += w * f * f * self.edge_chi2_at(poses, k);
        }
        for f in &self.scalar_factors {
            let r = self.scalar_factor_residual(f, scalars);
            c += r * r;
        }
        c
    }

    pub fn cost(&self) -> f64 {
        self.cost_at(&self.poses, &self.scalars)
    }

    /// Moves the poses to `alt` when the cost is lower there (an online update continuing a solve
    /// on its own track).
    pub fn start_at_lower(&mut self, alt: &[P]) {
        if self.cost_at(alt, &self.scalars) < self.cost() {
            self.poses = alt.to_vec();
        }
    }

    /// The first vertex (index) that no chain of edges — those not marked in `skip` (`None`:
    /// all) — ties to an anchored vertex or to one with a prior (which ties it to the world
    /// frame like an anchor): its pose is unconstrained by them. `None` when there is none.
    pub(crate) fn ungrounded_vertex(&self, skip: Option<&[bool]>) -> Option<usize> {
        let n = self.poses.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(parent: &mut [usize], mut x: usize) -> usize {
            while parent[x] != x {
                parent[x] = parent[parent[x]];
                x = parent[x];
            }
            x
        }
        for (k, e) in self.edges.iter().enumerate() {
            if skip.is_some_and(|s| s[k]) {
                continue;
            }
            let (a, b) = (find(&mut parent, e.from), find(&mut parent, e.to));
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
        let mut grounded = self.anchored.clone();
        for (k, e) in self.edges.iter().enumerate() {
            if e.is_prior() && !skip.is_some_and(|s| s[k]) {
                grounded[e.from] = true;
            }
        }
        let mut grounded_root = vec![false; n];
        for k in (0..n).filter(|&k| grounded[k]) {
            let r = find(&mut parent, k);
            grounded_root[r] = true;
        }
        (0..n).find(|&k| !grounded_root[find(&mut parent, k)])
    }

    /// Validates indices and values; called by the solver before it starts.
    pub fn check(&self) -> crate::Result<()> {
        use crate::Error;
        if self.anchored.len() != self.poses.len() || self.ids.len() != self.poses.len() {
            return Err(Error::Graph(
                "problem: ids, poses and anchors differ in length".into(),
            ));
        }
        if self.weights.len() != self.edges.len() || self.edge_switch.len() != self.edges.len() {
            return Err(Error::Graph(
                "problem: one weight and one switch slot per edge expected".into(),
            ));
        }
        for (k, e) in self.edges.iter().enumerate() {
            if e.from >= self.poses.len() || e.to >= self.poses.len() || (e.from == e.to) != e.is_prior() {
                return Err(Error::Graph(format!(
                    "edge {k} has invalid endpoints ({}, {})",
                    e.from, e.to
                )));
            }
            if !(self.weights[k].is_finite() && self.weights[k] >= 0.0) {
                return Err(Error::Parameter(format!(
                    "edge {k}: weight {} is not a finite value ≥ 0",
                    self.weights[k]
                )));
            }
            if let Some(s) = self.edge_switch[k] {
                if s >= self.scalars.len() {
                    return Err(Error::Graph(format!("edge {k}: switch {s} does not exist")));
                }
            }
        }
        for f in &self.scalar_factors {
            let (vars, sigma) = match *f {
                ScalarFactor::Prior { var, sigma, .. } => ([var, var], sigma),
                ScalarFactor::Difference { a, b, sigma } => ([a, b], sigma),
                ScalarFactor::ToMean { a, mean, sigma } => ([a, mean], sigma),
            };
            if matches!(*f, ScalarFactor::Difference { a, b, .. } | ScalarFactor::ToMean { a, mean: b, .. } if a == b)
            {
                return Err(Error::Graph(format!(
                    "scalar factor {f:?} ties a variable to itself"
                )));
            }
            if vars.iter().any(|&v| v >= self.scalars.len()) {
                return Err(Error::Graph(format!(
                    "scalar factor {f:?} refers to a missing variable"
                )));
            }
            if !(sigma.is_finite() && sigma > 0.0) {
                return Err(Error::Parameter(format!(
                    "scalar factor {f:?}: sigma must be a finite value > 0"
                )));
            }
        }
        Ok(())
    }
}

/// Where each variable lives in the linear system.
pub(crate) struct Layout {
    /// Column offset of each pose block (`None` if anchored).
    pub pose_offset: Vec<Option<usize>>,
    /// Column of each scalar.
    pub scalar_offset: Vec<usize>,
    pub dim: usize,
}

impl Layout {
    pub fn new<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> Layout {
        let mut off = 0;
        let pose_offset = p
            .anchored
            .iter()
            .map(|&a| {
                if a {
                    None
                } else {
                    off += D;
                    Some(off - D)
                }
            })
            .collect();
        let scalar_offset = (0..p.scalars.len()).map(|k| off + k).collect();
        Layout {
            pose_offset,
            scalar_offset,
            dim: off + p.scalars.len(),
        }
    }

    /// Names the variable of column `c` (for error messages).
    pub fn describe<P: Pose<D>, const D: usize>(&self, p: &Problem<'_, P, D>, c: usize) -> String {
        for (k, o) in self.pose_offset.iter().enumerate() {
            if let Some(o) = *o {
                if c >= o && c < o + D {
                    return format!("vertex {} (tangent component {})", p.ids[k], c - o);
                }
            }
        }
        match self.scalar_offset.iter().position(|&o| o == c) {
            Some(s) => format!("scalar variable {s}"),
            None => format!("column {c}"),
        }
    }
}

/// Linearisation of one edge: the local Hessian and gradient over its (up to) `2D + 1`
/// local variables `[x_from, x_to, s]`.
pub(crate) struct EdgeTerms<const D: usize> {
    pub h_ff: Matrix<D>,
    pub h_ft: Matrix<D>,
    pub h_tt: Matrix<D>,
    pub g_f: Vector<D>,
    pub g_t: Vector<D>,
    /// `(H_fs, H_ts, H_ss, g_s)` when the edge has a switch.
    pub switch: Option<(Vector<D>, Vector<D>, f64, f64)>,
    pub cost: f64,
}

impl<'a, P: Pose<D>, const D: usize> Problem<'a, P, D> {
    pub(crate) fn linearize_edge(&self, k: usize) -> EdgeTerms<D> {
        let e = &self.edges[k];
        let lin = if e.is_prior() {
            // a unary edge: every term lives in the "from" block (h_ft, h_tt, g_t are zero)
            let (error, j) = P::linearize_prior(&self.poses[e.from], &e.measurement);
            crate::geometry::EdgeLinearization {
                error,
                j_from: j,
                j_to: Matrix::<D>::zeros(),
            }
        } else {
            P::linearize_edge(&self.poses[e.from], &self.poses[e.to], &e.measurement)
        };
        let w = self.weights[k];
        let (f, df) = match self.edge_switch[k] {
            Some(s) => {
                let v = self.scalars[s];
                (self.switch_function.value(v), self.switch_function.derivative(v))
            }
            None => (1.0, 0.0),
        };
        let omega = e.information * w;
        let oe = omega * lin.error;
        let chi2 = lin.error.dot(&oe);
        let oj_f = omega * lin.j_from;
        let oj_t = omega * lin.j_to;
        let f2 = f * f;
        let gf_raw = lin.j_from.transpose() * oe;
        let gt_raw = lin.j_to.transpose() * oe;
        let switch = self.edge_switch[k].map(|_| {
            (
                gf_raw * (f * df),
                gt_raw * (f * df),
                df * df * chi2,
                f * df * chi2,
            )
        });
        EdgeTerms {
            h_ff: lin.j_from.transpose() * oj_f * f2,
            h_ft: lin.j_from.transpose() * oj_t * f2,
            h_tt: lin.j_to.transpose() * oj_t * f2,
            g_f: gf_raw * f2,
            g_t: gt_raw * f2,
            switch,
            cost: f2 * chi2,
        }
    }

    /// Residual, Jacobian entries `(var, ∂r/∂var)` of scalar factor `f` at the current state.
    pub(crate) fn linearize_scalar(&self, f: &ScalarFactor) -> (f64, [(usize, f64); 2], usize) {
        let r = self.scalar_factor_residual(f, &self.scalars);
        match *f {
            ScalarFactor::Prior { var, sigma, .. } => (r, [(var, 1.0 / sigma), (var, 0.0)], 1),
            ScalarFactor::Difference { a, b, sigma } => {
                let da = self.switch_function.derivative(self.scalars[a]) / sigma;
                let db = -self.switch_function.derivative(self.scalars[b]) / sigma;
                (r, [(a, da), (b, db)], 2)
            }
            ScalarFactor::ToMean { a, mean, sigma } => {
                let da = self.switch_function.derivative(self.scalars[a]) / sigma;
                (r, [(a, da), (mean, -1.0 / sigma)], 2)
            }
        }
    }
}
