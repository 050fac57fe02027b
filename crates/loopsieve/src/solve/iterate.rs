//! Gauss–Newton and Levenberg–Marquardt on the sparse normal equations: [`optimize`], the
//! reusable [`Solver`], their iteration loop, and the state update a step makes.

use super::assembly::Assembly;
use super::linear::{FactorError, SparseSystem};
use super::options::{Algorithm, IterationInfo, Observer, Options, Prune, Report, Timings};
use super::problem::{Layout, Problem};
use crate::geometry::{Pose, Vector};
use crate::{Error, Result};
use std::time::Instant;

/// Minimises the problem's cost from its current state, updating it in place.
pub fn optimize<P: Pose<D>, const D: usize>(
    p: &mut Problem<'_, P, D>,
    opts: &Options,
    observer: &mut dyn Observer<P, D>,
) -> Result<Report> {
    optimize_keeping(p, opts, observer, &mut None)
}

/// [`optimize`] on the analysed structure in `kept` when it serves `p`, instead of analysing
/// `p`'s own; `kept` is left holding the structure the solve ended on. It serves when
///
/// - it was analysed for `p`'s blocks and a pattern holding `p`'s ([`SparseSystem::holds`]; the
///   loop closures off at a warm start whose couplings it holds stay in): the same structure bit
///   for bit when the patterns are equal (an online update that only continues the last, on the
///   structure that one ended on);
/// - or it holds every block `p` writes to, `p`'s variables are its first columns in whole blocks,
///   `p` has no scalars and nothing is off at the start (its other columns stay as decoupled
///   placeholders, [`SparseSystem::restrict`]): the steps are those of `p`'s matrix (the
///   factorisation of a sub-pattern, other rounding), with the structure's fill (CPS's final
///   least squares on stage B's structure: one analysis fewer per online update).
pub fn optimize_keeping<P: Pose<D>, const D: usize>(
    p: &mut Problem<'_, P, D>,
    opts: &Options,
    observer: &mut dyn Observer<P, D>,
    kept: &mut Option<SparseSystem>,
) -> Result<Report> {
    let t_total = Instant::now();
    // (the problem was checked by `Solver::new` just now: no second check)
    // a rule that prunes at the first linearisation analyses that structure at once
    let first = opts
        .prune
        .filter(|r| Pruning::needed(r, false) == 1 && !opts.fixed_iterations);
    let mut solver = Solver::build(p, first.as_ref(), kept.take())?;
    let report = solver.iterate(p, opts, observer, t_total);
    *kept = Some(solver.asm.into_system());
    report
}

/// The sparsity pattern, ordering and symbolic factorisation of one problem's structure, kept
/// for repeated solves of that structure with other weights or poses (GNC's weighted solves).
pub struct Solver {
    layout: Layout,
    asm: Assembly,
    /// Setup time not yet reported (charged to the first solve).
    setup: f64,
    /// What the structure was built from: edges, scalars, anchored poses, scalar factors.
    shape: (usize, usize, Vec<bool>, usize),
    /// Which loop closures are out of the structure ([`Prune`]); kept across solves.
    pruning: Pruning,
    /// The estimated operations of a factorisation of the full structure (every loop closure in;
    /// `None`: built with some out, [`Prune::warm`]), against [`Prune::min_flops`].
    full_flops: Option<f64>,
}

/// The state of [`Prune`]: per edge, how many consecutive linearisations its scale has been
/// below the threshold, whether it is out of the structure and whether it was re-admitted
/// after rising (it then needs [`READMITTED_STREAK`] more linearisations off to leave again).
struct Pruning {
    below: Vec<u32>,
    out: Vec<bool>,
    n_out: usize,
    readmitted: Vec<bool>,
    /// Everything was re-admitted for the final check: no more pruning in this solve.
    done: bool,
    /// Counters updated at least once (a warm rule counts the first update as full history).
    started: bool,
    /// The scale at or below which an edge counts as off, when a refinement that did not
    /// converge lowered it below the rule's threshold ([`Pruning::tighten`]).
    level: Option<f64>,
    reanalyses: usize,
    peak: usize,
    /// Seconds spent in re-analyses not yet reported.
    seconds: f64,
}

impl Pruning {
    fn new(edges: usize) -> Pruning {
        Pruning {
            below: vec![0; edges],
            out: vec![false; edges],
            n_out: 0,
            readmitted: vec![false; edges],
            done: false,
            started: false,
            level: None,
            reanalyses: 0,
            peak: 0,
            seconds: 0.0,
        }
    }

    /// Edges out of the structure from the start under `rule`: the loop closures whose scale is
    /// already at or below its threshold, as a first update would take them out.
    fn off_at_start<P: Pose<D>, const D: usize>(rule: &Prune, p: &Problem<'_, P, D>) -> Pruning {
        let mut pruning = Pruning::new(p.edges.len());
        for (k, e) in p.edges.iter().enumerate() {
            if e.is_loop_closure() && p.edge_scale(k) <= rule.threshold {
                pruning.out[k] = true;
                pruning.below[k] = 1;
                pruning.n_out += 1;
            }
        }
        pruning.peak = pruning.n_out;
        pruning.started = pruning.n_out > 0;
        pruning
    }

    /// Takes the edges out of the structure to be those marked in `out` (a subset of this
    /// state's: a kept structure holds the others, [`Assembly::on_kept`]); their counters stay.
    fn keep_in(&mut self, out: &[bool]) {
        for (k, &o) in out.iter().enumerate() {
            if self.out[k] && !o {
                self.out[k] = false;
                self.n_out -= 1;
            }
        }
        self.peak = self.n_out;
        self.started = self.n_out > 0;
    }

    /// Consecutive linearisations off before an edge is a candidate: `rule.iterations`, or 1 at
    /// the first update of a warm rule (its history is the previous solves').
    fn needed(rule: &Prune, started: bool) -> usize {
        if rule.warm && !started {
            1
        } else {
            rule.iterations
        }
    }

    /// Updates the counters at the problem's current state (before a linearisation) and
    /// decides the structure: true when it changed (edges left or re-entered it).
    fn update<P: Pose<D>, const D: usize>(&mut self, rule: &Prune, p: &Problem<'_, P, D>) -> bool {
        if self.done {
            return false;
        }
        let mut changed = false;
        let mut candidates = Vec::new();
        let need = Self::needed(rule, self.started);
        self.started = true;
        for (k, e) in p.edges.iter().enumerate() {
            if !e.is_loop_closure() {
                continue;
            }
            let small = p.edge_scale(k) <= self.level(rule);
            if self.out[k] {
                if !small {
                    // it would pull again: back into the structure
                    self.readmit(k);
                    changed = true;
                }
                continue;
            }
            self.below[k] = if small { self.below[k] + 1 } else { 0 };
            let need = if self.readmitted[k] {
                need + READMITTED_STREAK
            } else {
                need
            };
            if self.below[k] as usize >= need {
                candidates.push(k);
            }
        }
        let enough = (rule.growth * self.n_out as f64).max(1.0);
        if !candidates.is_empty() && candidates.len() as f64 >= enough {
            for &k in &candidates {
                self.out[k] = true;
            }
            self.n_out += candidates.len();
            self.peak = self.peak.max(self.n_out);
            changed = true;
        }
        changed
    }

    /// Puts edge `k`, out of the structure, back into it (marked re-admitted).
    fn readmit(&mut self, k: usize) {
        self.out[k] = false;
        self.n_out -= 1;
        self.readmitted[k] = true;
        self.below[k] = 0;
    }

    /// Re-admits the edges out of the structure whose scale is above the rule's
    /// threshold at the problem's current state; true when there was one.
    fn readmit_risen<P: Pose<D>, const D: usize>(&mut self, rule: &Prune, p: &Problem<'_, P, D>) -> bool {
        self.readmit_above(self.level(rule), p)
    }

    /// Re-admits the edges out of the structure whose scale is above `level`; true
    /// when there was one.
    fn readmit_above<P: Pose<D>, const D: usize>(&mut self, level: f64, p: &Problem<'_, P, D>) -> bool {
        let mut changed = false;
        for k in 0..self.out.len() {
            if self.out[k] && p.edge_scale(k) > level {
                self.readmit(k);
                changed = true;
            }
        }
        changed
    }

    /// The scale at or below which an edge counts as off.
    fn level(&self, rule: &Prune) -> f64 {
        self.level.map_or(rule.threshold, |l| l.min(rule.threshold))
    }

    /// After a step whose refinement did not converge (the edges out pull too much for
    /// [`REFINEMENTS`] rounds): lowers the level 100-fold and re-admits the edges out
    /// whose scale is above it, until one is; below [`LOWEST_LEVEL`] every edge comes back and
    /// pruning stops for this solve. True when the structure changed.
    fn tighten<P: Pose<D>, const D: usize>(&mut self, rule: &Prune, p: &Problem<'_, P, D>) -> bool {
        match self.tightened_level(rule, p) {
            Some((level, _)) => {
                self.level = Some(level);
                self.readmit_above(level, p)
            }
            None => self.readmit_all(),
        }
    }

    /// The level [`Pruning::tighten`] goes to — the first 100-fold lowering at which an edge out
    /// of the structure is above it — and how many edges out are; `None` when that would be below
    /// [`LOWEST_LEVEL`] (every edge comes back).
    fn tightened_level<P: Pose<D>, const D: usize>(
        &self,
        rule: &Prune,
        p: &Problem<'_, P, D>,
    ) -> Option<(f64, usize)> {
        let mut level = self.level(rule);
        loop {
            level *= 1e-2;
            if level < LOWEST_LEVEL {
                return None;
            }
            let back = (0..self.out.len())
                .filter(|&k| self.out[k] && p.edge_scale(k) > level)
                .count();
            if back > 0 {
                return Some((level, back));
            }
        }
    }

