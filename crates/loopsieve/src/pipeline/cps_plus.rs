//! `cps+`: CPS ([`super::cps`]) whose answer is verified against its own solution and compared with
//! an independent one (issue 12).
//!
//! 1. `cps` as it is (stage A, stage B, least squares on the accepted graph), every `cps` parameter
//!    with its meaning and default, but for where stage B starts the switches of the loop closures
//!    stage A did not class pro-odometry (`start_off_fill`): off, out of the factor's structure,
//!    instead of at the prior mean, where false loop closures (random ones are singletons, grouped
//!    ones against-odometry clusters) would fill the first factorisations; sc's opinion (below)
//!    starts the singletons off on the same condition.
//! 2. *Second opinions* (`second_opinion`): `dcs` with Φ = `second_phi` and `sc` with σ =
//!    `second_sigma`, from the graph's poses; on graphs with at most `pcm_opinion` loop closures
//!    also PCM's largest pairwise-consistent set, solved by least squares (its tests are quadratic
//!    in the loop closures).
//! 3. *Verification* (`verify`, [`super::verify`]): each answer moved to its fixed point of truncated
//!    least squares with gate `χ²_d(verify_confidence)`: loop closures violated at the solution are
//!    demoted, rejected ones that fit are re-admitted (CPS's tests reject whole clusters, a true
//!    minority included, and test against the odometry alone), and rejected ones violated by less
//!    than `admit` times the gate, and predicted by the map within σ̂₀²·χ²_d(`admit_confidence`),
//!    are tried back together.
//! 4. The answer with the lowest truncated cost wins (ties: the first, cps's). CPS's pro-odometry penalty scaling can lock an
//!    accepted false group in (the map bends to fit it, and every loop closure that contradicts it is
//!    switched off); the comparison sees the whole objective, where the bend costs what it costs.
//!
//! 5. *Descent* (`descent`, [`super::verify::descend`]): the chosen answer's accepted loop
//!    closures whose removal would lower `F` (predicted from their removal gain) are left out one
//!    at a time while `F` drops: a false loop closure the map bent to fit passes every gate at its
//!    own solution.
//!
//! 6. *Information calibration* (`calibrate_below`, [`run`]): when the variance
//!    factor at the answers is far below 1 (information far looser than the residuals), the
//!    information is scaled up and steps 1–5 run again.
//!
//! With `verify = false`, `second_opinion = none`, `calibrate_below = 0` and `start_off_fill
//! = 0`, `cps+` is `cps` (same poses, verdicts and diagnostics).

use super::calibrate::{variance_factor, CalibrationParams};
use super::cps::{cps_typed, Calibration, CpsParams, Typed};
use super::verify::{
    descend, differing, pick, polish, unverified, verify, Answer, Comparison, DescentSettings, Verified,
    VerifySettings,
};
use super::{Diagnostics, Memo, Outcome};
use crate::backend::switchable::Switchable;
use crate::backend::{Backend, Basis, Named, Solved};
use crate::geometry::Pose;
use crate::graph::{AnyGraph, PoseGraph};
use crate::params::{with_solver, MethodDoc, Params, Range, SolverParams, Value};
use crate::solve::linear::{threads, with_threads};
use crate::solve::{Callback, IterationInfo, Options};
use crate::stats::chi2_quantile;
use crate::{on_graph, Result};
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::mpsc::{channel, Sender};
use std::time::Instant;

/// Which second opinions `cps+` asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Opinions {
    None,
    Dcs,
    Sc,
    /// dcs, and sc when cps's and dcs's verified answers differ in more than `agree_within` loop
    /// closures.
    DcsSc,
    /// dcs and sc always.
    All,
}

crate::choice_param!(Opinions { None => "none", Dcs => "dcs", Sc => "sc", DcsSc => "dcs+sc", All => "all" });

impl Opinions {
    /// The methods asked, with their one parameter; `pcm`: PCM's set too (after the others, with
    /// any choice but `none`; with `dcs+sc` only when sc is asked too).
    fn methods(self, phi: f64, sigma: f64, pcm: bool) -> Vec<(&'static str, &'static str, f64)> {
        let dcs = ("dcs", "phi", phi);
        let sc = ("sc", "sigma", sigma);
        let mut v = match self {
            Opinions::None => return vec![],
            Opinions::Dcs => vec![dcs],
            Opinions::Sc => vec![sc],
            Opinions::DcsSc | Opinions::All => vec![dcs, sc],
        };
        if pcm {
            v.push(("pcm", "time_budget", PCM_OPINION_BUDGET));
        }
        v
    }
}

/// The maximum-clique budget of PCM's opinion (seconds of PCM's deterministic work units,
/// `time_budget`): the largest clique found within it is kept. On the five Bicocca graphs the
/// first 0.01 s (5·10⁶ units) found the very set PCM's default 1 s does, which spends the rest
/// proving it maximum (bicocca: 0.02 s against 0.89 s).
const PCM_OPINION_BUDGET: f64 = 0.01;

