//! The registry: every method by name, in the order `loopsieve methods` lists them, with its
//! documentation and the [`Pipeline`] it runs as.

use crate::backend;
use crate::params::MethodDoc;
use crate::{Error, Result};

/// How a registered method runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pipeline {
    /// A back-end alone, from the graph's poses.
    Backend,
    /// PCM's selection, then `backend` on odometry + the kept loop closures.
    Pcm { backend: &'static str },
    /// CPS: stage A's selection, stage B's penalty-scaled switchable constraints, then (option
    /// `final_optimization`) least squares on the accepted graph.
    Cps,
    /// `cps+`: `cps`, `dcs` and `sc` second opinions, each verified ([`super::verify`]), the lowest
    /// truncated cost kept.
    CpsPlus,
    /// OFCC: the walk's selection, then (option `final_optimization`) least squares.
    Ofcc,
}

/// The back-end methods with the information calibration ([`super::calibrate`]; the PCM
/// pipelines have it too, PCM's χ² tests assume calibrated information): those whose parameters
/// are in units of calibrated χ² or σ. Not `l2` (scaling the information does not move its
/// optimum), not `tukey` (garage with 20 % aliasing outliers: exact without, 0.88 m with 686 true
/// loop closures rejected calibrated — its hard cut-off rejects garage's true loop closures of
/// larger residual), not `maxmix` (garage with 20 % random outliers, information × 447: ATE 102 →
/// 153 m, 760 true loop closures rejected), not `cps` (the paper's procedure; `cps+` calibrates
/// its own way).
const CALIBRATED: &[&str] = &["huber", "cauchy", "geman-mcclure", "welsch", "gnc", "dcs", "sc"];

/// Every method with its pipeline, in listing order. A new back-end is one line here; a
/// pipeline built on the back-ends registered so far (pcm+X) follows from them.
fn entries() -> Vec<(MethodDoc, Pipeline)> {
    let mut docs = vec![backend::l2::doc()];
    docs.extend(backend::mestimator::docs());
    docs.push(backend::maxmix::doc());
    docs.push(backend::gnc::doc());
    docs.push(backend::dcs::doc());
    docs.push(backend::switchable::doc());
    let mut pcm = super::pcm::method_docs(&docs);
    let calibrated = (docs.iter_mut().filter(|d| CALIBRATED.contains(&d.name))).chain(pcm.iter_mut());
    for d in calibrated {
        // before the solver's parameters
        let at = d.params.len() - crate::params::solver_params().len();
        d.params
            .splice(at..at, super::calibrate::CalibrationParams::docs());
    }
    let mut out: Vec<(MethodDoc, Pipeline)> = docs.into_iter().map(|d| (d, Pipeline::Backend)).collect();
    for d in pcm {
        let backend = d.name.strip_prefix("pcm+").unwrap_or("l2");
        out.push((d, Pipeline::Pcm { backend }));
    }
    let [cps, ofcc] = super::cps::method_docs();
    out.push((cps, Pipeline::Cps));
    out.push((super::cps_plus::method_doc(), Pipeline::CpsPlus));
    out.push((ofcc, Pipeline::Ofcc));
    out
}

/// Every registered method's documentation, in the order `loopsieve methods` lists them.
pub fn registry() -> Vec<MethodDoc> {
    entries().into_iter().map(|(d, _)| d).collect()
}

/// The registry entry of `name` and its pipeline.
pub(crate) fn entry(name: &str) -> Result<(MethodDoc, Pipeline)> {
    let all = entries();
    let names: Vec<&str> = all.iter().map(|(m, _)| m.name).collect();
    let names = names.join(", ");
    all.into_iter()
        .find(|(m, _)| m.name == name)
        .ok_or_else(|| Error::Parameter(format!("unknown method {name:?}; available: {names}")))
}

/// The registry entry of `name`.
pub fn describe(name: &str) -> Result<MethodDoc> {
    entry(name).map(|(d, _)| d)
}