    /// Whether [`Pruning::tighten`] would put back at most [`CHEAP_SHARE`] of the edges out of the
    /// structure (and at least one): then a refinement that does not converge in
    /// [`CHEAP_TIGHTENING_ROUNDS`] is better ended by it than continued.
    fn tightening_is_cheap<P: Pose<D>, const D: usize>(&self, rule: &Prune, p: &Problem<'_, P, D>) -> bool {
        if self.n_out == 0 || self.done {
            return false;
        }
        self.tightened_level(rule, p)
            .is_some_and(|(_, back)| back as f64 <= CHEAP_SHARE * self.n_out as f64)
    }

    /// Re-admits every edge out of the structure (no more pruning in this solve); true when there
    /// was one.
    fn readmit_all(&mut self) -> bool {
        self.done = true;
        if self.n_out == 0 {
            return false;
        }
        self.out.iter_mut().for_each(|o| *o = false);
        self.n_out = 0;
        true
    }

    /// Analyses the structure again without the edges out.
    fn rebuild<P: Pose<D>, const D: usize>(
        &mut self,
        p: &Problem<'_, P, D>,
        layout: &Layout,
        asm: &mut Assembly,
    ) -> Result<()> {
        let t = Instant::now();
        *asm = Assembly::new(p, layout, (self.n_out > 0).then_some(&self.out[..]))?;
        self.reanalyses += 1;
        self.seconds += t.elapsed().as_secs_f64();
        Ok(())
    }
}

impl Solver {
    /// Checks the problem and analyses its structure.
    pub fn new<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> Result<Solver> {
        Self::build(p, None, None)
    }

    /// The analysed structure, for [`optimize_keeping`] on problems whose pattern it holds.
    pub fn into_system(self) -> SparseSystem {
        self.asm.into_system()
    }

    /// [`Solver::new`], and with `first` (a [`Prune`] rule that prunes at the first
    /// linearisation: warm, or `iterations` 1) the loop closures whose scale is already at or
    /// below its threshold are left out of the first analysis — the structure that linearisation
    /// would prune to — instead of analysing the full structure and re-analysing it without them
    /// at once (an online update's solve, from switches already off: the same iterations bit for
    /// bit, one symbolic analysis fewer, and none of the false loop closures' fill in it).
    /// `reuse`: a structure analysed before, taken when it serves this one ([`optimize_keeping`]).
    fn build<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        first: Option<&Prune>,
        reuse: Option<SparseSystem>,
    ) -> Result<Solver> {
        let t0 = Instant::now();
        p.check()?;
        check_connected(p)?;
        let layout = Layout::new(p);
        let mut pruning = match first {
            Some(rule) => Pruning::off_at_start(rule, p),
            None => Pruning::new(p.edges.len()),
        };
        let mut reuse = reuse;
        let out = (pruning.n_out > 0).then_some(&pruning.out[..]);
        // a structure analysed for this pattern (or one holding it) serves as it is, the edges out
        // that it holds back in; else one analysed for a bigger problem (CPS's final least
        // squares on stage B's), else a new analysis
        let mut asm = match Assembly::on_kept(p, &layout, out, &mut reuse) {
            Ok(asm) => {
                pruning.keep_in(&asm.out);
                asm
            }
            Err(pattern) => {
                let bigger = reuse
                    .filter(|_| pruning.n_out == 0)
                    .and_then(|sys| Assembly::on_system(p, &layout, sys));
                match bigger {
                    Some(asm) => asm,
                    None => Assembly::analysed(p, &layout, out, pattern)?,
                }
            }
        };
        // a batch solve whose structure without the edges off is cheap to factorise analyses the
        // full one (for `Prune::min_flops`; it is pruned again only if that is costly). An online
        // update's (warm) keeps the edges off: its latency is one analysis
        if let Some(rule) = first.filter(|r| !r.warm && pruning.n_out > 0) {
            if asm.system.flops() < rule.min_flops {
                pruning = Pruning::new(p.edges.len());
                asm = Assembly::new(p, &layout, None)?;
            }
        }
        let full_flops = (pruning.n_out == 0).then(|| asm.system.flops());
        Ok(Solver {
            layout,
            asm,
            setup: t0.elapsed().as_secs_f64(),
            shape: Self::shape_of(p),
            pruning,
            full_flops,
        })
    }

    /// Puts every pruned edge back into the structure (and prunes no more); true when there was
    /// one (the caller then solves again on the full structure).
    pub fn readmit_all<P: Pose<D>, const D: usize>(&mut self, p: &Problem<'_, P, D>) -> Result<bool> {
        if !self.pruning.readmit_all() {
            return Ok(false);
        }
        self.pruning.rebuild(p, &self.layout, &mut self.asm)?;
        Ok(true)
    }

    fn shape_of<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> (usize, usize, Vec<bool>, usize) {
        (
            p.edges.len(),
            p.scalars.len(),
            p.anchored.clone(),
            p.scalar_factors.len(),
        )
    }

    /// Minimises the problem's cost from its current state, updating it in place; the problem
    /// must have the structure this solver was built for (weights and poses may differ).
    pub fn optimize<P: Pose<D>, const D: usize>(
        &mut self,
        p: &mut Problem<'_, P, D>,
        opts: &Options,
        observer: &mut dyn Observer<P, D>,
    ) -> Result<Report> {
        let t_total = Instant::now();
        if Self::shape_of(p) != self.shape {
            return Err(Error::Parameter(
                "a solver was reused on a problem of another structure".into(),
            ));
        }
        p.check()?;
        self.iterate(p, opts, observer, t_total)
    }

    /// The iterations on a problem already checked against this structure.
    fn iterate<P: Pose<D>, const D: usize>(
        &mut self,
        p: &mut Problem<'_, P, D>,
        opts: &Options,
        observer: &mut dyn Observer<P, D>,
        t_total: Instant,
    ) -> Result<Report> {
        run(p, opts, observer, self, t_total)
    }
}

