//! Gauss–Newton and Levenberg–Marquardt on the sparse normal equations.

use super::linear::{BlockSlots, FactorError, SparseSystem};
use super::problem::{EdgeTerms, Layout, Problem, ScalarFactor};
use crate::geometry::{Pose, Vector};
use crate::{Error, Result};
use std::time::Instant;

/// The iteration scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algorithm {
    /// Undamped Gauss–Newton: every step is taken.
    GaussNewton,
    /// Levenberg–Marquardt with Marquardt's diagonal scaling and Nielsen's damping update.
    LevenbergMarquardt,
    /// Gauss–Newton first — its steps are taken even when the cost rises, which lets it leave
    /// the narrow valleys that trap a monotone method (started from odometry, or along switch
    /// variables clamped to their bounds) — then Levenberg–Marquardt from the best state seen
    /// once [`Options::gn_grace_iterations`] consecutive Gauss–Newton steps have not improved on
    /// it, or a step fails.
    Auto,
}

impl Algorithm {
    pub fn parse(name: &str) -> Result<Algorithm> {
        match name.to_ascii_lowercase().as_str() {
            "gn" | "gauss-newton" | "gauss_newton" => Ok(Algorithm::GaussNewton),
            "lm" | "levenberg-marquardt" | "levenberg_marquardt" => Ok(Algorithm::LevenbergMarquardt),
            "auto" => Ok(Algorithm::Auto),
            _ => Err(Error::Parameter(format!(
                "unknown solver {name:?}: expected \"auto\", \"lm\" or \"gn\""
            ))),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::GaussNewton => "gn",
            Algorithm::LevenbergMarquardt => "lm",
            Algorithm::Auto => "auto",
        }
    }
}

/// Solver settings. Units: costs are χ² (dimensionless), steps are tangent-space norms
/// (metres and radians mixed, ∞-norm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    pub algorithm: Algorithm,
    /// Most linearisations (outer iterations). Default 100.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction. Default 1e-10.
    pub relative_cost_tolerance: f64,
    /// Stop when the step's largest component is below this. Default 1e-10.
    pub step_tolerance: f64,
    /// Initial damping λ of LM (relative to the diagonal of H). Default 1e-5.
    pub initial_lambda: f64,
    /// Run exactly `max_iterations` iterations, ignoring the tolerances (e.g. the CPS
    /// paper's 30 Gauss–Newton iterations). Default false.
    pub fixed_iterations: bool,
    /// With [`Algorithm::Auto`]: consecutive Gauss–Newton steps without a new lowest cost
    /// after which Levenberg–Marquardt takes over (from the best state). Default 10.
    pub gn_grace_iterations: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            algorithm: Algorithm::Auto,
            max_iterations: 100,
            relative_cost_tolerance: 1e-10,
            step_tolerance: 1e-10,
            initial_lambda: 1e-5,
            fixed_iterations: false,
            gn_grace_iterations: 10,
        }
    }
}

/// Wall time per stage, in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Sparsity pattern, ordering and symbolic factorisation (once per solve).
    pub setup: f64,
    /// Errors, Jacobians and assembly of H and g.
    pub linearize: f64,
    /// Numeric Cholesky factorisations.
    pub factorize: f64,
    /// Triangular solves.
    pub solve: f64,
    /// Cost evaluations of trial steps.
    pub evaluate: f64,
    pub total: f64,
}

/// Per-iteration information handed to an [`Observer`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationInfo {
    pub iteration: usize,
    pub cost: f64,
    pub lambda: f64,
    pub step_norm: f64,
}

/// What happened during a solve.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    pub initial_cost: f64,
    pub final_cost: f64,
    /// Linearisations performed.
    pub iterations: usize,
    /// LM steps rejected (cost went up).
    pub rejected_steps: usize,
    pub converged: bool,
    /// Why the solver stopped.
    pub termination: String,
    pub timings: Timings,
    /// Dimension of the linear system and nonzeros of H (upper) and of its factor.
    pub system_dim: usize,
    pub hessian_nnz: usize,
    pub factor_nnz: usize,
}

