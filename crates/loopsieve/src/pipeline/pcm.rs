//! The PCM pipelines: `pcm` (PCM's selection, then `l2` on odometry + the kept loop closures) and
//! `pcm+X` (the selection, then back-end X).

use super::{CalibrationParams, Diagnostics, Outcome};
use crate::geometry::Pose;
use crate::graph::{AnyGraph, PoseGraph};
use crate::on_graph;
use crate::params::{MethodDoc, ParamDoc, Params, Value};
use crate::select::pcm::{Pcm, PcmParams, PcmSelection};
use crate::select::{Selected, Selector};
use crate::solve::IterationInfo;
use crate::{Error, Result};

/// PCM's own parameters, as registry documentation.
pub fn param_docs() -> Vec<ParamDoc> {
    PcmParams::docs()
}

const REFERENCE: &str =
    "Mangelson, Dominic, Eustice, Vasudevan: Pairwise consistent measurement set maximization \
                         for robust multi-robot map merging, ICRA 2018";

/// The registry entries PCM adds, given the methods registered before it: `pcm` (selection, then
/// `l2` on odometry + the kept loop closures) and `pcm+gnc` when a `gnc` method is registered.
pub fn method_docs(registered: &[MethodDoc]) -> Vec<MethodDoc> {
    let inner_params = |name: &str| {
        registered
            .iter()
            .find(|m| m.name == name)
            .map(|m| m.params.clone())
    };
    let mut out = Vec::new();
    if let Some(l2) = inner_params("l2") {
        let mut params = param_docs();
        params.extend(l2);
        out.push(MethodDoc {
            name: "pcm",
            summary: "pairwise consistency maximisation: odometry and pairwise χ² consistency tests, maximum \
                      clique of the consistency graph, then least squares on odometry + the kept loop closures",
            reference: REFERENCE,
            verdict: "the loop closure is in the maximum consistent clique (rejected: weight 0)",
            params,
        });
    }
    if let Some(gnc) = inner_params("gnc") {
        let own: Vec<&str> = param_docs().iter().map(|p| p.name).collect();
        let mut params = param_docs();
        for p in gnc {
            if !own.contains(&p.name) {
                params.push(p);
            } else if let Some(name) = renamed("gnc", p.name) {
                params.push(ParamDoc { name, ..p });
            }
        }
        out.push(MethodDoc {
            name: "pcm+gnc",
            summary: "PCM's selection, then gnc on odometry + the kept loop closures",
            reference: REFERENCE,
            verdict: "in the clique and accepted by gnc (rejected by PCM: weight 0)",
            params,
        });
    }
    out
}

/// The name under which an inner method's parameter appears when PCM has one of the same name
/// (gnc's `confidence` becomes `gnc_confidence` in `pcm+gnc`).
pub(super) fn renamed(inner: &str, name: &str) -> Option<&'static str> {
    match (inner, name) {
        ("gnc", "confidence") => Some("gnc_confidence"),
        ("gnc", "time_budget") => Some("gnc_time_budget"),
        _ => None,
    }
}

fn without_rejected<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, keep: &[bool]) -> PoseGraph<P, D> {
    let mut sub = g.clone();
    sub.edges = g.edges_where(keep);
    sub
}