/// How step `now` lies against step `before`: the cosine of their angle and the ratio of their
/// squared lengths `|now|² / |before|²`; `None` when their lengths differ or one is zero.
pub(crate) fn alignment(now: &[f64], before: &[f64]) -> Option<(f64, f64)> {
    if now.len() != before.len() {
        return None;
    }
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (x, y) in now.iter().zip(before) {
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    (aa > 0.0 && bb > 0.0).then(|| (ab / (aa * bb).sqrt(), aa / bb))
}

/// [`Algorithm::Auto`]'s watch for a two-state cycle of its Gauss–Newton phase: each accepted step
/// nearly the reverse of the one before (cosine below −0.9) and about as long (within a factor 2),
/// [`Options::gn_cycle_steps`] steps in a row. Reweighting methods fall into one: the weights at
/// one state send the step to the other state, whose weights send it back, while the cost at each
/// state's own weights keeps edging down, so the grace rule ([`Options::gn_grace_iterations`]) does
/// not end it (gnc on sphere2500 with 10 % random outliers; dcs on city10000 with 30 % random
/// outliers: steps of 17.6 m back and forth from iteration 27 to 245). Gauss–Newton's own
/// convergence shrinks its steps, and an overshoot it corrects is one reversal, not three.
#[derive(Default)]
struct Cycle {
    last: Vec<f64>,
    reversals: usize,
}

impl Cycle {
    /// Records an accepted step; true when the last `steps` (≥ 1) each reversed the one before.
    fn observe(&mut self, step: &[f64], steps: usize) -> bool {
        if steps == 0 {
            return false;
        }
        let reversed = alignment(step, &self.last)
            .is_some_and(|(cosine, ratio)| cosine < -0.9 && (0.25..=4.0).contains(&ratio));
        self.reversals = if reversed { self.reversals + 1 } else { 0 };
        self.last.clear();
        self.last.extend_from_slice(step);
        self.reversals >= steps
    }
}

/// The best state seen by [`Algorithm::Auto`]'s Gauss–Newton phase: cost, poses, scalars.
type Best<P> = Option<(f64, Vec<P>, Vec<f64>)>;

/// The iterations of [`optimize`] on an analysed structure.
fn run<P: Pose<D>, const D: usize>(
    p: &mut Problem<'_, P, D>,
    opts: &Options,
    observer: &mut dyn Observer<P, D>,
    solver: &mut Solver,
    t_total: Instant,
) -> Result<Report> {
    check_options(opts)?;
    let setup = std::mem::take(&mut solver.setup);
    let (layout, asm, pruning) = (&solver.layout, &mut solver.asm, &mut solver.pruning);
    // pruning pays only where the full structure's factorisation is costly
    let full_flops = solver.full_flops;
    let prune =
        (opts.prune).filter(|r| !opts.fixed_iterations && full_flops.is_none_or(|f| f >= r.min_flops));
    let (reanalyses0, seconds0) = (pruning.reanalyses, pruning.seconds);
    let mut timings = Timings {
        setup,
        ..Timings::default()
    };

    let initial_cost = p.cost();
    let mut cost = initial_cost;
    // `damped`: the iteration is Levenberg–Marquardt's (always for "lm", after the switch for "auto")
    let mut damped = opts.algorithm == Algorithm::LevenbergMarquardt;
    let mut lambda = if damped { opts.initial_lambda } else { 0.0 };
    let mut best: Best<P> = match opts.algorithm {
        Algorithm::Auto => Some((initial_cost, p.poses.clone(), p.scalars.clone())),
        _ => None,
    };
    let mut nu = 2.0;
    // "auto": consecutive Gauss–Newton steps without a new lowest cost, and the steps' cycle
    let mut stale = 0usize;
    let mut cycle = Cycle::default();
    let mut delta = vec![0.0; layout.dim];
    let mut trial_poses = p.poses.clone();
    let mut trial_scalars = p.scalars.clone();
    let mut iterations = 0;
    let mut rejected = 0;
    let mut converged = false;
    let mut termination = format!("reached the iteration limit ({})", opts.max_iterations);
    let (mut factor_flops_peak, mut factor_threads) = (0.0f64, 0usize);
    let mut factorizations = 0usize;
    let mut refinement_rounds = 0usize;
    // the chord method (Options::reuse_factorization): the weights and structure analyses at the
    // last Gauss–Newton factorisation, whether the next step may reuse it, and the last accepted
    // step's decrease and largest component
    let chord = opts.reuse_factorization > 0.0 && !opts.fixed_iterations && p.scalars.is_empty();
    let mut factored: Option<(Vec<f64>, usize)> = None;
    let mut reuse = false;
    let (mut last_decrease, mut last_step) = (f64::INFINITY, f64::INFINITY);

    // "auto" compares costs with the best state's: when an observer changes the weights, that
    // state's cost is re-evaluated under the new ones
    let mut seen_weights = if best.is_some() {
        p.weights.clone()
    } else {
        Vec::new()
    };
    'outer: while iterations < opts.max_iterations {
        observer.before_iteration(iterations, p);
        if let Some(b) = best.as_mut() {
            if seen_weights != p.weights {
                b.0 = p.cost_at(&b.1, &b.2);
                seen_weights.clone_from(&p.weights);
            }
        }
        if let Some(rule) = &prune {
            if pruning.update(rule, p) {
                pruning.rebuild(p, layout, asm)?;
            }
        }
        let t = Instant::now();
        cost = asm.assemble(p);
        hold_bound_scalars(p, layout, asm);
        timings.linearize += t.elapsed().as_secs_f64();
        iterations += 1;
        if !cost.is_finite() || !asm.is_finite() {
            return Err(Error::Singular(format!(
                "the cost or the normal equations are not finite at iteration {iterations} (cost {cost}): \
                 information values or errors too large for double precision, or non-finite poses"
            )));
        }
        if layout.dim == 0 {
            converged = true;
            termination = "nothing to optimise (every pose is anchored)".into();
            break;
        }
        let floor = damping_floor(asm, layout.dim);
        loop {
            // (not with edges out of the structure: their refinement would have to make up for
            // the old matrix too, and a refinement that fails re-admits edges)
            let keep = std::mem::take(&mut reuse)
                && lambda == 0.0
                && asm.coupling.is_empty()
                && factored
                    .as_ref()
                    .is_some_and(|(w, r)| *r == pruning.reanalyses && *w == p.weights);
            let fact = if keep {
                Ok(())
            } else {
                let t = Instant::now();
                let fact = asm.system.factorize(lambda, floor);
                timings.factorize += t.elapsed().as_secs_f64();
                factorizations += 1;
                factor_flops_peak = factor_flops_peak.max(asm.system.flops());
                factor_threads = factor_threads.max(asm.system.factor_threads());
                factored = match (&fact, chord && lambda == 0.0) {
                    (Ok(()), true) => Some((p.weights.clone(), pruning.reanalyses)),
                    _ => None,
                };
                fact
            };
            match fact {
                Ok(()) => {}
                Err(FactorError::NotPositiveDefinite { .. }) if !damped && best.is_some() => {
                    // "auto": Gauss–Newton cannot continue; damp from the best state
                    restore_best(p, &mut best);
                    damped = true;
                    lambda = opts.initial_lambda;
                    continue 'outer;
                }
                Err(FactorError::NotPositiveDefinite { .. })
                    if pruning.n_out > 0 && pruning.readmit_all() =>
                {
                    // an edge out of the structure was needed (it held a pose): all back in
                    pruning.rebuild(p, layout, asm)?;
                    continue 'outer;
                }
                Err(FactorError::NotPositiveDefinite { column }) => {
                    if !damped || lambda > 1e12 {
                        return Err(Error::Singular(format!(
                            "the normal equations are not positive definite at {}: that variable is not \
                             constrained by the edges (or their information is degenerate){}",
                            layout.describe(p, column),
                            if opts.algorithm == Algorithm::GaussNewton {
                                "; Levenberg–Marquardt (solver \"lm\") damps such systems"
                            } else {
                                ""
                            }
                        )));
                    }
                    lambda = (lambda * nu).max(1e-9);
                    nu *= 2.0;
                    rejected += 1;
                    continue;
                }
                Err(FactorError::OutOfMemory) => {
                    return Err(Error::Singular("out of memory in the factorisation".into()))
                }
            }
            let t = Instant::now();
            // a refinement that would end in a cheap tightening (few edges back in) stops early
            let rounds = match &prune {
                Some(rule) if !rule.refine => 0,
                Some(rule) if pruning.tightening_is_cheap(rule, p) => CHEAP_TIGHTENING_ROUNDS,
                _ => REFINEMENTS,
            };
            let mut used = 0;
            let refined = newton_step(asm, &mut delta, lambda, floor, rounds, &mut used);
            refinement_rounds += used;
            timings.solve += t.elapsed().as_secs_f64();
            let tightened = !refined
                && match &prune {
                    Some(rule) => pruning.tighten(rule, p),
                    None => pruning.readmit_all(),
                };
            if tightened {
                // the edges out of the structure pull too much for the refinement: the strongest
                // back in
                pruning.rebuild(p, layout, asm)?;
                continue 'outer;
            }
            let step_norm = max_norm(&delta);
            if !step_norm.is_finite() {
                return Err(Error::Singular(
                    "the linear solve produced a non-finite step".into(),
                ));
            }
            let t = Instant::now();
            apply_step(p, layout, &delta, &mut trial_poses, &mut trial_scalars);
            let new_cost = p.cost_at(&trial_poses, &trial_scalars);
            timings.evaluate += t.elapsed().as_secs_f64();

            let accept = !damped || new_cost <= cost;
            if accept {
                let decrease = cost - new_cost;
                if damped {
                    lambda = updated_lambda(lambda, decrease, &delta, asm, floor, layout.dim);
                    nu = 2.0;
                }
                std::mem::swap(&mut p.poses, &mut trial_poses);
                std::mem::swap(&mut p.scalars, &mut trial_scalars);
                let prev = cost;
                cost = new_cost;
                if !damped {
                    if let Some(b) = best.as_mut() {
                        // a cycle: Gauss–Newton steps back and forth between two states
                        let cycling = cycle.observe(&delta, opts.gn_cycle_steps);
                        if !cycling && cost < b.0 {
                            *b = (cost, p.poses.clone(), p.scalars.clone());
                            stale = 0;
                        } else if cycling
                            || {
                                stale += 1;
                                stale >= opts.gn_grace_iterations
                            }
                            || !cost.is_finite()
                        {
                            // "auto": Gauss–Newton has stopped helping (or cycles); damp from the
                            // best state
                            cost = restore_best(p, &mut best);
                            damped = true;
                            lambda = opts.initial_lambda;
                            let _ = cost;
                            continue 'outer;
                        }
                    }
                }
                let info = IterationInfo {
                    iteration: iterations,
                    cost,
                    lambda,
                    step_norm,
                };
                if !observer.after_iteration(&info) {
                    termination = "stopped by the caller".into();
                    break 'outer;
                }
                // the chord method: the next step keeps this factorisation while the decrease is
                // small and the steps shrink fast (tenfold: the local, fast regime, not a slow
                // crawl along a flat valley, where a small decrease says little about the step).
                // A reused step that did not shrink (the old matrix is off along a weakly
                // constrained direction, where the cost hardly changes) stops nothing: the next
                // step factorises afresh
                let doubtful = keep && step_norm > 0.5 * last_step;
                reuse = chord
                    && !damped
                    && !doubtful
                    && decrease >= 0.0
                    && decrease <= opts.reuse_factorization * prev
                    && step_norm <= 0.1 * last_step
                    && (!keep || decrease <= 0.1 * last_decrease);
                (last_decrease, last_step) = (decrease, step_norm);
                // "auto": no convergence test on a rising Gauss–Newton step — one that rises by
                // more than the cost's rounding (a sum of squares, evaluated to ~1e-13 of itself
                // on these sizes): at the minimum, steps change it by noise of either sign
                let exploring = best.is_some() && decrease < -ROUNDING * prev;
                if !(opts.fixed_iterations || exploring || doubtful) {
                    if let Some(why) = convergence(opts, cost, prev, decrease, step_norm) {
                        if final_check(prune, pruning, p) {
                            pruning.rebuild(p, layout, asm)?;
                            continue 'outer;
                        }
                        converged = true;
                        termination = why;
                        break 'outer;
                    }
                }
                if opts.stop_after > 0 && iterations >= opts.stop_after && cost < initial_cost {
                    termination = format!("stopped after {iterations} iterations (an update's budget)");
                    break 'outer;
                }
                break;
            }
            rejected += 1;
            lambda *= nu;
            nu *= 2.0;
            if lambda > MAX_LAMBDA {
                if final_check(prune, pruning, p) {
                    pruning.rebuild(p, layout, asm)?;
                    lambda = opts.initial_lambda;
                    nu = 2.0;
                    continue 'outer;
                }
                converged = true;
                termination = "no step lowers the cost (LM damping exhausted): at a minimum".into();
                break 'outer;
            }
        }
    }
    if opts.fixed_iterations && iterations == opts.max_iterations {
        termination = format!("ran the fixed {} iterations", opts.max_iterations);
        converged = true;
    }
    // "auto" may stop inside the grace window above its best state; lower by rounding only, the
    // best state is an earlier iterate of the same convergence, not a better point
    if let Some((_, poses, scalars)) = best {
        let now = p.cost();
        if p.cost_at(&poses, &scalars) < now - ROUNDING * now.abs() {
            p.poses = poses;
            p.scalars = scalars;
        }
    }
    // cost of the final state under the final weights
    let final_cost = p.cost();
    let _ = cost;
    timings.reanalyze = pruning.seconds - seconds0;
    timings.total = t_total.elapsed().as_secs_f64();
    Ok(Report {
        initial_cost,
        final_cost,
        iterations,
        factorizations,
        rejected_steps: rejected,
        converged,
        termination,
        timings,
        system_dim: layout.dim,
        hessian_nnz: asm.system.nnz(),
        factor_nnz: asm.system.factor_nnz(),
        reanalyses: pruning.reanalyses - reanalyses0,
        refinement_rounds,
        pruned_peak: pruning.peak,
        factor_flops_peak,
        factor_threads,
    })
}

