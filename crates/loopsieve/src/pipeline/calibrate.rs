//! Information calibration: a method's run repeated on the graph with every edge's information
//! scaled up when the residuals of its answer show the information far looser than calibrated
//! (issue 12, direction 3). `cps+` calibrates its own way (the lowest factor over the answers it
//! compares, [`super::cps_plus`]); [`run`] does it for a back-end method (`dcs`, `sc`, `gnc`, the
//! M-estimators, and `pcm+X` for those X), whose χ²-scaled parameters (Φ, σ, c², kernel widths)
//! all assume calibrated information.

use super::cps::Calibration;
use super::Outcome;
use crate::geometry::Pose;
use crate::graph::{AnyGraph, PoseGraph};
use crate::params::{MethodDoc, Params, Range};
use crate::{on_graph, Result};
use std::time::Instant;

crate::typed_params! {
    /// The calibration's parameters (`cps+` and the back-end methods that have them).
    pub struct CalibrationParams {
        /// information calibration: when the variance factor (Σ eᵀΩe ÷ redundancy over an answer's accepted edges; 1: calibrated) is below this — the information states variances over 1/calibrate_below times the residuals' — every edge's information is scaled to bring it to calibrate_to and the method runs again (0: never)
        calibrate_below: f64 = "5e-3", unit "variance factor (dimensionless; 1: calibrated)", range Range::NonNegative,
        /// the variance factor the calibration scales the information to; re-runs go on while an answer's factor is below ¾ of it and its accepted set is new
        calibrate_to: f64 = "2e-2", unit "variance factor (dimensionless; 1: calibrated)", range Range::Positive,
        /// most calibrated re-runs
        calibrate_runs: usize = "5", unit "count", range Range::NonNegative,
    }
}

/// Whether the method documented by `doc` calibrates (has the calibration's parameters).
pub(super) fn applies(doc: &MethodDoc) -> bool {
    doc.params.iter().any(|p| p.name == "calibrate_below")
}

/// Least redundancy (in edges) from which the variance factor is estimated.
pub(super) const CALIBRATION_MIN: usize = 10;

/// Below this variance factor the data is noise-free (measurements made from the poses: the
/// residuals at a robust method's answer, a hair off its set's optimum, are 1e-13–1e-10 of the
/// information's σ on the tests' synthetic square): there is no noise level to calibrate against,
/// and the information is left as it is. The lowest of a real graph measured: frh, 4.3e-8. (It
/// was 1e-12: dcs with Φ = 5 on that square then scaled its information by 10⁶.)
pub(super) const CALIBRATION_FLOOR: f64 = 1e-8;

/// The largest scale the calibration applies to the information.
pub(super) const CALIBRATION_MAX_SCALE: f64 = 1e6;

/// The variance factor of the information at an answer: `Σ eᵀΩe` over its accepted edges ÷ its
/// redundancy `d·(accepted edges − poses + 1)` (the a-posteriori variance factor of a least-squares
/// adjustment: ≈ 1 at the optimum of calibrated information whatever the graph's leverage; the
/// bundled garage at its optimum: 4.5 × 10⁻⁵, manhattan 0.024, csail 0.11). False loop closures
/// in the answer bend the map and raise it. `None` with a redundancy below
/// [`CALIBRATION_MIN`] edges' worth.
pub(crate) fn variance_factor<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    poses: &[P],
    accepted: &[bool],
) -> Option<f64> {
    factor_of_chi2::<D>(&super::verify::chi2_at(g, poses), accepted, poses.len())
}

/// [`variance_factor`] from the edges' χ² at the answer (`poses`: how many).
pub(crate) fn factor_of_chi2<const D: usize>(chi2: &[f64], accepted: &[bool], poses: usize) -> Option<f64> {
    let (sum, edges) = (chi2.iter().zip(accepted))
        .filter(|(_, &a)| a)
        .fold((0.0, 0usize), |(s, n), (x, _)| (s + x, n + 1));
    let redundancy = (edges + 1).checked_sub(poses).filter(|&r| r >= CALIBRATION_MIN)?;
    Some(sum / (D * redundancy) as f64)
}

/// The variance factor of an outcome's answer (its poses, its accepted edges).
pub(super) fn factor_of(o: &Outcome) -> Option<f64> {
    on_graph!(&o.graph, g => variance_factor(g, &g.poses, &o.accepted))
}

/// A method's run `once` with the calibration of `params` ([`CalibrationParams`]): a first run on
/// `graph`; when its answer's variance factor (`factor_of`: [`factor_of`] for a back-end, the lowest
/// over the answers compared for `cps+`) is below `calibrate_below`, runs on `graph`
/// with its information scaled by `calibrate_to` ÷ the factor (the scales multiply run after run,
/// each from the graph's poses) until an answer's factor reaches ¾ of `calibrate_to`, its accepted
/// set repeats the previous run's, or `calibrate_runs` runs are done. The last run's answer is the
/// result, on `graph` (its own information; the cost ÷ the scale). Only tightening, as in `cps+`
/// (docs/methods.md). `outcome.calibration` reports the factors and the scale.
pub(super) fn run(
    graph: &AnyGraph,
    params: &Params,
    once: &mut dyn FnMut(&AnyGraph) -> Result<Outcome>,
    factor_of: fn(&Outcome) -> Option<f64>,
) -> Result<Outcome> {
    let own = CalibrationParams::from_params(params)?;
    let t = Instant::now();
    let mut out = once(graph)?;
    if own.calibrate_below == 0.0 {
        return Ok(out);
    }
    let Some(mut factor) = factor_of(&out) else {
        return Ok(out);
    };
    let mut factors = vec![factor];
    let mut scale = 1.0;
    let initial_cost = out.report.initial_cost;
    let mut earlier = (0, 0, 0);
    let mut runs = 0;
    while factor < own.calibrate_below || (scale != 1.0 && factor < 0.75 * own.calibrate_to) {
        if runs == own.calibrate_runs || factor < CALIBRATION_FLOOR || scale >= CALIBRATION_MAX_SCALE {
            break;
        }
        runs += 1;
        scale = (scale * own.calibrate_to / factor).min(CALIBRATION_MAX_SCALE);
        let mut scaled = graph.clone();
        scaled.scale_information(scale);
        let next = once(&scaled)?;
        earlier.0 += out.report.iterations;
        earlier.1 += out.report.factorizations;
        earlier.2 += out.report.rejected_steps;
        let repeats = next.accepted == out.accepted;
        out = next;
        match factor_of(&out) {
            Some(f) => factor = f,
            None => break,
        }
        factors.push(factor);
        if repeats {
            break;
        }
    }
    if runs > 0 {
        // the result on the graph as given: its costs in its own units
        let mut g = graph.clone();
        match (&mut g, &out.graph) {
            (AnyGraph::Planar(a), AnyGraph::Planar(b)) => a.poses = b.poses.clone(),
            (AnyGraph::Spatial(a), AnyGraph::Spatial(b)) => a.poses = b.poses.clone(),
            _ => unreachable!("a run keeps the graph's dimension"),
        }
        out.graph = g;
        let r = &mut out.report;
        r.initial_cost = initial_cost;
        r.final_cost /= scale;
        r.iterations += earlier.0;
        r.factorizations += earlier.1;
        r.rejected_steps += earlier.2;
        r.timings.total = t.elapsed().as_secs_f64();
        r.termination = format!("calibrated (information × {scale:.3e}), {}", r.termination);
    }
    out.calibration = Some(Calibration {
        variance_factors: factors,
        scale,
    });
    Ok(out)
}
