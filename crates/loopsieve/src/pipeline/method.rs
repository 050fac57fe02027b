//! Every method with its typed parameters: the Rust caller's way to name a method without
//! strings ([`run_method`]).

use super::Outcome;
use crate::backend::dcs::DcsParams;
use crate::backend::gnc::GncParams;
use crate::backend::maxmix::MaxMixParams;
use crate::backend::mestimator::{Kernel, MEstimatorParams};
use crate::backend::switchable::SwitchableParams;
use crate::graph::AnyGraph;
use crate::params::{SolverParams, Value};
use crate::select::pcm::PcmParams;
use crate::solve::IterationInfo;
use crate::Result;

pub use super::calibrate::CalibrationParams;
pub use super::cps::{CpsParams, OfccParams};
pub use super::cps_plus::CpsPlusParams;

/// A registered method and its own parameters (the solver's are passed beside it).
///
/// ```
/// use loopsieve::methods::{DcsParams, Method};
/// let m = Method::Dcs(DcsParams { phi: 5.0 });
/// assert_eq!(m.name(), "dcs");
/// assert_eq!(Method::Cps(Default::default()).name(), "cps");
/// ```
#[derive(Clone, Debug, PartialEq)]
pub enum Method {
    L2,
    MEstimator(Kernel, MEstimatorParams),
    Dcs(DcsParams),
    MaxMix(MaxMixParams),
    Sc(SwitchableParams),
    Gnc(GncParams),
    /// PCM's selection, then least squares.
    Pcm(PcmParams),
    /// PCM's selection, then GNC (GNC's `confidence` is `gnc_confidence` in the registry).
    PcmGnc(PcmParams, GncParams),
    Cps(CpsParams),
    /// `cps` with its parameters, then `cps+`'s verification and second opinion.
    CpsPlus(CpsParams, CpsPlusParams),
    Ofcc(OfccParams),
}

impl Method {
    /// The registry name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::L2 => "l2",
            Method::MEstimator(k, _) => k.name(),
            Method::Dcs(_) => "dcs",
            Method::MaxMix(_) => "maxmix",
            Method::Sc(_) => "sc",
            Method::Gnc(_) => "gnc",
            Method::Pcm(_) => "pcm",
            Method::PcmGnc(..) => "pcm+gnc",
            Method::Cps(_) => "cps",
            Method::CpsPlus(..) => "cps+",
            Method::Ofcc(_) => "ofcc",
        }
    }

    /// The method's own parameter values under their registry names.
    pub fn values(&self) -> Vec<(&'static str, Value)> {
        match self {
            Method::L2 => Vec::new(),
            Method::MEstimator(_, p) => p.values(),
            Method::Dcs(p) => p.values(),
            Method::MaxMix(p) => p.values(),
            Method::Sc(p) => p.values(),
            Method::Gnc(p) => p.values(),
            Method::Pcm(p) => p.values(),
            Method::PcmGnc(p, g) => {
                let mut v = p.values();
                v.extend(
                    g.values()
                        .into_iter()
                        .map(|(n, x)| (super::pcm::renamed("gnc", n).unwrap_or(n), x)),
                );
                v
            }
            Method::Cps(p) => p.values(),
            Method::CpsPlus(c, p) => {
                let mut v = c.values();
                v.extend(p.values());
                v
            }
            Method::Ofcc(p) => p.values(),
        }
    }
}

/// Runs `method` with the solver settings `solver` on `graph` from its current poses; the same
/// as [`super::run`] with the method's name and these values (a method with the information
/// calibration at its defaults: [`run_method_calibrated`] sets them).
pub fn run_method(
    graph: &AnyGraph,
    method: &Method,
    solver: &SolverParams,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    run_with(graph, method, solver, Vec::new(), progress)
}