/// Whether the solve, about to stop, must first re-admit edges out of the structure and go on
/// (they are re-admitted here; the caller rebuilds the structure): those whose scale has risen
/// above the threshold at the final state, or all of them with
/// [`Prune::end_on_full_structure`].
fn final_check<P: Pose<D>, const D: usize>(
    prune: Option<Prune>,
    pruning: &mut Pruning,
    p: &Problem<'_, P, D>,
) -> bool {
    let Some(rule) = prune.filter(|r| r.final_check) else {
        return false;
    };
    if pruning.n_out == 0 {
        return false;
    }
    if rule.end_on_full_structure {
        return pruning.readmit_all();
    }
    pruning.readmit_risen(&rule, p)
}

/// Fails unless the tolerances are finite and ≥ 0 and the initial λ finite and > 0.
fn check_options(opts: &Options) -> Result<()> {
    let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
    if !(finite_nonneg(opts.relative_cost_tolerance)
        && finite_nonneg(opts.step_tolerance)
        && finite_nonneg(opts.initial_lambda)
        && opts.initial_lambda > 0.0
        && finite_nonneg(opts.reuse_factorization))
    {
        return Err(Error::Parameter(
            "solver tolerances and reuse_factorization must be finite and ≥ 0, and the initial λ finite and > 0".into(),
        ));
    }
    Ok(())
}

/// The least diagonal entry of Levenberg–Marquardt's scaling: 1e-9 of H's largest diagonal
/// entry (of the first `dim`).
fn damping_floor(asm: &Assembly, dim: usize) -> f64 {
    1e-9 * (0..dim)
        .map(|k| asm.system.diagonal(k))
        .fold(0.0, f64::max)
        .max(1e-300)
}

/// Puts the best state of [`Algorithm::Auto`]'s Gauss–Newton phase back into `p` (it must
/// be there) and returns its cost; `best` is then empty.
fn restore_best<P: Pose<D>, const D: usize>(p: &mut Problem<'_, P, D>, best: &mut Best<P>) -> f64 {
    let (bc, poses, scalars) = best.take().expect("checked");
    p.poses = poses;
    p.scalars = scalars;
    bc
}

/// `delta = −(H + λD)⁻¹ g` with the last factorisation; false when the refinement below failed.
///
/// With edges out of the structure the factorised matrix is `A − C`, `A = H + λD` the full
/// system and `C` what the edges out of the structure contribute to it: their whole pose blocks
/// (the blocks on the diagonal too, so that `A − C` is the system of the graph without them
/// and, for the reweighting methods, `C` is positive semi-definite: the eigenvalues of
/// `(A − C)⁻¹ A` are ≥ 1) and their couplings to switch variables ([`Assembly::coupling`];
/// Marquardt's `D` is the full system's, [`SparseSystem::lifted_diagonal_mut`]). The step of the
/// full system is then found by conjugate gradients on `A δ = −g` preconditioned by the
/// factorised `A − C`, from `δ = −(A − C)⁻¹ g`, until an update moves `δ` by less than
/// [`REFINED`] of its largest component. `(A − C)⁻¹ A` is close to the identity (those edges'
/// scales are below [`Prune::threshold`]), so a few rounds do; when `rounds` do not, the caller
/// takes the strongest edges back in. With `rounds` 0 (no [`Prune::refine`]) the step is
/// `−(A − C)⁻¹ g`.
///
/// [`SparseSystem::lifted_diagonal_mut`]: super::linear::SparseSystem::lifted_diagonal_mut
fn newton_step(
    asm: &mut Assembly,
    delta: &mut [f64],
    lambda: f64,
    floor: f64,
    rounds: usize,
    used: &mut usize,
) -> bool {
    for (d, g) in delta.iter_mut().zip(&asm.gradient) {
        *d = -g;
    }
    asm.system.solve_in_place(delta);
    if asm.coupling.is_empty() || rounds == 0 {
        return true;
    }
    let n = delta.len();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let full = |asm: &Assembly, x: &[f64], y: &mut [f64]| {
        asm.system.multiply(x, y, lambda, floor);
        asm.apply_coupling(x, y);
    };
    let mut q = vec![0.0; n];
    full(asm, delta, &mut q);
    // residual r = −g − A δ, preconditioned z = (A − C)⁻¹ r
    let mut r: Vec<f64> = asm.gradient.iter().zip(&q).map(|(g, a)| -g - a).collect();
    let mut z = r.clone();
    asm.system.solve_in_place(&mut z);
    let mut dir = z.clone();
    let mut rz = dot(&r, &z);
    for _ in 0..rounds {
        *used += 1;
        full(asm, &dir, &mut q);
        let curvature = dot(&dir, &q);
        if !(curvature > 0.0 && rz.is_finite()) {
            // a zero residual (done) or a broken recursion
            return rz == 0.0;
        }
        let alpha = rz / curvature;
        let mut moved = 0.0f64;
        for k in 0..n {
            let u = alpha * dir[k];
            delta[k] += u;
            r[k] -= alpha * q[k];
            moved = moved.max(u.abs());
        }
        let size = max_norm(delta);
        if !size.is_finite() {
            return false;
        }
        if moved <= REFINED * size {
            return true;
        }
        z.copy_from_slice(&r);
        asm.system.solve_in_place(&mut z);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for k in 0..n {
            dir[k] = z[k] + beta * dir[k];
        }
    }
    false
}

/// Extra consecutive linearisations off before a re-admitted edge may leave the structure again
/// (an edge flipping on and off would otherwise re-analyse it every iteration).
const READMITTED_STREAK: usize = 2;

/// Most conjugate-gradient rounds of a step with edges out of the structure ([`newton_step`]).
/// A round is one multiply and one pair of triangular solves with the pruned factor, far cheaper
/// than the factorisation of the structure the edges would fill; 30 were too few where thousands
/// of loop closures leave a chain-like structure at once (maxmix's null components on
/// sphere2500: 1.5e-5 after 30 rounds, converged within 100; 5.9 → 0.93 s).
const REFINEMENTS: usize = 100;

/// Rounds of a refinement whose failure would only put a few edges back ([`CHEAP_SHARE`] of those
/// out, [`Pruning::tightening_is_cheap`]): the tightening then costs little fill, and the rounds
/// after these converge slowly. On a 100,000-pose synthetic grid with 30 % random outliers (dcs,
/// 23,773 loop closures out, a tightening would put 13–15 % back; 26 ms a round against 40 ms a
/// factorisation) the refinements took 50–100 rounds: 224 s with [`REFINEMENTS`] rounds, 73 s with
/// 30 and the tightenings (largest factorisation 8.8e7 → 1.3e8 operations), the same iterations.
/// Where a tightening would put back every edge out (maxmix's null components on sphere2500: 100 %)
/// the rounds go on to [`REFINEMENTS`]; a step that stagnated at rounding within 30 rounds is taken
/// either way (dcs on sphere2500, 19 %: unchanged).
const CHEAP_TIGHTENING_ROUNDS: usize = 30;

/// The share of the edges out of the structure up to which putting them back is cheap
/// ([`CHEAP_TIGHTENING_ROUNDS`]).
const CHEAP_SHARE: f64 = 0.25;

/// A refinement is done when a round moves the step by at most this fraction of its largest
/// component ([`newton_step`]): the step is then the full system's to about this relative
/// accuracy — an inexact Newton step whose error is far below what the next Gauss–Newton step
/// corrects, so the iterations and the fixed point are the unpruned solve's. It was 1e-12, with
/// steps that stagnated at rounding above it taken at 1e-8 (the first, large steps after many
/// edges left the structure: sphere2500 with 30 % outliers, 5e-9 after 30 rounds); 1e-8 for
/// every step took 10–40 % fewer rounds with the same iterations (dcs: garage 20 % random
/// 481 → 344 rounds, a 10,000-pose grid with 30 % 463 → 366, m3500 10 % mixed 35 → 25; poses
/// within 2e-10 m of the unpruned solve's).
const REFINED: f64 = 1e-8;

/// A rise of the cost below this fraction of it is rounding, not a rise ([`Algorithm::Auto`]'s
/// convergence test applies).
const ROUNDING: f64 = 1e-12;

/// The lowest level [`Pruning::tighten`] goes to before it re-admits every edge.
const LOWEST_LEVEL: f64 = 1e-12;

/// The step's largest component in magnitude, ∞ when one is not finite (a NaN component must
/// not vanish in the fold: f64::max ignores NaN).
fn max_norm(delta: &[f64]) -> f64 {
    delta.iter().fold(0.0f64, |m, d| {
        if d.is_finite() {
            m.max(d.abs())
        } else {
            f64::INFINITY
        }
    })
}

