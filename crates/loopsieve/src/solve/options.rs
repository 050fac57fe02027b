//! The solver's settings and what it reports: [`Algorithm`], [`Options`], [`Report`] with its
//! [`Timings`], and the [`Observer`] hooks ([`Silent`], [`Callback`]) that see every
//! [`IterationInfo`].

use super::problem::Problem;
use crate::geometry::Pose;
use crate::{Error, Result};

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
    /// Stop, not converged, after the first accepted step that leaves the cost below the
    /// initial one once this many iterations have run (0: never): an online update's budget,
    /// the rest left to the next update. Default 0.
    pub stop_after: usize,
    /// With [`Algorithm::Auto`]: consecutive Gauss–Newton steps without a new lowest cost
    /// after which Levenberg–Marquardt takes over (from the best state). Default 10.
    pub gn_grace_iterations: usize,
    /// With [`Algorithm::Auto`]: Gauss–Newton steps in a row that each nearly reverse the one
    /// before (cosine below −0.9, within a factor 2 in length) after which Levenberg–Marquardt
    /// takes over from the best state: the steps cycle between two states. 0: never. Default 3.
    pub gn_cycle_steps: usize,
    /// Loop closures whose scale has stayed negligible leave the factor's structure and are
    /// re-admitted before the solve may stop ([`Prune`]); `None`: never. Default `None` (the
    /// methods' `prune` parameter turns it on). Ignored with `fixed_iterations`.
    pub prune: Option<Prune>,
    /// The chord method near the optimum: after an accepted Gauss–Newton step that lowered the
    /// cost by no more than this fraction and was at most a tenth of the step before it, the next
    /// step reuses the last factorisation (the gradient is the new state's, the matrix the one
    /// factorised last), and so on while the steps keep lowering the cost by no more than this
    /// fraction, tenfold less and tenfold shorter each time. The fixed point is the same zero of
    /// the gradient and the stop tests are unchanged, except that a reused step that did not shrink
    /// to half the one before stops nothing (the next one factorises). Only for problems without
    /// scalar variables, with unchanged weights and structure and no edge out of it ([`Prune`]),
    /// never with `fixed_iterations` or damping. 0: every iteration factorises. Default 1e-6 (docs/conventions.md, "Solver").
    pub reuse_factorization: f64,
}

