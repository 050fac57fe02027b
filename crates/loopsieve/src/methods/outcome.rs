//! What running a method returns.

use super::params::Params;
use crate::graph::AnyGraph;
use crate::solve::Report;

/// What a loop closure's verdict is read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Basis {
    /// The information weight (l2, M-estimators).
    Weight,
    /// The DCS residual scale s (weight = s²).
    Scale,
    /// The switch value f(s) (weight = f(s)²).
    Switch,
}

impl Basis {
    pub fn name(self) -> &'static str {
        match self {
            Basis::Weight => "weight",
            Basis::Scale => "scale",
            Basis::Switch => "switch",
        }
    }
}

/// The result of running a method.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The input graph with optimised poses.
    pub graph: AnyGraph,
    pub report: Report,
    /// The parameters used, defaults filled in.
    pub params: Params,
    /// Final per-edge scale of the information (1 for plain least squares and for odometry).
    pub weights: Vec<f64>,
    /// What `basis` holds.
    pub basis_kind: Basis,
    /// Per edge: the verdict's basis (odometry: its weight, 1).
    pub basis: Vec<f64>,
    /// Per edge: accepted (odometry always).
    pub accepted: Vec<bool>,
    /// CPS's and OFCC's per-loop-closure tests and clusters (other methods: `None`).
    pub diagnostics: Option<crate::cps::Diagnostics>,
}