crate::typed_params! {
    /// `cps+`'s own parameters (after `cps`'s; the solver's follow them).
    pub struct CpsPlusParams {
        /// move each answer to its fixed point of truncated least squares: loop closures with eᵀΩe ≥ the gate at the solution are demoted, those below it accepted, re-solved until the set repeats
        verify: bool = "true", unit "bool", range Range::Any,
        /// the verification's gate: χ²_d(verify_confidence), d = 3 (2D) or 6 (3D): 7.815 / 12.592 (cps's test gate)
        verify_confidence: f64 = "0.95", unit "probability in (0, 1)", range Range::open(0.0, 1.0),
        /// rejected loop closures with eᵀΩe < admit × gate at a fixed point are tried back together, kept when the truncated cost drops (0: no admission)
        admit: f64 = "10", unit "factor of the gate", range Range::NonNegative,
        /// a candidate of the admission is tried only when its predicted χ² (eᵀ(Ω⁻¹ + J H⁻¹ Jᵀ)⁻¹e: the least-squares cost's rise when it is added, its χ² against the map's prediction with that prediction's covariance) is at most σ̂₀²·χ²_d(admit_confidence), σ̂₀² the fixed point's variance factor: with information far looser than the residuals a random false loop closure fits under the gate by bending the map, at hundreds of σ̂₀², true ones rescued at up to 40 (1: no bound)
        admit_confidence: f64 = "0.999999999999", unit "probability in (0, 1]", range Range::Interval { low: 0.0, low_open: true, high: 1.0, high_open: false },
        /// most least-squares solves of one answer's verification
        verify_rounds: usize = "20", unit "count", range Range::Interval { low: 1.0, low_open: false, high: f64::INFINITY, high_open: true },
        /// most iterations of a verification solve before its set is gated again; a set that repeats after such a solve is solved to the solver's tolerance and gated once more (0: every solve to the tolerance); 2 against 10: the same verdicts and chosen answer on the robustness preset's 131 graphs, Bicocca 0.94 → 0.71 s (docs/methods.md)
        verify_iterations: usize = "2", unit "count", range Range::NonNegative,
        /// also solve with these methods from the graph's poses (dcs with Φ = second_phi, sc with σ = second_sigma; dcs+sc: sc only when cps's and dcs's verified answers differ in more than agree_within loop closures; all: both always); the answer with the lowest truncated cost wins
        second_opinion: Opinions = "dcs+sc", unit "none | dcs | sc | dcs+sc | all", range Range::Any,
        /// Φ of the second opinion's dcs
        second_phi: f64 = "1.0", unit "χ² (dimensionless)", range Range::Positive,
        /// σ of the second opinion's sc (linear switches)
        second_sigma: f64 = "1.0", unit "switch units (standard deviation)", range Range::Positive,
        /// descent on the truncated cost F after the comparison (with verify): the chosen answer's accepted loop closures whose removal gain δ = eᵀ(Ω⁻¹ − J H⁻¹ Jᵀ)⁻¹e (the least-squares cost's drop without it) exceeds the gate by descent_margin are tried, at most this many per round, largest δ first: each left out and its fixed point solved; the lowest F is taken when it is lower by descent_margin, and the descent goes on from there (0: off, the default: on the bundled smallgrid3d it leaves out a true loop closure F prefers out, docs/methods.md; 4 is a good choice)
        descent: usize = "0", unit "count (loop closures per round)", range Range::NonNegative,
        /// how much lower F must be for the descent to take a step (and δ above the gate for a loop closure to be tried)
        descent_margin: f64 = "2", unit "χ² (dimensionless)", range Range::NonNegative,
        /// a loop closure is tried only when its δ is also at least σ̂₀²·χ²_d(descent_confidence), σ̂₀² the variance factor (the lowest over the compared answers; 1 when not estimable): a true loop closure's δ is distributed as σ̂₀²·χ²_d, so on calibrated information the descent only tries a 1-in-1000 residual
        descent_confidence: f64 = "0.999", unit "probability in (0, 1)", range Range::open(0.0, 1.0),
        /// with any second_opinion but none (with dcs+sc: when sc is asked), also ask PCM (its largest pairwise-consistent set of loop closures at confidence 0.99, solved by least squares) on graphs with at most this many loop closures: its pairwise tests are quadratic in them (0: never)
        pcm_opinion: usize = "1000", unit "count (loop closures)", range Range::NonNegative,
        /// with dcs+sc: cps's and dcs's verified answers agree, and need neither sc's opinion nor PCM's, when they differ in at most this many loop closures' verdicts (the lower truncated cost decides between the two); on csail they differ in 2 in each of the robustness grid's 30 configurations, and no third opinion won on that grid where they differed in fewer than 7 (docs/methods.md)
        agree_within: usize = "2", unit "count (loop closures)", range Range::NonNegative,
        /// cps's stage B starts the switches of the loop closures stage A did not class pro-odometry (against-odometry clusters, consistent only among themselves, and untested singletons: every random false one) off, and so out of its factor's structure, instead of at the prior mean, when having them in the structure would multiply its factorisation's estimated operations (AMD's counts on the pose graph) by at least this; the first step turns on those the map fits. sc's opinion starts the loop closures alone in their cluster off on the same condition. On a 100,000-pose grid with 30 % random outliers (×24,500) stage B 219 → 22 s and 5.1 → 0.5 GB; city10000 with 50 % mixed outliers (×417) 13.7 → 1.0 s; garage with 20 % random outliers (×43) is left at the mean, where its stage B is twice as fast (docs/methods.md) (0: never, cps's start)
        start_off_fill: f64 = "100", unit "ratio of operations (0: never)", range Range::NonNegative,
    }
}