/// Structure that follows the verdicts: a loop closure whose scale `w_k · f(s_k)²` (IRLS weight,
/// DCS scale², GNC weight, max-mixtures' null component, switch value²) has been below
/// `threshold` (≤) at `iterations` consecutive linearisations becomes a candidate; when the candidates
/// number at least `growth` × the loop closures already out (and at least one), they leave the
/// structure together and the system is analysed again (ordering and symbolic factorisation)
/// without them. An edge out of the structure still adds its cost, its gradient and its diagonal
/// blocks; its couplings the structure has no slot for are applied by the conjugate-gradient
/// refinement of every step, so each step is the full system's. One whose scale rises above
/// `threshold` is re-admitted at once (and stays in), also at the final state before the solve
/// stops; [`Prune::end_on_full_structure`] re-admits all of them there instead.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prune {
    /// Scale at or below which a loop closure counts as off (dimensionless, a factor on Ω).
    /// Lowered for the rest of a solve when the edges out pull too much for the refinement of a
    /// step (the strongest come back). Default 1e-6.
    pub threshold: f64,
    /// Consecutive linearisations below `threshold` before it is a candidate. Default 1.
    pub iterations: usize,
    /// Re-analyse when the candidates number at least this fraction of the loop closures already
    /// out of the structure (and at least one). Default 0.1.
    pub growth: f64,
    /// Warm start (an online session's update from the previous estimate): a loop closure whose
    /// scale is already at or below `threshold` at the first linearisation leaves at once (its
    /// history is the previous solves'). Default false.
    pub warm: bool,
    /// Before the solve may stop, test every edge out of the structure at the final state: one
    /// whose scale has risen above `threshold` is re-admitted and the iteration goes on (the check
    /// that nothing is lost; the steps themselves are the full system's). False only for an
    /// online session's updates, whose last result re-checks. Default true.
    pub final_check: bool,
    /// Refine each step against the edges out of the structure (conjugate gradients with the
    /// pruned factor as preconditioner): the full system's step. False only for an online
    /// session's updates, whose edges out pull with at most [`Prune::threshold`] (10⁻⁴ there) of
    /// their information, so that the step is the pruned structure's, one triangular solve pair
    /// instead of tens; the session's result refines. Default true.
    pub refine: bool,
    /// Also re-admit every edge out before the solve may stop, and iterate on the full structure
    /// until the convergence test holds there (one or more factorisations with every edge's fill).
    /// Not needed for the answer — every step is already the full system's to 1e-8 of its
    /// length — and off by default; on, it reproduces the solver before that
    /// was known (tests compare the two). Default false.
    pub end_on_full_structure: bool,
    /// Prune only a structure whose factorisation, with every loop closure in, is estimated at
    /// this many operations or more (Σ_j c_j² over the factor's column counts,
    /// `SparseSystem::flops`): below, a factorisation of the full structure costs less than the
    /// re-analyses and refinement rounds pruning takes. Measured on 2 cores, prune on ÷ off:
    /// intel (1.7e6, dcs 10 % random) 2.3×, csail (1.4e6) 1.6×, smallgrid3d (7e6) 1.5×, ringcity
    /// (2.4e7) 1.05×, m3500 10 % mixed (8.5e7) 1.03×, manhattan 10 % random (1.3e8) 0.92×, 30 %
    /// mixed (3e8) 0.29×. A batch solve whose first analysis leaves loop closures already off
    /// out analyses the full structure instead when that one is below this (its estimate decides);
    /// a [`Prune::warm`] start (an online update) keeps them out: the gate does not apply there.
    /// Default 3e7.
    pub min_flops: f64,
}

impl Prune {
    /// The default rule on a structure of any size ([`Prune::min_flops`] 0): the tests' small graphs.
    #[cfg(test)]
    pub(crate) fn on_any_size() -> Prune {
        Prune {
            min_flops: 0.0,
            ..Prune::default()
        }
    }
}

impl Default for Prune {
    fn default() -> Self {
        Prune {
            threshold: 1e-6,
            iterations: 1,
            growth: 0.1,
            warm: false,
            final_check: true,
            refine: true,
            end_on_full_structure: false,
            min_flops: 3e7,
        }
    }
}

impl Options {
    /// These options with pruning's threshold raised to at least `scale`: for a method whose
    /// switched-off loop closures keep that scale (max-mixtures' null component, a stiff switch
    /// prior's equilibrium).
    pub fn with_off_scale(&self, scale: f64) -> Options {
        Options {
            prune: self.prune.map(|r| Prune {
                threshold: r.threshold.max(scale),
                ..r
            }),
            ..*self
        }
    }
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
            stop_after: 0,
            gn_grace_iterations: 10,
            gn_cycle_steps: 3,
            prune: None,
            reuse_factorization: 1e-6,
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
    /// Structure analyses after the first (pruned loop closures leaving or re-entering it).
    pub reanalyze: f64,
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
    /// Numeric factorisations performed (fewer than `iterations` when steps reused one,
    /// [`Options::reuse_factorization`]; more when LM retried a damping).
    pub factorizations: usize,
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
    /// Structure analyses after the first ([`Prune`]).
    pub reanalyses: usize,
    /// Conjugate-gradient rounds of the steps taken with edges out of the structure (each one
    /// multiply and one pair of triangular solves with the pruned factor; 0 without pruning).
    pub refinement_rounds: usize,
    /// Most loop closures out of the structure at once ([`Prune`]); 0 without pruning.
    pub pruned_peak: usize,
    /// The largest estimated operation count of a numeric factorisation in this solve
    /// ([`crate::solve::linear::SparseSystem::flops`]), and the most threads one used.
    pub factor_flops_peak: f64,
    pub factor_threads: usize,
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
