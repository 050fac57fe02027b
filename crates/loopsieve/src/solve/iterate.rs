//! Gauss–Newton and Levenberg–Marquardt on the sparse normal equations: [`optimize`], the
//! reusable [`Solver`], their iteration loop, and the state update a step makes.

use super::assembly::Assembly;
use super::linear::FactorError;
use super::options::{Algorithm, IterationInfo, Observer, Options, Report, Timings};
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

/// The best state seen by [`Algorithm::Auto`]'s Gauss–Newton phase: cost, poses, scalars.
type Best<P> = Option<(f64, Vec<P>, Vec<f64>)>;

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
    check_options(opts)?;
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
        let floor = damping_floor(asm, layout.dim);
        loop {
            let t = Instant::now();
            let fact = asm.system.factorize(lambda, floor);
            timings.factorize += t.elapsed().as_secs_f64();
            match fact {
                Ok(()) => {}
                Err(FactorError::NotPositiveDefinite { .. }) if !damped && best.is_some() => {
                    // "auto": Gauss–Newton cannot continue; damp from the best state
                    restore_best(p, &mut best);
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
            newton_step(asm, &mut delta);
            timings.solve += t.elapsed().as_secs_f64();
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
                        if cost < b.0 {
                            *b = (cost, p.poses.clone(), p.scalars.clone());
                            stale = 0;
                        } else if {
                            stale += 1;
                            stale >= opts.gn_grace_iterations
                        } || !cost.is_finite()
                        {
                            // "auto": Gauss–Newton has stopped helping; damp from the best state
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
                // "auto": no convergence test on a rising Gauss–Newton step
                let exploring = best.is_some() && decrease < 0.0;
                if !(opts.fixed_iterations || exploring) {
                    if let Some(why) = convergence(opts, cost, prev, decrease, step_norm) {
                        converged = true;
                        termination = why;
                        break 'outer;
                    }
                }
                break;
            }
            rejected += 1;
            lambda *= nu;
            nu *= 2.0;
            if lambda > MAX_LAMBDA {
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

/// Fails unless the tolerances are finite and ≥ 0 and the initial λ finite and > 0.
fn check_options(opts: &Options) -> Result<()> {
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

/// `delta = −H⁻¹ g` with the last factorisation of H.
fn newton_step(asm: &mut Assembly, delta: &mut [f64]) {
    for (d, g) in delta.iter_mut().zip(&asm.gradient) {
        *d = -g;
    }
    asm.system.solve_in_place(delta);
}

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
    // a prior ties its vertex to the world frame like an anchor
    let mut grounded = p.anchored.clone();
    for e in p.edges.iter().filter(|e| e.is_prior()) {
        grounded[e.from] = true;
    }
    for k in (0..n).filter(|&k| grounded[k]) {
        let r = find(&mut parent, k);
        anchored_root[r] = true;
    }
    for k in 0..n {
        let r = find(&mut parent, k);
        if !anchored_root[r] {
            return Err(Error::Singular(format!(
                "vertex {} is not connected to an anchored vertex (or one with a prior) by any chain of \
                 edges: its pose is unconstrained",
                p.ids[k]
            )));
        }
    }
    Ok(())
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
    asm.system.isolate(&held);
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