/// Runs a PCM method (`pcm`, `pcm+gnc`) with resolved parameters: PCM's selection, then the
/// back-end `inner` on odometry + the kept loop closures from the graph's current poses. Rejected
/// loop closures get weight and basis 0 and are not accepted; the selection's time is added to
/// the report's `setup` and `total`.
pub(super) fn run(
    graph: &AnyGraph,
    inner: &str,
    params: Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    let pcm = PcmParams::from_params(&params)?;
    let own: Vec<&str> = param_docs().iter().map(|p| p.name).collect();
    // the inner method's parameters, under their own names
    let original = |n: &str| {
        own.iter()
            .copied()
            .find(|o| renamed(inner, o) == Some(n))
            .unwrap_or(n)
            .to_string()
    };
    // (the calibration is the pipeline's, around the selection: the inner method does not repeat it)
    let calibration: Vec<&str> = CalibrationParams::docs().iter().map(|p| p.name).collect();
    let mut rest: Vec<(String, Value)> = params
        .values
        .iter()
        .filter(|(n, _)| !own.contains(n) && !calibration.contains(n))
        .map(|(n, v)| (original(n), v.clone()))
        .collect();
    if super::calibrate::applies(&super::describe(inner)?) {
        rest.push(("calibrate_below".into(), Value::Float(0.0)));
    }
    let (selection, sub): (PcmSelection, AnyGraph) = on_graph!(graph, g => {
        let s = Pcm(pcm.clone()).select(g)?;
        let sub = AnyGraph::from(without_rejected(g, s.keep()));
        (s, sub)
    });
    let keep = &selection.keep;
    let mut out = super::run(&sub, inner, &rest, progress)?;
    let n = keep.len();
    let (mut weights, mut basis, mut accepted) = (vec![0.0; n], vec![0.0; n], vec![false; n]);
    let mut k_sub = 0;
    for k in 0..n {
        if keep[k] {
            weights[k] = out.weights[k_sub];
            basis[k] = out.basis[k_sub];
            accepted[k] = out.accepted[k_sub];
            k_sub += 1;
        }
    }
    out.graph = match (graph, out.graph) {
        (AnyGraph::Planar(g), AnyGraph::Planar(s)) => {
            let mut full = g.clone();
            full.poses = s.poses;
            AnyGraph::Planar(full)
        }
        (AnyGraph::Spatial(g), AnyGraph::Spatial(s)) => {
            let mut full = g.clone();
            full.poses = s.poses;
            AnyGraph::Spatial(full)
        }
        _ => {
            return Err(Error::Graph(
                "PCM: the inner method changed the graph's dimension".into(),
            ))
        }
    };
    out.report.timings.setup += selection.timings.total;
    out.report.timings.total += selection.timings.total;
    let mut values: Vec<(&'static str, Value)> = vec![
        ("confidence", Value::Float(pcm.confidence)),
        ("time_budget", Value::Float(pcm.time_budget)),
    ];
    values.extend(
        out.params
            .values
            .into_iter()
            .map(|(n, v)| (renamed(inner, n).filter(|_| own.contains(&n)).unwrap_or(n), v)),
    );
    out.params = Params {
        method: params.method,
        values,
    };
    out.weights = weights;
    out.basis = basis;
    out.accepted = accepted;
    out.diagnostics = Some(Diagnostics::Pcm(selection));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Vector, SE2};
    use crate::select::pcm::tests::{chain_graph, stiff};

    fn pcm_params(method: &'static str) -> Params {
        let mut values = vec![
            ("confidence", Value::Float(0.99)),
            ("time_budget", Value::Float(1.0)),
        ];
        for p in crate::params::solver_params() {
            let v = match p.default {
                "true" | "false" => Value::Bool(p.default == "true"),
                d if p.unit == "count" => Value::Int(d.parse().unwrap()),
                d => d.parse::<f64>().map_or(Value::Str(d.to_string()), Value::Float),
            };
            values.push((p.name, v));
        }
        Params { method, values }
    }

    /// `pcm` = selection + l2 on the kept set: the outlier gets weight 0, the rest are the l2 solve of
    /// the graph without it.
    #[test]
    fn pcm_method_solves_the_kept_set() {
        let lcs: Vec<(usize, usize)> = (0..10).map(|k| (k, 25 + k)).collect();
        let mut g = chain_graph::<SE2, 3>(40, &lcs, 6, 0.001);
        stiff(&mut g, 39, 1e5);
        let mut off = Vector::<3>::zeros();
        off[0] = 5.0;
        g.edges[42].measurement = g.edges[42].measurement.compose(&SE2::exp(&off));
        let any = AnyGraph::Planar(g.clone());
        let out = run(&any, "l2", pcm_params("pcm"), &mut |_| true).unwrap();
        assert!(!out.accepted[42] && out.weights[42] == 0.0 && out.basis[42] == 0.0);
        assert_eq!(out.accepted.iter().filter(|&&a| !a).count(), 1);
        assert_eq!(out.params.method, "pcm");
        assert_eq!(out.params.values[0], ("confidence", Value::Float(0.99)));
        let mut clean = g.clone();
        clean.edges.remove(42);
        let l2 = crate::pipeline::run(&AnyGraph::Planar(clean), "l2", &[], &mut |_| true).unwrap();
        match (&out.graph, &l2.graph) {
            (AnyGraph::Planar(a), AnyGraph::Planar(b)) => {
                assert_eq!(a.poses, b.poses);
                assert_eq!(a.edges.len(), g.edges.len());
            }
            _ => panic!("dimension"),
        }
        let mut registered: Vec<MethodDoc> = crate::pipeline::registry()
            .into_iter()
            .filter(|m| !m.name.starts_with("pcm") && m.name != "gnc")
            .collect();
        let docs = method_docs(&registered);
        assert_eq!(docs[0].name, "pcm");
        assert_eq!(docs[0].params.len(), 2 + crate::params::solver_params().len());
        assert_eq!(docs.len(), 1, "no pcm+gnc without gnc");
        // with a gnc that has its own `confidence`: pcm+gnc exposes it as gnc_confidence
        let mut gnc_params = vec![ParamDoc {
            name: "confidence",
            unit: "probability",
            default: "0.99",
            help: "gnc's",
            kind: crate::params::Kind::Float,
            range: crate::params::Range::Any,
        }];
        gnc_params.extend(crate::params::solver_params());
        registered.push(MethodDoc {
            name: "gnc",
            summary: "",
            reference: "",
            verdict: "",
            params: gnc_params,
        });
        let docs = method_docs(&registered);
        assert_eq!(docs[1].name, "pcm+gnc");
        let names: Vec<&str> = docs[1].params.iter().map(|p| p.name).collect();
        assert_eq!(&names[..3], &["confidence", "time_budget", "gnc_confidence"]);
        assert_eq!(names.iter().filter(|n| **n == "confidence").count(), 1);
    }
}