/// The lowest variance factor over the answers of a `cps+` outcome (its diagnostics), or its
/// result's.
fn lowest_factor(o: &Outcome) -> Option<f64> {
    match &o.diagnostics {
        Some(Diagnostics::Cps(t)) if t.calibration.is_some() => t
            .calibration
            .as_ref()
            .and_then(|c| c.variance_factors.first().copied()),
        _ => super::calibrate::factor_of(o),
    }
}

/// Relative margin of truncated cost within which an answer whose verification stopped short of
/// its set's optimum (`verify_iterations`) is made exact before the comparison is decided: its
/// exact cost is lower than the one it reports.
const POLISH_MARGIN: f64 = 0.05;

/// The registry entry of `cps+`.
pub(super) fn method_doc() -> MethodDoc {
    let mut params = CpsParams::docs();
    params.extend(CpsPlusParams::docs());
    params.extend(CalibrationParams::docs());
    MethodDoc {
        name: "cps+",
        summary: "cps, then each answer (cps's, and dcs's and sc's as second opinions) verified at its own \
                  solution — truncated least squares: violated loop closures demoted, fitting ones \
                  re-admitted, nearly fitting ones tried back — and the answer with the lowest truncated \
                  cost kept",
        reference: "Wu & Beltrame, RA-L 2020 (cps); loopsieve issue 12 (verification, second opinion)",
        verdict: "accepted at the chosen answer's fixed point (eᵀΩe < χ²_d(verify_confidence)); \
                  unverified: the chosen method's own verdict",
        params: with_solver(params),
    }
}

/// The stage names of a second opinion's solve and of its verification.
fn stage_name(method: &str, verification: bool) -> &'static str {
    match (method, verification) {
        ("dcs", false) => "second opinion (dcs)",
        ("dcs", true) => "verification (dcs)",
        ("sc", false) => "second opinion (sc)",
        ("sc", true) => "verification (sc)",
        ("pcm", false) => "second opinion (pcm)",
        ("pcm", true) => "verification (pcm)",
        (_, false) => "second opinion",
        (_, true) => "verification",
    }
}

/// A second opinion's solve from the graph's poses and its seconds; `go` is its progress callback
/// (false stops it).
fn second_opinion<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    (method, param, value): (&'static str, &'static str, f64),
    solver: &SolverParams,
    opts: &Options,
    sc_off: Option<&[bool]>,
    go: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<(Solved<P, D>, f64)> {
    let t = Instant::now();
    if method == "pcm" {
        return Ok((pcm_opinion(g, value, opts, go)?, t.elapsed().as_secs_f64()));
    }
    let mut given: Vec<(String, Value)> = vec![(param.into(), Value::Float(value))];
    given.extend(solver.values().into_iter().map(|(n, v)| (n.to_string(), v)));
    let mp = super::params(method, &given)?;
    let other = match (method, sc_off) {
        ("sc", Some(off)) => Switchable::of(&mp)?
            .starting_off(off.to_vec())
            .solve(g, opts, go)?,
        _ => Named::of(&mp)?.solve(g, opts, go)?,
    };
    Ok((other, t.elapsed().as_secs_f64()))
}

/// PCM's opinion: its largest pairwise-consistent set (default confidence, clique budget
/// `budget` s) and the least-squares optimum of the odometry with it, from the graph's poses; the
/// loop closures out of the set carry weight 0 (outside the solve's structure).
fn pcm_opinion<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    budget: f64,
    opts: &Options,
    go: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Solved<P, D>> {
    let params = crate::select::pcm::PcmParams {
        time_budget: budget,
        ..Default::default()
    };
    let keep = crate::select::pcm::select(g, &params)?.keep;
    let (poses, report) = super::least_squares_on(g, &keep, g.poses.clone(), opts, &mut Callback(go))?;
    let weights: Vec<f64> = keep.iter().map(|&k| if k { 1.0 } else { 0.0 }).collect();
    let mut graph = g.clone();
    graph.poses = poses;
    Ok(Solved {
        graph,
        report,
        basis: weights.clone(),
        weights,
        accepted: keep,
    })
}