/// Nielsen's update of the damping λ after an accepted step that lowered the cost by
/// `decrease`, from the gain ratio of that decrease to the one the damped model predicts.
fn updated_lambda(lambda: f64, decrease: f64, delta: &[f64], asm: &Assembly, floor: f64, dim: usize) -> f64 {
    let gd: f64 = delta.iter().zip(&asm.gradient).map(|(d, g)| d * g).sum();
    let dd: f64 = (0..dim)
        .map(|k| asm.system.diagonal(k).max(floor) * delta[k] * delta[k])
        .sum();
    let predicted = -gd + lambda * dd;
    let rho = if predicted > 0.0 {
        decrease / predicted
    } else {
        0.0
    };
    let mut lambda = lambda;
    lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
    // At a minimum every accepted step gains ~nothing (ρ ≈ 0) and λ doubles each time: with
    // `fixed_iterations` it would overflow after ~1000 iterations and the factorisation of
    // H + ∞·D fail as "not positive definite". Capped where a rejected step stops anyway.
    lambda.clamp(1e-12, MAX_LAMBDA)
}

/// The largest damping: beyond it no step changes the state (LM stops on a rejection there).
const MAX_LAMBDA: f64 = 1e16;

/// Why the iteration has converged after an accepted step from cost `prev` to `cost` (a
/// `decrease`) of largest component `step_norm`, or `None` when it has not.
fn convergence(opts: &Options, cost: f64, prev: f64, decrease: f64, step_norm: f64) -> Option<String> {
    if cost <= 1e-300 {
        return Some("cost is zero".into());
    }
    if decrease.abs() <= opts.relative_cost_tolerance * prev {
        return Some(format!(
            "relative cost decrease {:.3e} below tolerance {:.1e}",
            decrease.abs() / prev.max(1e-300),
            opts.relative_cost_tolerance
        ));
    }
    if step_norm <= opts.step_tolerance {
        return Some(format!(
            "step {step_norm:.3e} below tolerance {:.1e}",
            opts.step_tolerance
        ));
    }
    None
}

/// Checks that every free pose is connected to an anchored one (else H is singular).
pub(super) fn check_connected<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> Result<()> {
    match p.ungrounded_vertex(None) {
        Some(k) => Err(Error::Singular(format!(
            "vertex {} is not connected to an anchored vertex (or one with a prior) by any chain of \
             edges: its pose is unconstrained",
            p.ids[k]
        ))),
        None => Ok(()),
    }
}

pub(super) fn apply_step<P: Pose<D>, const D: usize>(
    p: &Problem<'_, P, D>,
    layout: &Layout,
    delta: &[f64],
    poses: &mut [P],
    scalars: &mut [f64],
) {
    for (k, off) in layout.pose_offset.iter().enumerate() {
        if let Some(o) = *off {
            let d = Vector::<D>::from_column_slice(&delta[o..o + D]);
            poses[k] = p.poses[k].retract(&d);
        } else {
            poses[k] = p.poses[k];
        }
    }
    for (s, &c) in layout.scalar_offset.iter().enumerate() {
        let (lo, hi) = p.scalar_bounds[s];
        scalars[s] = (p.scalars[s] + delta[c]).clamp(lo, hi);
    }
}