/// [`run_method`] with the information calibration's parameters `calibration` (for the methods
/// that have them: `cps+`, `dcs`, `sc`, `gnc`, `pcm+gnc` and the M-estimators; an error for the
/// others).
pub fn run_method_calibrated(
    graph: &AnyGraph,
    method: &Method,
    solver: &SolverParams,
    calibration: &CalibrationParams,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    run_with(graph, method, solver, calibration.values(), progress)
}

fn run_with(
    graph: &AnyGraph,
    method: &Method,
    solver: &SolverParams,
    more: Vec<(&'static str, Value)>,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    let given: Vec<(String, Value)> = (method.values().into_iter())
        .chain(more)
        .chain(solver.values())
        .map(|(n, v)| (n.to_string(), v))
        .collect();
    super::run(graph, method.name(), &given, progress)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::testutil::square;
    use crate::geometry::SE2;

    fn every_method() -> Vec<Method> {
        let mut all = vec![Method::L2];
        all.extend(
            Kernel::ALL
                .into_iter()
                .map(|k| Method::MEstimator(k, MEstimatorParams::of_kernel(k))),
        );
        all.extend([
            Method::MaxMix(MaxMixParams::default()),
            Method::Gnc(GncParams::default()),
            Method::Dcs(DcsParams::default()),
            Method::Sc(SwitchableParams::default()),
            Method::Pcm(PcmParams::default()),
            Method::PcmGnc(PcmParams::default(), GncParams::default()),
            Method::Cps(CpsParams::default()),
            Method::CpsPlus(CpsParams::default(), CpsPlusParams::default()),
            Method::Ofcc(OfccParams::default()),
        ]);
        all
    }

    /// Every registered method has a typed form whose defaults are the documented ones, and
    /// running it typed is running it by name.
    #[test]
    fn typed_methods_are_the_registered_ones() {
        let names: Vec<&str> = super::super::registry().iter().map(|m| m.name).collect();
        let typed: Vec<&str> = every_method().iter().map(Method::name).collect();
        assert_eq!(names, typed);
        let (g, _) = square::<SE2, 3>(20.0, 3);
        let any = AnyGraph::from(g);
        for m in every_method() {
            let by_name = super::super::params(m.name(), &[]).unwrap();
            let mut values: Vec<(&str, Value)> = m.values();
            values.extend(SolverParams::default().values());
            let mut want = by_name.values.clone();
            let mut got = values.clone();
            want.sort_by(|a, b| a.0.cmp(b.0));
            got.sort_by(|a, b| a.0.cmp(b.0));
            // gnc's own relative_cost_tolerance default differs from the solver's, and some methods
            // have pruning off by default: compare the rest
            let own_default = |n: &str| n == "relative_cost_tolerance" || n == "prune";
            want.retain(|(n, _)| !own_default(n));
            got.retain(|(n, _)| !own_default(n));
            // the calibration's parameters, where a method has them, at their defaults
            let calibration = CalibrationParams::default().values();
            if want.iter().any(|(n, _)| *n == "calibrate_below") {
                got.extend(calibration.iter().cloned());
                got.sort_by(|a, b| a.0.cmp(b.0));
            }
            assert_eq!(want, got, "{}", m.name());
            let a = super::super::run(&any, m.name(), &[], &mut |_| true).unwrap();
            let mut solver = SolverParams::default();
            if let Some(Value::Float(t)) = by_name
                .values
                .iter()
                .find(|(n, _)| *n == "relative_cost_tolerance")
                .map(|(_, v)| v.clone())
            {
                solver.relative_cost_tolerance = t;
            }
            if let Some(Value::Bool(b)) = by_name
                .values
                .iter()
                .find(|(n, _)| *n == "prune")
                .map(|(_, v)| v.clone())
            {
                solver.prune = b;
            }
            let b = run_method(&any, &m, &solver, &mut |_| true).unwrap();
            assert_eq!(a.graph, b.graph, "{}", m.name());
            assert_eq!(a.accepted, b.accepted, "{}", m.name());
            assert_eq!(a.params, b.params, "{}", m.name());
        }
    }
}