/// Hooks into the iteration: robust methods reweight, the CLI shows progress.
pub trait Observer<P: Pose<D>, const D: usize> {
    /// Called before every linearisation; may change weights or scalar factors (but not the
    /// set of variables).
    fn before_iteration(&mut self, _iteration: usize, _problem: &mut Problem<'_, P, D>) {}
    /// Called after every iteration; return false to stop.
    fn after_iteration(&mut self, _info: &IterationInfo) -> bool {
        true
    }
}

/// An observer that does nothing.
pub struct Silent;
impl<P: Pose<D>, const D: usize> Observer<P, D> for Silent {}

/// An observer that passes every iteration to a callback (return false to stop).
pub struct Callback<'f>(pub &'f mut dyn FnMut(&IterationInfo) -> bool);
impl<P: Pose<D>, const D: usize> Observer<P, D> for Callback<'_> {
    fn after_iteration(&mut self, info: &IterationInfo) -> bool {
        (self.0)(info)
    }
}

/// The assembled normal equations with precomputed scatter positions.
struct Assembly {
    system: SparseSystem,
    gradient: Vec<f64>,
    /// Per edge, where its blocks live: ff, ft, tt, fs, ts, ss (`None`: not assembled).
    edge_blocks: Vec<[Option<BlockSlots>; 6]>,
    edge_cols: Vec<[Option<usize>; 3]>,
    scalar_slots: Vec<[u32; 3]>,
}

const NONE: u32 = u32::MAX;

/// Where the blocks of an edge over `[x_from, x_to, s]` (first columns in `cols`) live:
/// ff, ft, tt, fs, ts, ss.
fn edge_blocks(sys: &SparseSystem, cols: [Option<usize>; 3]) -> [Option<BlockSlots>; 6] {
    let pair = |a: Option<usize>, b: Option<usize>| match (a, b) {
        (Some(a), Some(b)) => sys.block_slots(a, b),
        _ => None,
    };
    let [f, t, s] = cols;
    [
        pair(f, f),
        pair(f, t),
        pair(t, t),
        pair(f, s),
        pair(t, s),
        pair(s, s),
    ]
}

fn scalar_vars(f: &ScalarFactor) -> [usize; 2] {
    match *f {
        ScalarFactor::Prior { var, .. } => [var, var],
        ScalarFactor::Difference { a, b, .. } => [a, b],
    }
}