/// The typed run: `cps`, the second opinions, verification, the comparison. With [`threads`]
/// `T` ≥ 2 the second opinions run on `min(T − 1, opinions)` helper threads while `cps` runs (one
/// helper solves them one after the other; with more, one each), every solve's factorisations on
/// `T ÷ (helpers + 1)` threads so that they share the cores. Each solve is the sequential one, so
/// the answer is the same bit for bit; an opinion that turns out not to be needed (`dcs+sc` when
/// cps's and dcs's verified answers agree within `agree_within`) is stopped and dropped. An sc
/// whose first factorisation is estimated at [`SPECULATE_BELOW_FLOPS`] or more (and the opinions
/// after it) is not handed to a helper: it is solved on every thread once it is asked for.
fn cps_plus_typed<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    p: &Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    memo: &mut Memo,
) -> Result<(Typed<P, D>, bool)> {
    let own = CpsPlusParams::from_params(p)?;
    let solver = SolverParams::from_params(p)?;
    let pcm = own.pcm_opinion > 0 && g.loop_closures().len() <= own.pcm_opinion;
    let opinions = own.second_opinion.methods(own.second_phi, own.second_sigma, pcm);
    if !own.verify && opinions.is_empty() {
        return Ok((cps_typed(g, p, progress, memo, own.start_off_fill)?, false));
    }
    let mut opts = solver.options();
    memo.adjust(&mut opts, false);
    let (sc_off, sc_flops) = sc_start(g, p, &own, &opinions)?;
    let sc_off = sc_off.as_deref();
    let total = threads();
    // the opinions handed to helpers before they are known to be needed: those before an sc whose
    // first factorisation is estimated at SPECULATE_BELOW_FLOPS or more (a factorisation cannot
    // be stopped halfway, and an unneeded one would be waited for); the rest are solved here, on
    // every thread, when asked for
    let speculative = (opinions.iter())
        .position(|o| o.0 == "sc" && sc_flops >= SPECULATE_BELOW_FLOPS)
        .unwrap_or(opinions.len());
    let helpers = if total >= 2 {
        (total - 1).min(speculative)
    } else {
        0
    };
    let each = (total / (helpers + 1)).max(1);
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let mut running = Vec::new();
        let mut workers = Vec::new();
        let mut senders: Vec<Vec<(usize, Sender<Opinion<P, D>>)>> =
            (0..helpers).map(|_| Vec::new()).collect();
        // opinion i goes to helper i mod helpers (none without helpers: each is solved when needed)
        for i in (0..speculative).filter(|_| helpers > 0) {
            let (tx, rx) = channel();
            senders[i % helpers].push((i, tx));
            running.push(Some((rx, i % helpers)));
        }
        for mine in senders {
            let (solver, opts, stop, opinions) = (&solver, &opts, &stop, &opinions);
            workers.push(s.spawn(move || {
                with_threads(each, || {
                    for (i, tx) in mine {
                        if stop.load(Relaxed) {
                            return;
                        }
                        let solved = second_opinion(g, opinions[i], solver, opts, sc_off, &mut |_| {
                            !stop.load(Relaxed)
                        });
                        // (the receiver is gone when the run ended before it: nothing to do)
                        let _ = tx.send(solved);
                    }
                })
            }));
        }
        let mut wait = |i: usize| -> Option<Opinion<P, D>> {
            let (rx, worker) = running.get_mut(i)?.take()?;
            Some(rx.recv().unwrap_or_else(|_| {
                // the helper ended without sending: it panicked; its panic goes on here
                match workers.remove(worker).join() {
                    Err(panic) => std::panic::resume_unwind(panic),
                    Ok(()) => unreachable!("a helper sends every opinion it was given before it ends"),
                }
            }))
        };
        let outcome = with_threads(each, || {
            cps_plus_answers(
                g,
                p,
                progress,
                memo,
                (&own, &solver, &opts, sc_off, total),
                &opinions,
                &mut wait,
            )
        });
        // the opinions not waited for are not needed: stopped at their next iteration
        stop.store(true, Relaxed);
        outcome
    })
}

/// Where sc's opinion starts switches off (`start_off_fill`, as cps's stage B): the loop
/// closures alone in their cluster (stage A's clustering, cps's `window`), when they multiply the
/// estimated factorisation cost by `start_off_fill` or more (`None`: every switch at the mean);
/// and the estimated operations of sc's first factorisation from that start (0 when sc is not
/// among the opinions).
fn sc_start<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    p: &Params,
    own: &CpsPlusParams,
    opinions: &[(&'static str, &'static str, f64)],
) -> Result<(Option<Vec<bool>>, f64)> {
    if !opinions.iter().any(|o| o.0 == "sc") {
        return Ok((None, 0.0));
    }
    let alone = super::cps::singletons(g, CpsParams::from_params(p)?.window);
    let fill = super::cps::fill_flops(g, &vec![false; g.edges.len()], &alone)?;
    let off = own.start_off_fill > 0.0 && fill.ratio() >= own.start_off_fill;
    // (counted on the pose graph: a pose is a block of D columns)
    let blocks = (D as f64).powi(3);
    Ok(match off {
        true => (Some(alone), fill.without * blocks),
        false => (None, fill.with * blocks),
    })
}

/// Estimated operations of sc's first factorisation ([`sc_start`]) from which its opinion is not
/// solved beside cps before it is known to be needed (cps's and dcs's verified answers differ
/// in more than `agree_within` verdicts). A factorisation cannot be stopped halfway: on city10000
/// with 50 % mixed outliers (1.3e11 estimated) the run waited 11 s for an unneeded one. Below it,
/// one factorisation takes about half a second at most (garage with 20 % random outliers: 9.1e9
/// operations, 0.56 s on one thread). Of the bundled graphs with injected outliers only city10000
/// reaches it (30–50 % mixed, 50 % random).
const SPECULATE_BELOW_FLOPS: f64 = 1e10;