/// Projected Newton for the scalars' box bounds: a scalar at a bound whose descent direction
/// (−gradient) points out of the box is held for this step (decoupled, zero gradient). Without
/// this, the step of the unconstrained model is clamped afterwards, the model's predicted decrease
/// no longer matches, and Levenberg–Marquardt's damping grows on switch problems.
fn hold_bound_scalars<P: Pose<D>, const D: usize>(
    p: &Problem<'_, P, D>,
    layout: &Layout,
    asm: &mut Assembly,
) {
    let mut held = Vec::new();
    for (s, &c) in layout.scalar_offset.iter().enumerate() {
        let (lo, hi) = p.scalar_bounds[s];
        let (v, g) = (p.scalars[s], asm.gradient[c]);
        if (v <= lo && g > 0.0) || (v >= hi && g < 0.0) {
            held.push(c);
        }
    }
    asm.isolate(&held);
    for c in held {
        asm.gradient[c] = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::synthetic;
    use super::super::{ScalarFactor, Silent};
    use super::*;
    use crate::geometry::{Matrix, SE2, SE3};
    use crate::graph::{Edge, PoseGraph};

    /// The largest component of the cost's gradient at the problem's state.
    fn largest_gradient<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> f64 {
        let layout = Layout::new(p);
        let mut asm = Assembly::new(p, &layout, None).unwrap();
        asm.assemble(p);
        asm.gradient.iter().fold(0.0f64, |m, g| m.max(g.abs()))
    }

    fn converges<P: Pose<D>, const D: usize>(alg: Algorithm) -> (f64, Vec<P>) {
        let (g, truth) = synthetic::<P, D>(200, 11);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let opts = Options {
            algorithm: alg,
            ..Options::default()
        };
        let r = optimize(&mut p, &opts, &mut Silent).unwrap();
        assert!(r.converged, "{}", r.termination);
        assert!(r.final_cost < r.initial_cost);
        // first-order optimality: the gradient vanishes
        let gmax = largest_gradient(&p);
        assert!(gmax < 1e-6, "gradient {gmax}");
        // close to the truth (noise is small)
        let err = p.poses.iter().zip(&truth).map(|(a, b)| {
            let (pa, pb) = (a.position(), b.position());
            ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt()
        });
        assert!(err.fold(0.0, f64::max) < 1.0);
        (r.final_cost, p.poses)
    }

    /// The chord method near the optimum: fewer factorisations than linearisations, the same
    /// optimum as factorising every iteration (and its gradient vanishes), 2D and 3D; off with
    /// `reuse_factorization` 0, with fixed iterations, and when the weights change every iteration.
    fn chord_case<P: Pose<D>, const D: usize>() {
        let (g, _) = synthetic::<P, D>(300, 21);
        let solve = |reuse: f64, fixed: bool, observer: &mut dyn Observer<P, D>| {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            let opts = Options {
                reuse_factorization: reuse,
                fixed_iterations: fixed,
                max_iterations: if fixed { 12 } else { 100 },
                ..Options::default()
            };
            let r = optimize(&mut p, &opts, observer).unwrap();
            assert!(
                r.converged,
                "reuse {reuse}, fixed {fixed}: {} ({} factorisations)",
                r.termination, r.factorizations
            );
            (r, p.poses)
        };
        let (fresh, x_fresh) = solve(0.0, false, &mut Silent);
        assert_eq!(fresh.factorizations, fresh.iterations);
        // a threshold these small graphs reach one step before the last
        let (chord, x_chord) = solve(1e-3, false, &mut Silent);
        assert!(
            chord.factorizations < chord.iterations,
            "{} factorisations in {} iterations",
            chord.factorizations,
            chord.iterations
        );
        let gap = largest_gap(&x_chord, &x_fresh);
        assert!(gap < 1e-7, "{gap}");
        assert!((chord.final_cost - fresh.final_cost).abs() <= 1e-9 * fresh.final_cost);
        let gmax = largest_gradient(&Problem::new(&g.ids, x_chord, &g.edges, &[]));
        assert!(gmax < 1e-6, "gradient {gmax}");
        let (fixed, _) = solve(1e-3, true, &mut Silent);
        assert_eq!(
            fixed.factorizations, fixed.iterations,
            "fixed iterations factorise each"
        );
        struct Reweight;
        impl<P: Pose<D>, const D: usize> Observer<P, D> for Reweight {
            fn before_iteration(&mut self, iteration: usize, p: &mut Problem<'_, P, D>) {
                let k = p.weights.len() - 1;
                // a change too small to matter, but a change
                p.weights[k] = 1.0 + 1e-12 * iteration as f64;
            }
        }
        let (weighted, _) = solve(1e-3, false, &mut Reweight);
        assert_eq!(
            weighted.factorizations, weighted.iterations,
            "new weights, new factorisation"
        );
    }

    /// Options out of range are one error naming them, before any work.
    #[test]
    fn negative_or_non_finite_options_are_refused() {
        let (g, _) = synthetic::<SE2, 3>(20, 2);
        for opts in [
            Options {
                reuse_factorization: -1.0,
                ..Options::default()
            },
            Options {
                reuse_factorization: f64::NAN,
                ..Options::default()
            },
            Options {
                step_tolerance: -1e-10,
                ..Options::default()
            },
        ] {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            match optimize(&mut p, &opts, &mut Silent) {
                Err(Error::Parameter(m)) => assert!(m.contains("reuse_factorization"), "{m}"),
                other => panic!("{opts:?}: {other:?}"),
            }
            assert_eq!(p.poses, g.poses, "nothing moved");
        }
    }

    #[test]
    fn steps_near_the_optimum_reuse_the_factorisation_and_reach_the_same_optimum() {
        chord_case::<SE2, 3>();
        chord_case::<SE3, 6>();
    }

    #[test]
    fn gauss_newton_and_lm_reach_the_same_optimum_2d_and_3d() {
        let (c1, _) = converges::<SE2, 3>(Algorithm::GaussNewton);
        let (c2, _) = converges::<SE2, 3>(Algorithm::LevenbergMarquardt);
        assert!((c1 - c2).abs() < 1e-8 * c1, "{c1} vs {c2}");
        let (c1, _) = converges::<SE3, 6>(Algorithm::GaussNewton);
        let (c2, _) = converges::<SE3, 6>(Algorithm::LevenbergMarquardt);
        assert!((c1 - c2).abs() < 1e-8 * c1, "{c1} vs {c2}");
    }

    #[test]
    fn a_reused_solver_gives_a_fresh_solvers_result_and_refuses_another_structure() {
        let (g, _) = synthetic::<SE2, 3>(120, 5);
        let opts = Options::default();
        // two weighted solves in a row, once on one reused structure and once fresh each time
        let mut reused = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let mut fresh = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let mut solver = Solver::new(&reused).unwrap();
        for w in [1.0, 0.25] {
            let last = g.edges.len() - 1;
            reused.weights[last] = w;
            fresh.weights[last] = w;
            let a = solver.optimize(&mut reused, &opts, &mut Silent).unwrap();
            let b = optimize(&mut fresh, &opts, &mut Silent).unwrap();
            assert_eq!(reused.poses, fresh.poses);
            assert_eq!((a.iterations, a.final_cost), (b.iterations, b.final_cost));
        }
        // weights are still checked on every solve
        reused.weights[0] = f64::NAN;
        assert!(solver.optimize(&mut reused, &opts, &mut Silent).is_err());
        // another structure is refused, not solved with the wrong pattern
        let fewer = &g.edges[..g.edges.len() - 1];
        let mut other = Problem::new(&g.ids, g.poses.clone(), fewer, &[]);
        let err = solver.optimize(&mut other, &opts, &mut Silent).unwrap_err();
        assert!(err.to_string().contains("another structure"), "{err}");
    }

    /// A least-squares solve on a structure analysed for a bigger problem (switches on the loop
    /// closures, as CPS's stage B) ends where a solve on its own does; a structure that lacks one
    /// of its blocks is not taken.
    fn kept_structure_case<P: Pose<D>, const D: usize>() {
        let (g, _) = synthetic::<P, D>(120, 7);
        let opts = Options::default();
        let lcs = g.loop_closures();
        let mut switched = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        for &k in &lcs {
            switched.add_switch(k, 1.0);
        }
        let mut kept = None;
        optimize_keeping(&mut switched, &opts, &mut Silent, &mut kept).unwrap();
        // every other loop closure, from dead reckoning: on the kept structure and on its own
        let keep: Vec<bool> = (0..g.edges.len())
            .map(|k| !g.edges[k].is_loop_closure() || lcs.binary_search(&k).unwrap() % 2 == 0)
            .collect();
        let edges = g.edges_where(&keep);
        let mut on_kept = Problem::new(&g.ids, g.poses.clone(), &edges, &[]);
        let mut own = Problem::new(&g.ids, g.poses.clone(), &edges, &[]);
        let columns = Layout::new(&own).dim;
        let a = optimize_keeping(&mut on_kept, &opts, &mut Silent, &mut kept).unwrap();
        let sys = kept.take().unwrap();
        assert_eq!(sys.dim(), columns);
        assert_eq!(
            sys.placeholders(),
            lcs.len(),
            "the switches' columns are placeholders"
        );
        let b = optimize(&mut own, &opts, &mut Silent).unwrap();
        assert!(a.converged && b.converged);
        assert!((a.final_cost - b.final_cost).abs() <= 1e-9 * b.final_cost);
        for (x, y) in on_kept.poses.iter().zip(&own.poses) {
            assert!(x.local(y).norm() < 1e-8, "{}", x.local(y).norm());
        }
        // a structure without the loop closures: not taken (a new analysis), the same optimum
        let odometry: Vec<bool> = g.edges.iter().map(|e| !e.is_loop_closure()).collect();
        let chain = g.edges_where(&odometry);
        let mut small = Problem::new(&g.ids, g.poses.clone(), &chain, &[]);
        let mut kept = None;
        optimize_keeping(&mut small, &opts, &mut Silent, &mut kept).unwrap();
        let mut again = Problem::new(&g.ids, g.poses.clone(), &edges, &[]);
        let c = optimize_keeping(&mut again, &opts, &mut Silent, &mut kept).unwrap();
        assert_eq!(kept.unwrap().placeholders(), 0);
        assert_eq!(again.poses, own.poses);
        assert_eq!((c.iterations, c.final_cost), (b.iterations, b.final_cost));
    }

    /// A structure kept from a solve of the same pattern — also after it served a smaller problem
    /// with placeholders — is taken without an analysis and gives the fresh solve's answer bit for
    /// bit; one that holds more couplings (loop closures off at a warm start, out of a fresh
    /// structure) is taken with those edges back in, and gives the same optimum.
    fn kept_structure_again_case<P: Pose<D>, const D: usize>() {
        let (g, _) = synthetic::<P, D>(120, 9);
        let opts = Options::default();
        let lcs = g.loop_closures();
        let switched = || {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            for &k in &lcs {
                p.add_switch(k, 1.0);
            }
            p
        };
        let mut kept = None;
        optimize_keeping(&mut switched(), &opts, &mut Silent, &mut kept).unwrap();
        // served a smaller problem (the odometry and every loop closure, no switches)
        let mut plain = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        optimize_keeping(&mut plain, &opts, &mut Silent, &mut kept).unwrap();
        assert_eq!(kept.as_ref().unwrap().placeholders(), lcs.len());
        let (mut a, mut b) = (switched(), switched());
        let ra = optimize_keeping(&mut a, &opts, &mut Silent, &mut kept).unwrap();
        let rb = optimize(&mut b, &opts, &mut Silent).unwrap();
        assert_eq!(
            kept.as_ref().unwrap().placeholders(),
            0,
            "every column the caller's"
        );
        assert_eq!((ra.iterations, ra.final_cost), (rb.iterations, rb.final_cost));
        assert_eq!((&a.poses, &a.scalars), (&b.poses, &b.scalars), "bit for bit");
        // warm starts: with every other loop closure off (weight 1e-9) a fresh structure leaves
        // them out; with one more off, the kept structure holds that one's blocks and takes it back
        // in (one edge, below pruning's growth of the many out: no analysis), a fresh one leaves
        // it out too
        assert!(lcs.len() >= 24, "{} loop closures", lcs.len());
        let weighted = |extra: usize| {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            for (i, &k) in lcs.iter().enumerate() {
                if i % 2 == 0 || i / 2 < extra {
                    p.weights[k] = 1e-9;
                }
            }
            p
        };
        let warm = Options {
            prune: Some(Prune {
                warm: true,
                ..Prune::on_any_size()
            }),
            ..opts
        };
        let mut kept = None;
        optimize_keeping(&mut weighted(0), &warm, &mut Silent, &mut kept).unwrap();
        let nnz = kept.as_ref().unwrap().nnz();
        let (mut c, mut d) = (weighted(1), weighted(1));
        let rc = optimize_keeping(&mut c, &warm, &mut Silent, &mut kept).unwrap();
        let mut fresh = None;
        let rd = optimize_keeping(&mut d, &warm, &mut Silent, &mut fresh).unwrap();
        assert!(
            fresh.unwrap().nnz() < nnz,
            "a fresh analysis leaves the new one out"
        );
        assert_eq!(kept.unwrap().nnz(), nnz, "the kept structure served");
        assert!(rc.converged && rd.converged);
        assert!((rc.final_cost - rd.final_cost).abs() <= 1e-9 * rd.final_cost.max(1.0));
        for (x, y) in c.poses.iter().zip(&d.poses) {
            assert!(x.local(y).norm() < 1e-7, "{}", x.local(y).norm());
        }
    }

    #[test]
    fn a_kept_structure_serves_its_own_pattern_again_2d_and_3d() {
        kept_structure_again_case::<SE2, 3>();
        kept_structure_again_case::<SE3, 6>();
    }

    #[test]
    fn a_kept_structure_serves_a_smaller_problem_2d_and_3d() {
        kept_structure_case::<SE2, 3>();
        kept_structure_case::<SE3, 6>();
    }

    #[test]
    fn fixed_iterations_far_past_the_minimum_stay_there() {
        // LM's λ doubled at every accepted no-gain step and overflowed after ~1000 iterations:
        // then "not positive definite … not constrained" (csail, 1000 fixed iterations)
        let (g, _) = synthetic::<SE2, 3>(60, 3);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let opts = Options {
            algorithm: Algorithm::LevenbergMarquardt,
            fixed_iterations: true,
            max_iterations: 2000,
            ..Options::default()
        };
        let r = optimize(&mut p, &opts, &mut Silent).unwrap();
        let mut q = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let once = optimize(&mut q, &Options::default(), &mut Silent).unwrap();
        assert!(r.converged && (r.final_cost - once.final_cost).abs() <= 1e-9 * once.final_cost);
    }

    /// With loop closures out of the structure, the step (conjugate gradients preconditioned by the
    /// factor of the graph without them) is the full system's, damped or not, to the refinement's
    /// accuracy ([`REFINED`]; at 1e-9 to rounding); Marquardt's scaling counts the diagonal blocks
    /// of the edges out; the factor is smaller.
    #[test]
    fn the_step_with_edges_out_of_the_structure_is_the_full_one() {
        for (scale, accuracy) in [(1e-9, 1e-11), (1e-3, 10.0 * REFINED)] {
            step_with_edges_out_is_the_full_one(scale, accuracy);
        }
    }

    fn step_with_edges_out_is_the_full_one(scale: f64, accuracy: f64) {
        let (g, _) = synthetic::<SE2, 3>(120, 4);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let lcs = g.loop_closures();
        let mut out = vec![false; g.edges.len()];
        for &k in lcs.iter().step_by(2) {
            p.weights[k] = scale;
            out[k] = true;
        }
        let layout = Layout::new(&p);
        let mut full = Assembly::new(&p, &layout, None).unwrap();
        let mut pruned = Assembly::new(&p, &layout, Some(&out)).unwrap();
        assert!(pruned.system.nnz() < full.system.nnz());
        for lambda in [0.0, 1e-3] {
            let c_full = full.assemble(&p);
            let c_pruned = pruned.assemble(&p);
            assert_eq!(c_full, c_pruned, "the cost counts every edge");
            assert!(!pruned.coupling.is_empty());
            let floor = damping_floor(&full, layout.dim);
            assert_eq!(floor, damping_floor(&pruned, layout.dim), "the same diagonal");
            for k in 0..layout.dim {
                let (d_full, d_pruned) = (full.system.diagonal(k), pruned.system.diagonal(k));
                assert!(
                    (d_full - d_pruned).abs() <= 1e-14 * d_full,
                    "{k}: {d_full} {d_pruned}"
                );
            }
            full.system.factorize(lambda, floor).unwrap();
            pruned.system.factorize(lambda, floor).unwrap();
            let (mut a, mut b) = (vec![0.0; layout.dim], vec![0.0; layout.dim]);
            assert!(newton_step(&mut full, &mut a, lambda, floor, REFINEMENTS, &mut 0));
            assert!(newton_step(
                &mut pruned,
                &mut b,
                lambda,
                floor,
                REFINEMENTS,
                &mut 0
            ));
            let gap = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            assert!(
                gap <= accuracy * max_norm(&a),
                "scale {scale}, λ {lambda}: {gap} of {}",
                max_norm(&a)
            );
        }
    }

    /// LM options converging tightly, with `prune`.
    fn tight(prune: Option<Prune>) -> Options {
        Options {
            algorithm: Algorithm::GaussNewton,
            relative_cost_tolerance: 1e-15,
            step_tolerance: 1e-12,
            prune,
            ..Options::default()
        }
    }

    /// The largest tangent-space distance between corresponding poses.
    fn largest_gap<P: Pose<D>, const D: usize>(a: &[P], b: &[P]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| x.between(y).log().amax())
            .fold(0.0, f64::max)
    }

    /// An observer that rejects loop closure `k` (weight 1e-12) for the first `until` iterations
    /// and accepts it afterwards: a true loop closure a robust method first distrusts.
    struct LateAccept {
        k: usize,
        until: usize,
    }
    impl<P: Pose<D>, const D: usize> Observer<P, D> for LateAccept {
        fn before_iteration(&mut self, iteration: usize, p: &mut Problem<'_, P, D>) {
            p.weights[self.k] = if iteration < self.until { 1e-12 } else { 1.0 };
        }
    }

    /// A tightening is cheap when it would put back at most a quarter of the edges out (those whose
    /// scale is above the next level, 1e-8 under the default rule), never when none is out.
    #[test]
    fn a_tightening_is_cheap_when_it_puts_few_edges_back() {
        let (g, _) = synthetic::<SE2, 3>(60, 4);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let lcs = g.loop_closures();
        assert!(lcs.len() >= 12);
        let rule = Prune::on_any_size();
        let mut pruning = Pruning::new(g.edges.len());
        assert!(!pruning.tightening_is_cheap(&rule, &p), "nothing out");
        for &k in &lcs[..12] {
            p.weights[k] = 1e-10;
            pruning.out[k] = true;
        }
        pruning.n_out = 12;
        // every edge out far below the next level: the tightening goes on down until one is back
        assert!(!pruning.tightening_is_cheap(&rule, &p));
        p.weights[lcs[0]] = 1e-7;
        assert!(pruning.tightening_is_cheap(&rule, &p), "1 of 12 back");
        for &k in &lcs[1..3] {
            p.weights[k] = 1e-7;
        }
        assert!(pruning.tightening_is_cheap(&rule, &p), "3 of 12 back");
        p.weights[lcs[3]] = 1e-7;
        assert!(!pruning.tightening_is_cheap(&rule, &p), "4 of 12 back");
    }

    /// A loop closure pruned early comes back when its weight does, and the solve ends where
    /// the unpruned one does (on the full structure: the same factor size).
    #[test]
    fn a_pruned_edge_whose_weight_returns_comes_back() {
        let (g, _) = synthetic::<SE2, 3>(150, 8);
        let k = g.edges.len() - 1;
        let mut off = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let r_off = optimize(&mut off, &tight(None), &mut LateAccept { k, until: 3 }).unwrap();
        assert!(r_off.iterations > 4, "{}", r_off.iterations);
        let mut on = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let rule = Prune {
            iterations: 1,
            ..Prune::on_any_size()
        };
        let r_on = optimize(&mut on, &tight(Some(rule)), &mut LateAccept { k, until: 3 }).unwrap();
        assert!(r_on.converged && r_off.converged);
        assert_eq!(r_on.pruned_peak, 1);
        assert!(r_on.reanalyses >= 2, "out and back in: {}", r_on.reanalyses);
        assert_eq!(r_on.factor_nnz, r_off.factor_nnz);
        assert_eq!(r_off.reanalyses, 0);
        let gap = largest_gap(&on.poses, &off.poses);
        assert!(gap < 1e-9, "{gap}");
    }

    /// Without refinement (an online update's rule) the steps are the pruned structure's: no
    /// conjugate-gradient round, no tightening, and the solve ends within the pull of the edges
    /// out (here 1e-9 of their information: 1e-8 m) of the refined one.
    #[test]
    fn unrefined_steps_are_the_pruned_structures() {
        let (g, _) = synthetic::<SE2, 3>(300, 8);
        let lcs = g.loop_closures();
        let weigh = |p: &mut Problem<'_, SE2, 3>| {
            for &k in lcs.iter().step_by(3) {
                p.weights[k] = 1e-9;
            }
        };
        let solve = |refine: bool| {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            weigh(&mut p);
            let rule = Prune {
                refine,
                ..Prune::on_any_size()
            };
            let r = optimize(&mut p, &tight(Some(rule)), &mut Silent).unwrap();
            (p.poses, r)
        };
        let ((refined, r1), (plain, r0)) = (solve(true), solve(false));
        assert!(r1.converged && r0.converged);
        assert!(r1.refinement_rounds > 0 && r0.refinement_rounds == 0);
        assert!(r0.pruned_peak > 0 && r0.factor_nnz == r1.factor_nnz);
        let gap = largest_gap(&refined, &plain);
        assert!(gap > 0.0 && gap < 1e-8, "{gap}");
    }

    /// Edges out of the structure that pull too much for the refinement (here: a threshold far too
    /// high, half the loop closures out at scales 0.5 to 5e-4 with 10⁴ times the odometry's
    /// information — 66 of them, pulling in more distinct directions than the refinement has
    /// rounds) come back, and only those: the ones at 1e-9 stay out, and the solve ends at the
    /// unpruned answer.
    #[test]
    fn edges_too_strong_for_the_refinement_come_back_and_only_they() {
        let (mut g, _) = synthetic::<SE2, 3>(400, 8);
        let lcs = g.loop_closures();
        for &k in lcs.iter().step_by(2) {
            g.edges[k].information *= 1e4;
        }
        let weigh = |p: &mut Problem<'_, SE2, 3>| {
            for (i, &k) in lcs.iter().enumerate() {
                p.weights[k] = if i % 2 == 0 {
                    0.5 * 10f64.powi(-((i / 2) as i32 % 4))
                } else {
                    1e-9
                };
            }
        };
        let mut off = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        weigh(&mut off);
        let mut on = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        weigh(&mut on);
        let rule = Prune {
            threshold: 0.6,
            ..Prune::on_any_size()
        };
        let r_off = optimize(&mut off, &tight(None), &mut Silent).unwrap();
        let r_on = optimize(&mut on, &tight(Some(rule)), &mut Silent).unwrap();
        assert!(r_on.converged && r_off.converged);
        assert_eq!(r_on.pruned_peak, lcs.len());
        assert!(
            r_on.reanalyses >= 1,
            "the strong ones came back: {}",
            r_on.reanalyses
        );
        assert!(r_on.hessian_nnz < r_off.hessian_nnz, "the weak ones stayed out");
        let gap = largest_gap(&on.poses, &off.poses);
        assert!(gap < 1e-9, "{gap}");
    }

    /// Loop closures out of the structure leave the factorised matrix entirely only while the
    /// edges in still tie every pose to the gauge: here a second session is joined to the first by
    /// loop closures alone (its first odometry edge removed), so with all of them out their
    /// diagonal blocks stay in (the matrix without them would be singular), with one bridge in
    /// they leave; either way the pruned solve ends at the unpruned answer.
    #[test]
    fn edges_out_leave_the_matrix_only_while_the_rest_holds_every_pose() {
        let (mut g, _) = synthetic::<SE2, 3>(60, 5);
        g.edges.remove(29); // odometry 29 → 30: poses 30.. hang on loop closures only
        let lcs = g.loop_closures();
        let bridge = *lcs
            .iter()
            .find(|&&k| g.edges[k].from >= 30 && g.edges[k].to < 30)
            .unwrap();
        for keep in [None, Some(bridge)] {
            let weigh = |p: &mut Problem<'_, SE2, 3>| {
                for &k in &lcs {
                    p.weights[k] = if Some(k) == keep { 1.0 } else { 1e-9 };
                }
            };
            let mut off = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            weigh(&mut off);
            let mut on = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            weigh(&mut on);
            let mut out = vec![false; g.edges.len()];
            for &k in lcs.iter().filter(|&&k| Some(k) != keep) {
                out[k] = true;
            }
            let asm = Assembly::new(&on, &Layout::new(&on), Some(&out)).unwrap();
            assert_eq!(asm.lift, keep.is_some(), "bridge kept: {keep:?}");
            let r_off = optimize(&mut off, &tight(None), &mut Silent).unwrap();
            let r_on = optimize(&mut on, &tight(Some(Prune::on_any_size())), &mut Silent).unwrap();
            assert!(
                r_on.converged && r_off.converged,
                "{keep:?}: {}",
                r_on.termination
            );
            assert!(r_on.pruned_peak > 0);
            let gap = largest_gap(&on.poses, &off.poses);
            assert!(gap < 1e-6, "bridge kept {keep:?}: {gap}");
        }
    }

    /// A cycle is three steps in a row each reversing the one before at about its length; an
    /// overshoot corrected once, steps that shrink as they alternate (Gauss–Newton's own
    /// convergence) or that keep one direction are not; 0 turns the watch off.
    #[test]
    fn a_cycle_is_three_reversals_of_like_steps() {
        let a = [1.0, -2.0, 0.5];
        let back = |x: &[f64; 3], scale: f64| [-x[0] * scale, -x[1] * scale, -x[2] * scale];
        let mut c = Cycle::default();
        assert!(!c.observe(&a, 3));
        assert!(!c.observe(&back(&a, 1.1), 3));
        assert!(!c.observe(&a, 3));
        assert!(c.observe(&back(&a, 0.9), 3), "the third reversal");
        // shrinking fivefold per step: converging, not cycling
        let mut c = Cycle::default();
        let mut step = a;
        for _ in 0..10 {
            assert!(!c.observe(&step, 3));
            step = back(&step, 0.2);
        }
        // one reversal between steps of one direction
        let mut c = Cycle::default();
        for s in [a, back(&a, 1.0), a, a, back(&a, 1.0), a, a] {
            assert!(!c.observe(&s, 3));
        }
        // a step mostly sideways (cosine −0.3) breaks the run
        let mut c = Cycle::default();
        for s in [a, back(&a, 1.0), a, [-1.0, 2.0, 4.0], a] {
            assert!(!c.observe(&s, 3));
        }
        let mut c = Cycle::default();
        for s in [a, back(&a, 1.0), a, back(&a, 1.0), a] {
            assert!(!c.observe(&s, 0));
        }
    }

    /// A structure whose full factorisation is estimated below [`Prune::min_flops`] is not pruned:
    /// the default rule on this small graph runs the unpruned solve bit for bit, the rule without
    /// the gate prunes the loop closures at 1e-9, and a gate just at the full structure's estimate
    /// lets it prune.
    #[test]
    fn a_structure_cheap_to_factorise_is_not_pruned() {
        let (g, _) = synthetic::<SE2, 3>(150, 8);
        let lcs = g.loop_closures();
        let solve = |prune: Option<Prune>| {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            for (i, &k) in lcs.iter().enumerate() {
                p.weights[k] = if i % 2 == 0 { 1.0 } else { 1e-9 };
            }
            let r = optimize(&mut p, &tight(prune), &mut Silent).unwrap();
            (p.poses, r)
        };
        let (poses_off, off) = solve(None);
        let (poses_gated, gated) = solve(Some(Prune::default()));
        assert!(off.factor_flops_peak < Prune::default().min_flops);
        assert_eq!((gated.reanalyses, gated.pruned_peak), (0, 0));
        assert_eq!(poses_gated, poses_off);
        assert_eq!(gated.iterations, off.iterations);
        let (poses_any, any) = solve(Some(Prune::on_any_size()));
        assert_eq!(any.pruned_peak, lcs.len() / 2);
        assert!(largest_gap(&poses_any, &poses_off) < 1e-9);
        let at = Prune {
            min_flops: off.factor_flops_peak,
            ..Prune::default()
        };
        assert_eq!(solve(Some(at)).1.pruned_peak, lcs.len() / 2);
    }

    /// A loop closure already off when the solve starts is never in the analysed structure: no
    /// re-analysis, a smaller factor, the unpruned answer.
    #[test]
    fn an_edge_off_from_the_start_is_left_out_of_the_first_analysis() {
        let (g, _) = synthetic::<SE2, 3>(150, 8);
        let k = g.edges.len() - 1;
        let mut off = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        off.weights[k] = 0.0;
        let mut on = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        on.weights[k] = 0.0;
        let r_off = optimize(&mut off, &tight(None), &mut Silent).unwrap();
        let r_on = optimize(&mut on, &tight(Some(Prune::on_any_size())), &mut Silent).unwrap();
        assert!(r_on.converged && r_off.converged);
        assert_eq!((r_on.pruned_peak, r_on.reanalyses), (1, 0));
        assert!(
            r_on.hessian_nnz < r_off.hessian_nnz,
            "{} vs {}",
            r_on.hessian_nnz,
            r_off.hessian_nnz
        );
        let gap = largest_gap(&on.poses, &off.poses);
        assert!(gap < 1e-9, "{gap}");
    }

    /// Edges still out of the structure when the solve stops stay out (every step was the full
    /// system's): the answer is the unpruned one's, from a smaller factor. With
    /// `end_on_full_structure` they are re-admitted and the iteration ends on the full structure,
    /// at the same answer; without [`Prune::final_check`] (an online session's updates) they are
    /// left out for the caller, who gets them back with `readmit_all`.
    #[test]
    fn edges_out_at_the_end_stay_out_at_the_same_answer() {
        let (g, _) = synthetic::<SE3, 6>(90, 2);
        let lcs = g.loop_closures();
        let run = |prune: Option<Prune>| {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            for &k in lcs.iter().step_by(3) {
                p.weights[k] = 1e-10;
            }
            let mut solver = Solver::new(&p).unwrap();
            let opts = Options {
                prune,
                ..Options::default()
            };
            let r = solver.optimize(&mut p, &opts, &mut Silent).unwrap();
            let back = solver.readmit_all(&p).unwrap();
            (p.poses, r, back)
        };
        let gap = |a: &[SE3], b: &[SE3]| {
            a.iter()
                .zip(b)
                .map(|(a, b)| a.between(b).log().amax())
                .fold(0.0, f64::max)
        };
        let rule = Prune::on_any_size();
        let (off, r_off, _) = run(None);
        let (on, r_on, back) = run(Some(rule));
        assert!(r_on.converged && r_off.converged);
        assert!(r_on.pruned_peak > 0 && back, "still out at the end");
        assert!(r_on.factor_nnz < r_off.factor_nnz);
        assert!(gap(&on, &off) < 1e-9, "{}", gap(&on, &off));
        let full = Prune {
            end_on_full_structure: true,
            ..rule
        };
        let (on_full, r_full, back) = run(Some(full));
        assert!(r_full.pruned_peak > 0 && !back, "re-admitted by the solve itself");
        assert_eq!(r_full.factor_nnz, r_off.factor_nnz);
        assert!(r_full.iterations > r_on.iterations);
        assert!(gap(&on_full, &off) < 1e-9, "{}", gap(&on_full, &off));
        let (_, r_deferred, back) = run(Some(Prune {
            final_check: false,
            ..full
        }));
        assert!(
            back && r_deferred.factor_nnz < r_off.factor_nnz,
            "left out for the caller"
        );
    }

    #[test]
    fn deterministic_bit_for_bit() {
        let (_, a) = converges::<SE2, 3>(Algorithm::LevenbergMarquardt);
        let (_, b) = converges::<SE2, 3>(Algorithm::LevenbergMarquardt);
        assert_eq!(a, b);
    }

    #[test]
    fn unconstrained_vertex_is_named() {
        let (mut g, _) = synthetic::<SE2, 3>(20, 1);
        g.ids.push(99);
        g.poses.push(SE2::identity());
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let err = optimize(&mut p, &Options::default(), &mut Silent)
            .unwrap_err()
            .to_string();
        assert!(err.contains("vertex 99"), "{err}");
    }

    #[test]
    fn overflowing_information_is_an_error_not_a_converged_nan() {
        // information near the largest double times a 100 m error: the cost is infinite
        let mut g = PoseGraph::<SE2, 3>::new();
        g.ids = vec![0, 1];
        g.poses = vec![SE2::identity(); 2];
        let info = Matrix::<3>::new(1e308, 5e307, 0.0, 5e307, 1e308, 0.0, 0.0, 0.0, 1.0);
        g.edges = vec![Edge::new(0, 1, SE2::new(100.0, 0.0, 0.0), info)];
        for alg in [
            Algorithm::GaussNewton,
            Algorithm::LevenbergMarquardt,
            Algorithm::Auto,
        ] {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
            let opts = Options {
                algorithm: alg,
                ..Options::default()
            };
            let err = optimize(&mut p, &opts, &mut Silent).unwrap_err().to_string();
            assert!(err.contains("not finite"), "{alg:?}: {err}");
        }
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let opts = Options {
            initial_lambda: f64::INFINITY,
            ..Options::default()
        };
        assert!(matches!(
            optimize(&mut p, &opts, &mut Silent),
            Err(Error::Parameter(_))
        ));
    }

    #[test]
    fn a_difference_factor_on_one_variable_is_refused() {
        let (g, _) = synthetic::<SE2, 3>(5, 1);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let s = p.add_scalar(1.0, (0.0, 1.0));
        p.scalar_factors.push(ScalarFactor::Difference {
            a: s,
            b: s,
            sigma: 1.0,
        });
        let err = optimize(&mut p, &Options::default(), &mut Silent)
            .unwrap_err()
            .to_string();
        assert!(err.contains("ties a variable to itself"), "{err}");
    }

    #[test]
    fn degenerate_information_is_reported_by_gauss_newton() {
        let (mut g, _) = synthetic::<SE2, 3>(5, 1);
        g.edges.truncate(4); // odometry only
        g.edges[2].information = Matrix::<3>::zeros(); // vertices 3, 4 unconstrained in value
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let opts = Options {
            algorithm: Algorithm::GaussNewton,
            ..Options::default()
        };
        let err = optimize(&mut p, &opts, &mut Silent).unwrap_err().to_string();
        assert!(err.contains("not positive definite at vertex"), "{err}");
    }
}
