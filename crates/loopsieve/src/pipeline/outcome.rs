//! What running a method returns: the [`Outcome`] and the [`Diagnostics`] of its selector.

use super::cps::TestDiagnostics;
use crate::backend::Basis;
use crate::graph::AnyGraph;
use crate::params::Params;
use crate::select::pcm::PcmSelection;
use crate::solve::Report;

/// What a pipeline's selector (and the back-end that follows it) report beyond the common outcome.
#[derive(Clone, Debug, PartialEq)]
pub enum Diagnostics {
    /// `pcm`, `pcm+X`: the selection (tests, clique, work).
    Pcm(PcmSelection),
    /// `cps`: per loop closure its cluster, tests and switch; the clusters; stage times.
    Cps(TestDiagnostics),
    /// `ofcc`: per loop closure its test in the walk; stage times.
    Ofcc(TestDiagnostics),
}

impl Diagnostics {
    /// The objective-change tests of `cps` and `ofcc` (other selectors: `None`).
    pub fn tests(&self) -> Option<&TestDiagnostics> {
        match self {
            Diagnostics::Cps(t) | Diagnostics::Ofcc(t) => Some(t),
            Diagnostics::Pcm(_) => None,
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
    /// The selector's report (methods without a selector: `None`).
    pub diagnostics: Option<Diagnostics>,
}