/// A second opinion's solve and its seconds.
type Opinion<P, const D: usize> = Result<(Solved<P, D>, f64)>;

/// [`cps_plus_typed`] after the helpers are started: `wait(i)` is opinion `i` from its helper
/// (`None`: no helper has it; it is solved here when needed).
fn cps_plus_answers<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    p: &Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    memo: &mut Memo,
    (own, solver, opts, sc_off, total): (&CpsPlusParams, &SolverParams, &Options, Option<&[bool]>, usize),
    opinions: &[(&'static str, &'static str, f64)],
    wait: &mut dyn FnMut(usize) -> Option<Opinion<P, D>>,
) -> Result<(Typed<P, D>, bool)> {
    let mut cps = cps_typed(g, p, progress, memo, own.start_off_fill)?;
    let after_cps = Instant::now();
    let gate = chi2_quantile(own.verify_confidence, D as f64).unwrap_or(f64::NAN);
    let settings = VerifySettings {
        threshold: gate,
        admit: own.admit,
        // admit_confidence = 1: no quantile, no bound
        admit_bound: chi2_quantile(own.admit_confidence, D as f64).unwrap_or(f64::INFINITY),
        max_rounds: own.verify_rounds,
        inner_iterations: own.verify_iterations,
    };
    // cps's poses are the least-squares optimum of its accepted set unless its final solve is off
    let solved = CpsParams::from_params(p)?.final_optimization;
    let check = |poses: Vec<P>, accepted: Vec<bool>, solved: bool, known: Option<&Verified<P>>| {
        if own.verify {
            verify(g, poses, &accepted, &settings, opts, solved, known)
        } else {
            Ok(unverified(g, poses, accepted, gate))
        }
    };
    let mut stages: Vec<(&'static str, f64)> = Vec::new();
    let t = Instant::now();
    let mut answers = vec![check(
        cps.graph.poses.clone(),
        cps.accepted.clone(),
        solved,
        None,
    )?];
    let mut given = vec![cps.accepted.clone()];
    let mut names = vec!["cps"];
    let mut weights = vec![cps.weights.clone()];
    stages.push(("verification (cps)", t.elapsed().as_secs_f64()));
    let first = answers[0].accepted.clone();
    for (i, &opinion) in opinions.iter().enumerate() {
        let method = opinion.0;
        // dcs+sc: two independent answers (cps's and dcs's, the first two) that agree (within
        // agree_within verdicts) need no third (nor PCM's)
        let agree = answers.len() >= 2
            && differing(g, &answers[0].accepted, &answers[1].accepted) <= own.agree_within;
        if method != "dcs" && own.second_opinion == Opinions::DcsSc && agree {
            continue;
        }
        let (other, seconds) = match wait(i) {
            Some(solved) => solved?,
            // (no helper is running any more: the opinions before it were waited for)
            None => with_threads(total, || {
                second_opinion(g, opinion, solver, opts, sc_off, &mut |_| true)
            })?,
        };
        stages.push((stage_name(method, false), seconds));
        let t = Instant::now();
        // the same first gate as cps's fixed point: the same fixed point
        given.push(other.accepted.clone());
        let mut v = check(other.graph.poses, other.accepted, false, Some(&answers[0]))?;
        if !own.verify {
            v.report = Some(other.report);
        }
        answers.push(v);
        names.push(method);
        weights.push(other.weights);
        stages.push((stage_name(method, true), t.elapsed().as_secs_f64()));
    }
    // the answer with the lowest truncated cost, made exact (its solves may have stopped at
    // `verify_iterations`, its cost an upper bound), and any other not yet exact within
    // POLISH_MARGIN of it: their exact costs decide
    let t = Instant::now();
    let mut polished = 0;
    let chosen = loop {
        let c = pick(&answers);
        let bar = answers[c].cost * (1.0 + POLISH_MARGIN);
        let near: Vec<usize> = if answers[c].exact {
            (0..answers.len())
                .filter(|&i| !answers[i].exact && answers[i].cost <= bar)
                .collect()
        } else {
            vec![c]
        };
        if near.is_empty() {
            break c;
        }
        for i in near {
            answers[i] = polish(g, answers[i].clone(), &given[i], &settings, opts)?;
            polished += 1;
        }
    };
    if polished > 0 {
        stages.push(("verification (polish)", t.elapsed().as_secs_f64()));
    }
    // the least contaminated estimate of the information's variance factor (see [`run`])
    let factor = (answers.iter())
        .filter_map(|a| variance_factor(g, &a.poses, &a.accepted))
        .min_by(f64::total_cmp);
    let mut descent = None;
    if own.verify && own.descent > 0 {
        let t = Instant::now();
        let least =
            factor.unwrap_or(1.0) * chi2_quantile(own.descent_confidence, D as f64).unwrap_or(f64::NAN);
        let (v, d) = descend(
            g,
            &answers[chosen],
            &given[chosen],
            &settings,
            opts,
            &DescentSettings {
                tries: own.descent,
                margin: own.descent_margin,
                least_gain: least,
            },
        )?;
        if !d.removed.is_empty() {
            answers[chosen] = v;
        }
        descent = Some(d);
        stages.push(("descent", t.elapsed().as_secs_f64()));
    }
    let report: Vec<Answer> = (answers.iter().zip(&names))
        .map(|(a, name)| a.answer(name, g, &first))
        .collect();
    let mut win = answers.swap_remove(chosen);
    let weights = if own.verify {
        win.accepted.iter().map(|&a| if a { 1.0 } else { 0.0 }).collect()
    } else {
        weights.swap_remove(chosen)
    };
    cps.graph.poses = std::mem::take(&mut win.poses);
    cps.accepted = win.accepted;
    cps.basis = weights.clone();
    cps.weights = weights;
    // the report: cps's run, then the chosen answer's last solve (its cost and termination)
    if let Some(r) = win.report {
        cps.report.iterations += r.iterations;
        cps.report.rejected_steps += r.rejected_steps;
        cps.report.final_cost = r.final_cost;
        cps.report.converged = r.converged;
        cps.report.termination = format!("cps+, {} chosen: {}", names[chosen], r.termination);
    } else {
        cps.report.termination = format!("cps+, {} chosen: {}", names[chosen], cps.report.termination);
    }
    // the wall time after cps (the stages' own seconds overlap cps's when their threads ran
    // beside it)
    cps.report.timings.total += after_cps.elapsed().as_secs_f64();
    cps.diagnostics.stage_seconds.extend(stages);
    cps.diagnostics.verification = Some(Comparison {
        threshold: gate,
        answers: report,
        chosen,
        descent,
    });
    cps.diagnostics.calibration = factor.map(|f| Calibration {
        variance_factors: vec![f],
        scale: 1.0,
    });
    Ok((cps, true))
}

/// Runs `cps+` with resolved parameters, with the information calibration (step 6,
/// [`super::calibrate::run`] with the lowest variance factor over the answers compared: an answer
/// that keeps false loop closures bends the map and raises its factor; the calibrated re-runs
/// start afresh, without `memo`). An online update skips it (the session's result calibrates, as
/// a batch run does).
pub(super) fn run(
    graph: &AnyGraph,
    params: Params,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
    memo: &mut Memo,
) -> Result<Outcome> {
    let online = memo.online_update;
    let mut seconds = Vec::new();
    let mut memo = Some(memo);
    let mut once = |graph: &AnyGraph| -> Result<Outcome> {
        let t = Instant::now();
        let mut fresh = Memo::default();
        let m = memo.take().unwrap_or(&mut fresh);
        let (graph, (run, extended)) = on_graph!(graph, g => {
            let (run, extended) = cps_plus_typed(g, &params, progress, m)?;
            let (graph, parts) = run.split();
            (graph, (parts, extended))
        });
        seconds.push(t.elapsed().as_secs_f64());
        let basis = if extended { Basis::Weight } else { Basis::Switch };
        Ok(run.outcome(graph, params.clone(), basis, Diagnostics::Cps))
    };
    if online {
        return once(graph);
    }
    let mut out = super::calibrate::run(graph, &params, &mut once, lowest_factor)?;
    // cps+ reports its calibration in its diagnostics, the first run's time as a stage
    if let Some(Diagnostics::Cps(t)) = &mut out.diagnostics {
        if let Some(c) = out.calibration.take() {
            if c.scale != 1.0 {
                t.stage_seconds.insert(0, ("uncalibrated run", seconds[0]));
            }
            t.calibration = Some(c);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use crate::backend::testutil::{chi2_at, square};
    use crate::backend::Basis;
    use crate::geometry::{SE2, SE3};
    use crate::graph::AnyGraph;
    use crate::params::Value;
    use crate::pipeline::{run, Diagnostics};

    fn off() -> Vec<(String, Value)> {
        vec![
            ("verify".into(), Value::Bool(false)),
            ("second_opinion".into(), Value::Str("none".into())),
            ("calibrate_below".into(), Value::Float(0.0)),
            ("start_off_fill".into(), Value::Float(0.0)),
        ]
    }

    fn calibration(o: &crate::pipeline::Outcome) -> Option<super::Calibration> {
        let Some(Diagnostics::Cps(t)) = &o.diagnostics else {
            panic!("cps+ reports cps's diagnostics")
        };
        t.calibration.clone()
    }

    /// The variance factor follows the information's scale exactly and is ≈ the ratio of the
    /// noise's variance to the information's (the square's noise: σ = 0.01 per coordinate).
    #[test]
    fn variance_factor_measures_the_information_scale() {
        let (g, _) = square::<SE2, 3>(0.0, 5);
        let AnyGraph::Planar(optimum) = run(&AnyGraph::Planar(g.clone()), "l2", &[], &mut |_| true)
            .unwrap()
            .graph
        else {
            unreachable!()
        };
        let truth = optimum.poses;
        let accepted = vec![true; g.edges.len()];
        let f = super::variance_factor(&g, &truth, &accepted).unwrap();
        let mut g10 = g.clone();
        g10.scale_information(10.0);
        let f10 = super::variance_factor(&g10, &truth, &accepted).unwrap();
        assert!((f10 / f - 10.0).abs() < 1e-12, "{f} {f10}");
        // information 100 (σ = 0.1) over noise of about σ = 0.01: a factor of about 0.01
        assert!(f > 1e-3 && f < 0.1, "{f}");
        // too few accepted loop closures: no estimate
        let few: Vec<bool> = (0..g.edges.len()).map(|k| k < 85).collect();
        assert_eq!(super::variance_factor(&g, &truth, &few), None);
    }

    /// Three laps around a 10 m square (noise uniform in ±0.01), every pose of laps 2 and 3 closed
    /// to the laps before, information 1 (10⁴ times the noise's) and one loop closure `wrong`
    /// metres off (the last edge).
    fn loose<P: crate::geometry::Pose<D>, const D: usize>(wrong: f64) -> crate::graph::PoseGraph<P, D> {
        use crate::geometry::{testutil::Rng, Matrix, Vector};
        use crate::graph::{Edge, PoseGraph};
        let mut rng = Rng(7);
        let n = 120;
        let mut truth = vec![P::identity()];
        for k in 1..n {
            let mut step = Vector::<D>::zeros();
            step[0] = 1.0;
            if k % 10 == 0 {
                step[D - 1] = std::f64::consts::FRAC_PI_2;
            }
            truth.push(truth[k - 1].compose(&P::exp(&step)));
        }
        let mut g = PoseGraph::<P, D>::new();
        g.ids = (0..n as i64).collect();
        let info = Matrix::<D>::identity();
        let mut edge = |g: &mut PoseGraph<P, D>, a: usize, b: usize, off: &Vector<D>| {
            let z = truth[a].between(&truth[b]).compose(&rng.pose_noise::<P, D>(0.01));
            g.edges.push(Edge::new(a, b, z.compose(&P::exp(off)), info));
        };
        let zero = Vector::<D>::zeros();
        for k in 1..n {
            edge(&mut g, k - 1, k, &zero);
        }
        for k in 40..n {
            for back in (40..=k).step_by(40) {
                edge(&mut g, k, k - back, &zero);
            }
        }
        let mut off = Vector::<D>::zeros();
        off[0] = wrong;
        off[1] = -0.3 * wrong;
        edge(&mut g, 67, 14, &off);
        g.poses = truth;
        crate::init::spanning_tree(&mut g).unwrap();
        g
    }

    /// Information 10⁴ times looser than the noise: a loop closure 1 m off fits within the gate
    /// and is accepted; the calibration scales the information (until the variance factor reaches
    /// calibrate_to) and rejects it, every true one kept, the result on the graph as given.
    #[test]
    fn calibration_rejects_what_loose_information_hides() {
        for any in [
            AnyGraph::Planar(loose::<SE2, 3>(1.0)),
            AnyGraph::Spatial(loose::<SE3, 6>(1.0)),
        ] {
            let bad = match &any {
                AnyGraph::Planar(g) => g.edges.len() - 1,
                AnyGraph::Spatial(g) => g.edges.len() - 1,
            };
            let no = [("calibrate_below".to_string(), Value::Float(0.0))];
            let loose = run(&any, "cps+", &no, &mut |_| true).unwrap();
            assert!(
                loose.accepted[bad],
                "the false loop closure fits the loose information"
            );
            // reported, not applied
            assert_eq!(calibration(&loose).map(|c| c.scale), Some(1.0));
            let cal = run(&any, "cps+", &[], &mut |_| true).unwrap();
            let c = calibration(&cal).unwrap();
            assert!(
                !cal.accepted[bad] && cal.accepted[..bad].iter().all(|a| *a),
                "{c:?} {:?}",
                cal.accepted
            );
            let c = calibration(&cal).unwrap();
            assert!(c.variance_factors[0] < 1e-3 && c.scale > 10.0, "{c:?}");
            assert!(c.variance_factors[1..].iter().all(|f| *f > c.variance_factors[0]));
            // the result is on the graph as given, its cost in the graph's own units
            let cost = match (&cal.graph, &any) {
                (AnyGraph::Planar(r), AnyGraph::Planar(g)) => {
                    assert_eq!(r.edges, g.edges);
                    (0..bad).map(|k| chi2_at(r, &r.poses, k)).sum::<f64>()
                }
                (AnyGraph::Spatial(r), AnyGraph::Spatial(g)) => {
                    assert_eq!(r.edges, g.edges);
                    (0..bad).map(|k| chi2_at(r, &r.poses, k)).sum::<f64>()
                }
                _ => unreachable!(),
            };
            let reported = cal.report.final_cost;
            assert!((reported - cost).abs() <= 1e-9 * cost, "{reported} {cost}");
        }
    }

    /// The back-end methods' calibration ([`crate::pipeline::calibrate`]) on the same graphs: off,
    /// the false loop closure fits the loose information and `dcs`, `sc`, `gnc`, `pcm` and `pcm+gnc`
    /// accept it; on, each calibrates (scale > 10), `dcs` and `sc` reject it, every true one kept, the result on the graph as given, the factors
    /// and the scale in `Outcome::calibration`. An online update does not calibrate.
    #[test]
    fn every_calibrated_back_end_rejects_what_loose_information_hides() {
        for any in [
            AnyGraph::Planar(loose::<SE2, 3>(1.0)),
            AnyGraph::Spatial(loose::<SE3, 6>(1.0)),
        ] {
            let bad = any.num_edges() - 1;
            for method in ["dcs", "sc", "gnc", "pcm", "pcm+gnc"] {
                let no = [("calibrate_below".to_string(), Value::Float(0.0))];
                let loose = run(&any, method, &no, &mut |_| true).unwrap();
                assert!(loose.accepted[bad] && loose.calibration.is_none(), "{method}");
                let cal = run(&any, method, &[], &mut |_| true).unwrap();
                let c = cal.calibration.clone().unwrap();
                assert!(c.variance_factors[0] < 1e-3 && c.scale > 10.0, "{method} {c:?}");
                assert!(cal.accepted[..bad].iter().all(|a| *a), "{method} {c:?}");
                // (gnc, pcm and pcm+gnc keep it, calibrated or not: gnc's graduation starts from
                // the least-squares solution the false loop closure bent and ends in that basin;
                // PCM's pairwise test against 50 odometry steps still passes it)
                let keeps = !["dcs", "sc"].contains(&method);
                assert_eq!(cal.accepted[bad], keeps, "{method} {c:?}");
                match (&cal.graph, &any) {
                    (AnyGraph::Planar(r), AnyGraph::Planar(g)) => assert_eq!(r.edges, g.edges),
                    (AnyGraph::Spatial(r), AnyGraph::Spatial(g)) => assert_eq!(r.edges, g.edges),
                    _ => unreachable!(),
                }
                let mut memo = crate::pipeline::Memo {
                    online_update: true,
                    ..Default::default()
                };
                let update = crate::pipeline::run_memo(&any, method, &[], &mut |_| true, &mut memo).unwrap();
                assert!(update.calibration.is_none(), "{method}");
            }
        }
    }

    /// With its extensions off `cps+` is `cps`; with them on the false loop closure is rejected,
    /// every true one kept, and the comparison reported.
    #[test]
    fn off_is_cps_and_on_verifies() {
        for any in [
            AnyGraph::Planar(square::<SE2, 3>(20.0, 5).0),
            AnyGraph::Spatial(square::<SE3, 6>(20.0, 5).0),
        ] {
            let cps = run(&any, "cps", &[], &mut |_| true).unwrap();
            let same = run(&any, "cps+", &off(), &mut |_| true).unwrap();
            assert_eq!(cps.graph, same.graph);
            assert_eq!(
                (&cps.accepted, &cps.weights, &cps.basis),
                (&same.accepted, &same.weights, &same.basis)
            );
            assert_eq!(same.basis_kind, Basis::Switch);
            let plus = run(&any, "cps+", &[], &mut |_| true).unwrap();
            assert_eq!(plus.basis_kind, Basis::Weight);
            let bad = plus.accepted.len() - 1;
            assert!(!plus.accepted[bad] && plus.accepted[..bad].iter().all(|a| *a));
            let Some(Diagnostics::Cps(t)) = &plus.diagnostics else {
                panic!("cps+ reports cps's diagnostics")
            };
            let v = t.verification.as_ref().unwrap();
            let names: Vec<&str> = v.answers.iter().map(|a| a.name).collect();
            assert_eq!(names[..2], ["cps", "dcs"]);
            assert!(v.answers.iter().all(|a| v.answers[v.chosen].cost <= a.cost));
            // all: sc is asked whatever the others said
            let all = [("second_opinion".to_string(), Value::Str("all".into()))];
            let every = run(&any, "cps+", &all, &mut |_| true).unwrap();
            let Some(Diagnostics::Cps(t)) = &every.diagnostics else {
                panic!("cps+ reports cps's diagnostics")
            };
            let names: Vec<&str> = t
                .verification
                .as_ref()
                .unwrap()
                .answers
                .iter()
                .map(|a| a.name)
                .collect();
            assert_eq!(names, ["cps", "dcs", "sc", "pcm"]);
            assert!(t.stage_seconds.iter().any(|(n, _)| *n == "second opinion (dcs)"));
            assert!(t.stage_seconds.iter().any(|(n, _)| *n == "verification (pcm)"));
            // PCM's opinion only on graphs with at most pcm_opinion loop closures
            let n = match &any {
                AnyGraph::Planar(g) => g.loop_closures().len(),
                AnyGraph::Spatial(g) => g.loop_closures().len(),
            };
            let capped = [
                ("second_opinion".to_string(), Value::Str("all".into())),
                ("pcm_opinion".to_string(), Value::Int(n as i64 - 1)),
            ];
            let Some(Diagnostics::Cps(t)) = run(&any, "cps+", &capped, &mut |_| true).unwrap().diagnostics
            else {
                panic!("cps+ reports cps's diagnostics")
            };
            let names: Vec<&str> = t.verification.unwrap().answers.iter().map(|a| a.name).collect();
            assert_eq!(names, ["cps", "dcs", "sc"]);
        }
    }
}
