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
    /// A back-end method's information calibration (`pipeline/calibrate.rs`), when it has one
    /// (`cps+` reports its own in its diagnostics).
    pub calibration: Option<super::cps::Calibration>,
}

impl Outcome {
    /// The same outcome with edge `k` renumbered `to[k]` (`to` a permutation of the edge
    /// indices): the graph's edges, the per-edge arrays and the diagnostics' edge indices (lists
    /// documented as ascending stay ascending). An online replay feeds edges in arrival order and
    /// reports in the file's.
    pub fn reindexed(&self, to: &[usize]) -> Outcome {
        let n = to.len();
        assert_eq!(n, self.weights.len(), "a permutation of every edge");
        let per_edge = |v: &[f64]| {
            let mut out = vec![0.0; n];
            for (k, &x) in v.iter().enumerate() {
                out[to[k]] = x;
            }
            out
        };
        let mut accepted = vec![false; n];
        for (k, &a) in self.accepted.iter().enumerate() {
            accepted[to[k]] = a;
        }
        let graph = crate::map_graph!(&self.graph, g => {
            let mut g = g.clone();
            let mut slots: Vec<Option<_>> = vec![None; n];
            for (k, e) in g.edges.drain(..).enumerate() {
                slots[to[k]] = Some(e);
            }
            g.edges = slots.into_iter().map(|e| e.expect("a permutation")).collect();
            g
        });
        let map_tests = |t: &TestDiagnostics| {
            let mut t = t.clone();
            for lc in &mut t.lcs {
                lc.edge = to[lc.edge];
            }
            for c in &mut t.clusters {
                for m in &mut c.members {
                    *m = to[*m];
                }
            }
            t
        };
        let diagnostics = self.diagnostics.as_ref().map(|d| match d {
            Diagnostics::Cps(t) => Diagnostics::Cps(map_tests(t)),
            Diagnostics::Ofcc(t) => Diagnostics::Ofcc(map_tests(t)),
            Diagnostics::Pcm(s) => {
                let mut s = s.clone();
                let mut rows: Vec<(usize, f64, bool)> = (0..s.loop_closures.len())
                    .map(|i| {
                        (
                            to[s.loop_closures[i]],
                            s.odometry_chi2[i],
                            s.odometry_consistent[i],
                        )
                    })
                    .collect();
                rows.sort_by_key(|r| r.0);
                s.loop_closures = rows.iter().map(|r| r.0).collect();
                s.odometry_chi2 = rows.iter().map(|r| r.1).collect();
                s.odometry_consistent = rows.iter().map(|r| r.2).collect();
                s.kept = s.kept.iter().map(|&k| to[k]).collect();
                s.kept.sort_unstable();
                let mut keep = vec![true; n];
                for (k, &x) in s.keep.iter().enumerate() {
                    keep[to[k]] = x;
                }
                s.keep = keep;
                Diagnostics::Pcm(s)
            }
        });
        Outcome {
            graph,
            report: self.report.clone(),
            params: self.params.clone(),
            weights: per_edge(&self.weights),
            basis_kind: self.basis_kind,
            basis: per_edge(&self.basis),
            accepted,
            diagnostics,
            calibration: self.calibration.clone(),
        }
    }
}