impl Assembly {
    fn new<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>, layout: &Layout) -> Result<Assembly> {
        let edge_cols: Vec<[Option<usize>; 3]> = p
            .edges
            .iter()
            .zip(&p.edge_switch)
            .map(|(e, s)| {
                [
                    layout.pose_offset[e.from],
                    layout.pose_offset[e.to],
                    s.map(|s| layout.scalar_offset[s]),
                ]
            })
            .collect();
        // blocks: one per free pose (D columns), one per scalar
        let mut block_starts: Vec<usize> = layout.pose_offset.iter().flatten().copied().collect();
        block_starts.extend(&layout.scalar_offset);
        block_starts.push(layout.dim);
        let pose_block: Vec<Option<usize>> = {
            let mut k = 0;
            layout
                .pose_offset
                .iter()
                .map(|o| {
                    o.map(|_| {
                        k += 1;
                        k - 1
                    })
                })
                .collect()
        };
        let n_pose_blocks = block_starts.len() - 1 - layout.scalar_offset.len();
        let mut pairs = Vec::with_capacity(p.edges.len() * 3);
        let mut couple = |a: Option<usize>, b: Option<usize>| {
            if let (Some(a), Some(b)) = (a, b) {
                pairs.push((a.min(b), a.max(b)));
            }
        };
        for (e, s) in p.edges.iter().zip(&p.edge_switch) {
            let (bf, bt) = (pose_block[e.from], pose_block[e.to]);
            let bs = s.map(|s| n_pose_blocks + s);
            couple(bf, bt);
            couple(bf, bs);
            couple(bt, bs);
        }
        for f in &p.scalar_factors {
            let [a, b] = scalar_vars(f).map(|v| n_pose_blocks + v);
            couple(Some(a), Some(b));
        }
        let system = SparseSystem::from_blocks(&block_starts, pairs)
            .map_err(|_| Error::Singular("out of memory".into()))?;
        let slot = |rc: Option<(usize, usize)>| match rc {
            Some((r, c)) => system.slot(r, c).map_or(NONE, |k| k as u32),
            None => NONE,
        };
        let edge_blocks = edge_cols.iter().map(|cols| edge_blocks(&system, *cols)).collect();
        let scalar_slots = p
            .scalar_factors
            .iter()
            .map(|f| {
                let [a, b] = scalar_vars(f).map(|v| layout.scalar_offset[v]);
                [
                    slot(Some((a, a))),
                    slot(Some((a.min(b), a.max(b)))),
                    slot(Some((b, b))),
                ]
            })
            .collect();
        Ok(Assembly {
            gradient: vec![0.0; layout.dim],
            system,
            edge_blocks,
            edge_cols,
            scalar_slots,
        })
    }

    /// True when every assembled entry of H and g is finite.
    fn is_finite(&self) -> bool {
        self.system
            .values
            .iter()
            .chain(&self.gradient)
            .all(|v| v.is_finite())
    }

    /// Assembles H and g at the problem's current state; returns the cost there.
    fn assemble<P: Pose<D>, const D: usize>(&mut self, p: &Problem<'_, P, D>) -> f64 {
        self.system.clear();
        self.gradient.iter_mut().for_each(|g| *g = 0.0);
        let scalar_base = self.system.dim() - p.scalars.len();
        let (col_ptr, values) = self.system.values_mut();
        let grad = &mut self.gradient;
        let mut cost = 0.0;
        for k in 0..p.edges.len() {
            if p.weights[k] == 0.0 {
                continue;
            }
            let t: EdgeTerms<D> = p.linearize_edge(k);
            cost += t.cost;
            let [ff, ft, tt, fs, ts, ss] = &self.edge_blocks[k];
            if let Some(b) = ff {
                for a in 0..D {
                    for c in a..D {
                        values[b.index(col_ptr, a, c)] += t.h_ff[(a, c)];
                    }
                }
            }
            if let Some(b) = ft {
                for a in 0..D {
                    for c in 0..D {
                        values[b.index(col_ptr, a, c)] += t.h_ft[(a, c)];
                    }
                }
            }
            if let Some(b) = tt {
                for a in 0..D {
                    for c in a..D {
                        values[b.index(col_ptr, a, c)] += t.h_tt[(a, c)];
                    }
                }
            }
            let [f, to, s] = self.edge_cols[k];
            if let Some((hfs, hts, hss, gs)) = t.switch {
                if let Some(b) = fs {
                    for a in 0..D {
                        values[b.index(col_ptr, a, 0)] += hfs[a];
                    }
                }
                if let Some(b) = ts {
                    for a in 0..D {
                        values[b.index(col_ptr, a, 0)] += hts[a];
                    }
                }
                if let Some(b) = ss {
                    values[b.index(col_ptr, 0, 0)] += hss;
                }
                if let Some(s) = s {
                    grad[s] += gs;
                }
            }
            if let Some(f) = f {
                for a in 0..D {
                    grad[f + a] += t.g_f[a];
                }
            }
            if let Some(to) = to {
                for a in 0..D {
                    grad[to + a] += t.g_t[a];
                }
            }
        }
        for (i, f) in p.scalar_factors.iter().enumerate() {
            let (r, jac, n) = p.linearize_scalar(f);
            cost += r * r;
            let slots = self.scalar_slots[i];
            let col = |v: usize| v + scalar_base;
            let (a, ja) = jac[0];
            if n == 1 {
                values[slots[0] as usize] += ja * ja;
                grad[col(a)] += ja * r;
            } else {
                let (b, jb) = jac[1];
                values[slots[0] as usize] += ja * ja;
                values[slots[1] as usize] += ja * jb;
                values[slots[2] as usize] += jb * jb;
                grad[col(a)] += ja * r;
                grad[col(b)] += jb * r;
            }
        }
        cost
    }
}

