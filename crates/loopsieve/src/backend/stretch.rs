//! Step stretching for solves that converge linearly: iteratively reweighted least squares (the
//! weights follow the poses one step behind) and switchable constraints (a large-residual problem,
//! where Gauss–Newton's Hessian misses the switch–residual coupling). In that regime successive
//! steps settle on one direction and shrink by a constant factor λ, so the fixed point lies about
//! 1/(1 − λ) steps ahead. When the last step lowered the method's objective and was nearly
//! parallel to the one before and at least half as long, it is stretched along each pose's
//! geodesic (and each scalar's line, within its bounds) by 2, 4, … up to 16 ×, as long as the
//! objective keeps falling. A stretch is only ever taken to a lower objective; the fixed point
//! is the same.

use crate::geometry::{Pose, Vector};
use crate::solve::{alignment, Problem};

/// The most the last step is stretched by.
const MAX_STRETCH: f64 = 16.0;

/// The state the stretching keeps between iterations.
pub(crate) struct Stretch<P> {
    /// The state the last step started from and the objective there.
    last: Option<(Vec<P>, Vec<f64>, f64)>,
    /// The step before the last, flattened.
    previous_step: Vec<f64>,
    /// Stretches taken.
    pub taken: usize,
}

/// The slow linear regime: the step `now` is nearly parallel to the one before (cosine > 0.9) and
/// at least half as long (Gauss–Newton's own quadratic convergence shrinks steps much faster and
/// is left alone).
fn slow_and_parallel(now: &[f64], before: &[f64]) -> bool {
    alignment(now, before).is_some_and(|(cosine, ratio)| cosine > 0.9 && ratio >= 0.25)
}

impl<P> Stretch<P> {
    pub fn new() -> Stretch<P> {
        Stretch {
            last: None,
            previous_step: Vec::new(),
            taken: 0,
        }
    }

    /// Drops the remembered steps (the next step is not stretched).
    pub fn forget(&mut self) {
        self.last = None;
        self.previous_step.clear();
    }

    /// Called before each linearisation: stretches the step that led to the problem's state when
    /// that pays (see the module), then remembers the state the next step starts from.
    /// `objective(problem, poses, scalars)` is the method's objective (∞ when not finite).
    pub fn apply<const D: usize>(
        &mut self,
        problem: &mut Problem<'_, P, D>,
        objective: impl Fn(&Problem<'_, P, D>, &[P], &[f64]) -> f64,
    ) where
        P: Pose<D>,
    {
        let f_now = objective(problem, &problem.poses, &problem.scalars);
        if let Some((poses_from, scalars_from, f_from)) = self.last.take() {
            let steps: Vec<Vector<D>> = poses_from
                .iter()
                .zip(&problem.poses)
                .map(|(a, b)| a.between(b).log())
                .collect();
            let scalar_steps: Vec<f64> = scalars_from
                .iter()
                .zip(&problem.scalars)
                .map(|(a, b)| b - a)
                .collect();
            let flat: Vec<f64> = steps
                .iter()
                .flat_map(|d| d.iter().copied())
                .chain(scalar_steps.iter().copied())
                .collect();
            let settled = slow_and_parallel(&flat, &self.previous_step);
            self.previous_step = flat;
            if f_now < f_from && settled {
                let mut best: Option<(Vec<P>, Vec<f64>, f64)> = None;
                let mut stretch = 2.0;
                while stretch <= MAX_STRETCH {
                    let t = stretch - 1.0;
                    let poses: Vec<P> = problem
                        .poses
                        .iter()
                        .zip(&steps)
                        .zip(&problem.anchored)
                        .map(|((x, d), &fixed)| if fixed { *x } else { x.compose(&P::exp(&(d * t))) })
                        .collect();
                    let scalars: Vec<f64> = problem
                        .scalars
                        .iter()
                        .zip(&scalar_steps)
                        .zip(&problem.scalar_bounds)
                        .map(|((s, d), &(lo, hi))| (s + t * d).clamp(lo, hi))
                        .collect();
                    let f = objective(problem, &poses, &scalars);
                    let bar = best.as_ref().map_or(f_now, |b| b.2);
                    if f.is_nan() || f >= bar {
                        break;
                    }
                    best = Some((poses, scalars, f));
                    stretch *= 2.0;
                }
                if let Some((poses, scalars, f)) = best {
                    problem.poses = poses;
                    problem.scalars = scalars;
                    self.taken += 1;
                    self.last = Some((problem.poses.clone(), problem.scalars.clone(), f));
                    return;
                }
            }
        }
        self.last = Some((problem.poses.clone(), problem.scalars.clone(), f_now));
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::square;
    use super::*;
    use crate::geometry::SE2;

    fn objective(_: &Problem<'_, SE2, 3>, _: &[SE2], scalars: &[f64]) -> f64 {
        (scalars[0] - 5.0).powi(2)
    }

    #[test]
    fn stretches_a_settled_step_to_the_lowest_objective_on_the_way_and_never_uphill() {
        let (g, _) = square::<SE2, 3>(0.0, 1);
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        let s = p.add_scalar(0.0, (0.0, 10.0));
        let mut st = Stretch::new();
        st.apply(&mut p, objective); // remembers s = 0
        p.scalars[s] = 1.0;
        st.apply(&mut p, objective); // one step: no direction to compare with yet
        assert_eq!((p.scalars[s], st.taken), (1.0, 0));
        p.scalars[s] = 2.0;
        st.apply(&mut p, objective); // settled: ×2 → 3, ×4 → 5 (the minimum), ×8 → 9 is uphill
        assert_eq!((p.scalars[s], st.taken), (5.0, 1));
        for (a, b) in p.poses.iter().zip(&g.poses) {
            assert!(a.between(b).log().amax() < 1e-12, "poses did not move");
        }
        // a step that overshoots the minimum raises the objective: not stretched
        p.scalars[s] = 6.0;
        st.apply(&mut p, objective);
        assert_eq!((p.scalars[s], st.taken), (6.0, 1));
        // a step much shorter than the one before (quadratic convergence) is left alone
        let mut st = Stretch::new();
        for x in [0.0, 1.0, 1.4] {
            p.scalars[s] = x;
            st.apply(&mut p, objective);
        }
        assert_eq!((p.scalars[s], st.taken), (1.4, 0));
        // bounds hold: from 8 towards 10 the stretch stops at the bound
        let mut st = Stretch::new();
        let up = |_: &Problem<'_, SE2, 3>, _: &[SE2], sc: &[f64]| -sc[0];
        for x in [7.0, 8.0, 9.0] {
            p.scalars[s] = x;
            st.apply(&mut p, up);
        }
        assert_eq!((p.scalars[s], st.taken), (10.0, 1));
        // forgetting drops the direction
        st.forget();
        p.scalars[s] = 9.5;
        st.apply(&mut p, up);
        assert_eq!(p.scalars[s], 9.5);
    }
}