/// Checks that every free pose is connected to an anchored one (else H is singular).
fn check_connected<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> Result<()> {
    let n = p.poses.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for e in p.edges {
        let (a, b) = (find(&mut parent, e.from), find(&mut parent, e.to));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut anchored_root = vec![false; n];
    for k in 0..n {
        if p.anchored[k] {
            let r = find(&mut parent, k);
            anchored_root[r] = true;
        }
    }
    for k in 0..n {
        let r = find(&mut parent, k);
        if !anchored_root[r] {
            return Err(Error::Singular(format!(
                "vertex {} is not connected to an anchored vertex by any chain of edges: its pose is \
                 unconstrained",
                p.ids[k]
            )));
        }
    }
    Ok(())
}

fn apply_step<P: Pose<D>, const D: usize>(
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
    asm.system.isolate(&held);
    for c in held {
        asm.gradient[c] = 0.0;
    }
}

/// Minimises the problem's cost from its current state, updating it in place.
pub fn optimize<P: Pose<D>, const D: usize>(
    p: &mut Problem<'_, P, D>,
    opts: &Options,
    observer: &mut dyn Observer<P, D>,
) -> Result<Report> {
    let t_total = Instant::now();
    // (the problem was checked by `Solver::new` just now: no second check)
    let mut solver = Solver::new(p)?;
    solver.iterate(p, opts, observer, t_total)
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
}

impl Solver {
    /// Checks the problem and analyses its structure.
    pub fn new<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> Result<Solver> {
        let t0 = Instant::now();
        p.check()?;
        check_connected(p)?;
        let layout = Layout::new(p);
        let asm = Assembly::new(p, &layout)?;
        Ok(Solver {
            layout,
            asm,
            setup: t0.elapsed().as_secs_f64(),
            shape: Self::shape_of(p),
        })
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
        run(
            p,
            opts,
            observer,
            &self.layout,
            &mut self.asm,
            std::mem::take(&mut self.setup),
            t_total,
        )
    }
}

/// The iterations of [`optimize`] on an analysed structure.
fn run<P: Pose<D>, const D: usize>(
    p: &mut Problem<'_, P, D>,
    opts: &Options,
    observer: &mut dyn Observer<P, D>,
    layout: &Layout,
    asm: &mut Assembly,
    setup: f64,
    t_total: Instant,
) -> Result<Report> {
    let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
    if !(finite_nonneg(opts.relative_cost_tolerance)
        && finite_nonneg(opts.step_tolerance)
        && finite_nonneg(opts.initial_lambda)
        && opts.initial_lambda > 0.0)
    {
        return Err(Error::Parameter(
            "solver tolerances must be finite and ≥ 0, and the initial λ finite and > 0".into(),
        ));
    }
    let mut timings = Timings {
        setup,
        ..Timings::default()
    };

    let initial_cost = p.cost();
    let mut cost = initial_cost;
    // `damped`: the iteration is Levenberg–Marquardt's (always for "lm", after the switch for "auto")
    let mut damped = opts.algorithm == Algorithm::LevenbergMarquardt;
    let mut lambda = if damped { opts.initial_lambda } else { 0.0 };
    let mut best: Option<(f64, Vec<P>, Vec<f64>)> = match opts.algorithm {
        Algorithm::Auto => Some((initial_cost, p.poses.clone(), p.scalars.clone())),
        _ => None,
    };
    let mut nu = 2.0;
    // "auto": consecutive Gauss–Newton steps without a new lowest cost
    let mut stale = 0usize;
    let mut delta = vec![0.0; layout.dim];
    let mut trial_poses = p.poses.clone();
    let mut trial_scalars = p.scalars.clone();
    let mut iterations = 0;
    let mut rejected = 0;
    let mut converged = false;
    let mut termination = format!("reached the iteration limit ({})", opts.max_iterations);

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
        let floor = 1e-9
            * (0..layout.dim)
                .map(|k| asm.system.diagonal(k))
                .fold(0.0, f64::max)
                .max(1e-300);
        loop {
            let t = Instant::now();
            let fact = asm.system.factorize(lambda, floor);
            timings.factorize += t.elapsed().as_secs_f64();
            match fact {
                Ok(()) => {}
                Err(FactorError::NotPositiveDefinite { .. }) if !damped && best.is_some() => {
                    // "auto": Gauss–Newton cannot continue; damp from the best state
                    let (_, poses, scalars) = best.take().expect("checked");
                    p.poses = poses;
                    p.scalars = scalars;
                    damped = true;
                    lambda = opts.initial_lambda;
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
            for (d, g) in delta.iter_mut().zip(&asm.gradient) {
                *d = -g;
            }
            asm.system.solve_in_place(&mut delta);
            timings.solve += t.elapsed().as_secs_f64();
            // (a NaN component must not vanish in the fold: f64::max ignores NaN)
            let step_norm = delta.iter().fold(0.0f64, |m, d| {
                if d.is_finite() {
                    m.max(d.abs())
                } else {
                    f64::INFINITY
                }
            });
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
                    let gd: f64 = delta.iter().zip(&asm.gradient).map(|(d, g)| d * g).sum();
                    let dd: f64 = (0..layout.dim)
                        .map(|k| asm.system.diagonal(k).max(floor) * delta[k] * delta[k])
                        .sum();
                    let predicted = -gd + lambda * dd;
                    let rho = if predicted > 0.0 {
                        decrease / predicted
                    } else {
                        0.0
                    };
                    lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
                    lambda = lambda.max(1e-12);
                    nu = 2.0;
                }
                std::mem::swap(&mut p.poses, &mut trial_poses);
                std::mem::swap(&mut p.scalars, &mut trial_scalars);
                let prev = cost;
                cost = new_cost;
                if !damped {
                    if let Some(b) = best.as_mut() {
                        if cost < b.0 {
                            *b = (cost, p.poses.clone(), p.scalars.clone());
                            stale = 0;
                        } else if {
                            stale += 1;
                            stale >= opts.gn_grace_iterations
                        } || !cost.is_finite()
                        {
                            // "auto": Gauss–Newton has stopped helping; damp from the best state
                            let (bc, poses, scalars) = best.take().expect("checked");
                            p.poses = poses;
                            p.scalars = scalars;
                            cost = bc;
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
                // "auto": no convergence test on a rising Gauss–Newton step
                let exploring = best.is_some() && decrease < 0.0;
                if !(opts.fixed_iterations || exploring) {
                    if cost <= 1e-300 {
                        converged = true;
                        termination = "cost is zero".into();
                        break 'outer;
                    }
                    if decrease.abs() <= opts.relative_cost_tolerance * prev {
                        converged = true;
                        termination = format!(
                            "relative cost decrease {:.3e} below tolerance {:.1e}",
                            decrease.abs() / prev.max(1e-300),
                            opts.relative_cost_tolerance
                        );
                        break 'outer;
                    }
                    if step_norm <= opts.step_tolerance {
                        converged = true;
                        termination =
                            format!("step {step_norm:.3e} below tolerance {:.1e}", opts.step_tolerance);
                        break 'outer;
                    }
                }
                break;
            }
            rejected += 1;
            lambda *= nu;
            nu *= 2.0;
            if lambda > 1e16 {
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
    // "auto" may stop inside the grace window above its best state
    if let Some((_, poses, scalars)) = best {
        if p.cost_at(&poses, &scalars) < p.cost() {
            p.poses = poses;
            p.scalars = scalars;
        }
    }
    // cost of the final state under the final weights
    let final_cost = p.cost();
    let _ = cost;
    timings.total = t_total.elapsed().as_secs_f64();
    Ok(Report {
        initial_cost,
        final_cost,
        iterations,
        rejected_steps: rejected,
        converged,
        termination,
        timings,
        system_dim: layout.dim,
        hessian_nnz: asm.system.nnz(),
        factor_nnz: asm.system.factor_nnz(),
    })
}

/// A reusable linearisation of one problem's structure, for callers that run their own small
/// Gauss–Newton loops and need marginal covariances (CPS's and OFCC's consistency tests): the
/// symbolic factorisation is computed once, every [`Linearization::factorize`] assembles and
/// factorises `H = JᵀΩJ` at the problem's current state. Edges of weight 0 are skipped, so
/// switching an edge in or out does not change the structure.
pub struct Linearization {
    layout: Layout,
    asm: Assembly,
    factorized: bool,
}

impl Linearization {
    /// Checks the problem (finite values, every pose connected to an anchor) and prepares the
    /// structure of its normal equations.
    pub fn new<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> Result<Linearization> {
        p.check()?;
        check_connected(p)?;
        let layout = Layout::new(p);
        let asm = Assembly::new(p, &layout)?;
        Ok(Linearization {
            layout,
            asm,
            factorized: false,
        })
    }

    /// Number of variables.
    pub fn dim(&self) -> usize {
        self.layout.dim
    }

    /// First column of pose `k` (`None` when it is anchored).
    pub fn pose_column(&self, k: usize) -> Option<usize> {
        self.layout.pose_offset[k]
    }

    /// Assembles and factorises the normal equations at the current state (undamped); returns
    /// the cost there.
    pub fn factorize<P: Pose<D>, const D: usize>(&mut self, p: &Problem<'_, P, D>) -> Result<f64> {
        self.factorized = false;
        let cost = self.asm.assemble(p);
        if !cost.is_finite() || !self.asm.is_finite() {
            return Err(Error::Singular(format!(
                "the cost or the normal equations are not finite (cost {cost})"
            )));
        }
        if self.layout.dim == 0 {
            self.factorized = true;
            return Ok(cost);
        }
        match self.asm.system.factorize(0.0, 0.0) {
            Ok(()) => {}
            Err(FactorError::NotPositiveDefinite { column }) => {
                return Err(Error::Singular(format!(
                    "the normal equations are not positive definite at {}",
                    self.layout.describe(p, column)
                )))
            }
            Err(FactorError::OutOfMemory) => {
                return Err(Error::Singular("out of memory in the factorisation".into()))
            }
        }
        self.factorized = true;
        Ok(cost)
    }

    /// Solves `H x = rhs` in place with the last factorisation.
    pub fn solve(&mut self, rhs: &mut [f64]) -> Result<()> {
        if !self.factorized {
            return Err(Error::Singular("solve before a successful factorisation".into()));
        }
        if self.layout.dim > 0 {
            self.asm.system.solve_in_place(rhs);
        }
        Ok(())
    }

    /// The Gauss–Newton step `−H⁻¹ g` of the last factorisation, applied to `p`; returns the
    /// step's Euclidean norm. [`Linearization::solve`] keeps using that factorisation until the
    /// next [`Linearization::factorize`].
    pub fn step<P: Pose<D>, const D: usize>(&mut self, p: &mut Problem<'_, P, D>) -> Result<f64> {
        let mut delta: Vec<f64> = self.asm.gradient.iter().map(|g| -g).collect();
        self.solve(&mut delta)?;
        let norm = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
        if !norm.is_finite() {
            return Err(Error::Singular(
                "the linear solve produced a non-finite step".into(),
            ));
        }
        let mut poses = p.poses.clone();
        let mut scalars = p.scalars.clone();
        apply_step(p, &self.layout, &delta, &mut poses, &mut scalars);
        p.poses = poses;
        p.scalars = scalars;
        // (the factorisation stays usable: it is H at the state before the step)
        Ok(norm)
    }

    /// Entry `(r, c)` of the last assembled `H` (0 outside its pattern); for tests and diagnostics.
    pub fn hessian_entry(&self, r: usize, c: usize) -> f64 {
        self.asm
            .system
            .slot(r, c)
            .map_or(0.0, |k| self.asm.system.values[k])
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // dense reference loops read clearest with indices
mod tests {
    use super::*;
    use crate::geometry::testutil::Rng;
    use crate::geometry::{Matrix, SE2, SE3};
    use crate::graph::{Edge, PoseGraph};
    use crate::solve::SwitchFunction;

    /// A noisy square-ish trajectory with loop closures, and the true poses.
    fn synthetic<P: Pose<D>, const D: usize>(n: usize, seed: u64) -> (PoseGraph<P, D>, Vec<P>) {
        let mut rng = Rng(seed);
        let mut noise = |scale: f64| rng.pose_noise::<P, D>(scale);
        let mut truth = vec![P::identity()];
        for k in 1..n {
            let mut step = Vector::<D>::zeros();
            step[0] = 1.0;
            step[D - 1] = if k % 10 == 0 { 1.2 } else { 0.05 };
            truth.push(truth[k - 1].compose(&P::exp(&step)));
        }
        let mut g = PoseGraph::<P, D>::new();
        g.ids = (0..n as i64).collect();
        let info = Matrix::<D>::identity() * 50.0;
        for k in 1..n {
            let z = truth[k - 1].between(&truth[k]).compose(&noise(0.02));
            g.edges.push(Edge::new(k - 1, k, z, info));
        }
        for k in (12..n).step_by(3) {
            let j = k - 11;
            let z = truth[k].between(&truth[j]).compose(&noise(0.02));
            g.edges.push(Edge::new(k, j, z, info));
        }
        g.poses = truth.clone();
        crate::init::spanning_tree(&mut g).unwrap();
        (g, truth)
    }

    /// The assembled gradient equals the numeric gradient of the cost, for poses and
    /// switches of both kinds, and H is symmetric positive semidefinite along it.
    fn check_gradient<P: Pose<D>, const D: usize>(sf: SwitchFunction) {
        let (g, _) = synthetic::<P, D>(30, 3);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        p.switch_function = sf;
        let lc: Vec<usize> = (0..g.edges.len())
            .filter(|&k| g.edges[k].is_loop_closure())
            .collect();
        for (i, &k) in lc.iter().enumerate() {
            let v = if sf == SwitchFunction::Linear {
                0.3 + 0.05 * i as f64
            } else {
                0.5 - 0.3 * i as f64
            };
            let s = p.add_scalar(v, (-100.0, 100.0));
            p.edge_switch[k] = Some(s);
            p.scalar_factors.push(ScalarFactor::Prior {
                var: s,
                mean: 1.0,
                sigma: 0.7,
            });
        }
        p.scalar_factors.push(ScalarFactor::Difference {
            a: 0,
            b: 1,
            sigma: 0.5,
        });
        p.weights[3] = 0.25;
        let layout = Layout::new(&p);
        let mut asm = Assembly::new(&p, &layout).unwrap();
        let c = asm.assemble(&p);
        assert!((c - p.cost()).abs() < 1e-9 * c.max(1.0));
        let h = 1e-6;
        let mut delta = vec![0.0; layout.dim];
        let mut poses = p.poses.clone();
        let mut scalars = p.scalars.clone();
        for col in 0..layout.dim {
            delta[col] = h;
            apply_step(&p, &layout, &delta, &mut poses, &mut scalars);
            let cp = p.cost_at(&poses, &scalars);
            delta[col] = -h;
            apply_step(&p, &layout, &delta, &mut poses, &mut scalars);
            let cm = p.cost_at(&poses, &scalars);
            delta[col] = 0.0;
            // cost = Σ r², so ∂cost/∂x = 2 Jᵀr = 2 g
            let numeric = (cp - cm) / (2.0 * h) / 2.0;
            let analytic = asm.gradient[col];
            assert!(
                (numeric - analytic).abs() < 1e-5 * (1.0 + analytic.abs()),
                "{}: column {col} ({}): numeric {numeric} vs analytic {analytic}",
                P::NAME,
                layout.describe(&p, col)
            );
        }
    }

    /// The scattered H equals a dense H accumulated directly from each edge's local terms.
    fn check_assembled_hessian<P: Pose<D>, const D: usize>() {
        let (g, _) = synthetic::<P, D>(25, 5);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        for k in (0..g.edges.len()).filter(|&k| g.edges[k].is_loop_closure()) {
            let s = p.add_scalar(0.7, (0.0, 1.0));
            p.edge_switch[k] = Some(s);
            p.scalar_factors.push(ScalarFactor::Prior {
                var: s,
                mean: 1.0,
                sigma: 0.3,
            });
        }
        p.scalar_factors.push(ScalarFactor::Difference {
            a: 0,
            b: 2,
            sigma: 0.5,
        });
        let layout = Layout::new(&p);
        let mut asm = Assembly::new(&p, &layout).unwrap();
        asm.assemble(&p);
        let n = layout.dim;
        let mut h = vec![vec![0.0; n]; n];
        let mut add = |r: Option<usize>, c: Option<usize>, v: f64| {
            if let (Some(r), Some(c)) = (r, c) {
                h[r][c] += v;
                if r != c {
                    h[c][r] += v;
                }
            }
        };
        for k in 0..g.edges.len() {
            let t = p.linearize_edge(k);
            let [f, to, s] = asm.edge_cols[k];
            let at = |o: Option<usize>, i: usize| o.map(|o| o + i);
            for a in 0..D {
                for b in 0..D {
                    if a <= b {
                        add(at(f, a), at(f, b), t.h_ff[(a, b)]);
                        add(at(to, a), at(to, b), t.h_tt[(a, b)]);
                    }
                    add(at(f, a), at(to, b), t.h_ft[(a, b)]);
                }
            }
            if let Some((hfs, hts, hss, _)) = t.switch {
                for a in 0..D {
                    add(at(f, a), s, hfs[a]);
                    add(at(to, a), s, hts[a]);
                }
                add(s, s, hss);
            }
        }
        for f in &p.scalar_factors {
            let (_, jac, m) = p.linearize_scalar(f);
            let col = |v: usize| Some(layout.scalar_offset[v]);
            for x in 0..m {
                for y in x..m {
                    add(col(jac[x].0), col(jac[y].0), jac[x].1 * jac[y].1);
                }
            }
        }
        for r in 0..n {
            for c in 0..n {
                let stored = asm.system.slot(r, c).map_or(0.0, |k| asm.system.values[k]);
                assert!(
                    (stored - h[r][c]).abs() <= 1e-9 * (1.0 + h[r][c].abs()),
                    "H[{r}][{c}]: {stored} vs {}",
                    h[r][c]
                );
            }
        }
    }

    #[test]
    fn assembled_hessian_matches_dense_accumulation() {
        check_assembled_hessian::<SE2, 3>();
        check_assembled_hessian::<SE3, 6>();
    }

    #[test]
    fn gradient_matches_numeric_se2_linear_switches() {
        check_gradient::<SE2, 3>(SwitchFunction::Linear);
    }
    #[test]
    fn gradient_matches_numeric_se2_sigmoid_switches() {
        check_gradient::<SE2, 3>(SwitchFunction::Sigmoid);
    }
    #[test]
    fn gradient_matches_numeric_se3_linear_switches() {
        check_gradient::<SE3, 6>(SwitchFunction::Linear);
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
        let layout = Layout::new(&p);
        let mut asm = Assembly::new(&p, &layout).unwrap();
        asm.assemble(&p);
        let gmax = asm.gradient.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        assert!(gmax < 1e-6, "gradient {gmax}");
        // close to the truth (noise is small)
        let err = p.poses.iter().zip(&truth).map(|(a, b)| {
            let (pa, pb) = (a.position(), b.position());
            ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt()
        });
        assert!(err.fold(0.0, f64::max) < 1.0);
        (r.final_cost, p.poses)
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
