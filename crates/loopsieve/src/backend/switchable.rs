//! `sc`, switchable constraints (Sünderhauf & Protzel, IROS 2012): one switch variable per loop
//! closure scales its residual, with a Gaussian prior towards "on"; the solver optimises poses and
//! switches together (the Jacobian with respect to a switch is the unscaled whitened error times
//! the switch function's derivative).

use super::stretch::Stretch;
use super::{Backend, Basis, Params, Solved};
use crate::geometry::Pose;
use crate::graph::{Origin, PoseGraph};
use crate::params::{with_solver, MethodDoc, Range};
use crate::solve::linear::SparseSystem;
use crate::solve::{optimize_keeping, IterationInfo, Observer, Options, Problem, SwitchFunction};
use crate::Result;

/// The χ² beyond which a false loop closure, its linear switch at its equilibrium under the prior,
/// counts as off for pruning. A switch prior of σ holds the switch of a loop closure with error χ²
/// at `s = 1/(1 + σ²χ²)`, not at 0, so with a stiff prior its scale `s²` stays far above the rule's
/// threshold (σ = 0.1 on manhattan with 50 % random outliers: scales 3e-6 … 0.97, median 2e-4, none
/// ≤ 1e-6, and their fill stayed in all 100 factorisations). The scale at this χ², `(1 + σ²·3000)⁻²`,
/// is the structure's threshold when above the rule's: 1e-3 at σ = 0.1 (a switch of 0.03, far below
/// the verdict's 0.5), 1e-7 at σ = 1 (the rule's 1e-6 then). An edge that far off pulls with at most
/// that share of its information, which the refinement of each step makes up (the step is the full
/// system's, [`crate::solve::Prune`]): that manhattan run 32 s → 7.4 s for the same 100
/// iterations, the cost equal to 13 digits, poses within 4e-9 m, the same verdicts.
const OFF_CHI2: f64 = 3000.0;

/// The pruning threshold for switches of prior σ up to `sigma` ([`OFF_CHI2`]; sigmoid switches: 0,
/// the rule's threshold alone).
fn off_scale(function: SwitchFunction, sigma: f64) -> f64 {
    match function {
        SwitchFunction::Linear => (1.0 + sigma * sigma * OFF_CHI2).powi(-2),
        SwitchFunction::Sigmoid => 0.0,
    }
}

pub(crate) fn doc() -> MethodDoc {
    MethodDoc {
        name: "sc",
        summary:
            "switchable constraints: one switch variable per loop closure scaling its residual, with a prior \
                  towards 'on'",
        reference: "Sünderhauf & Protzel: Switchable constraints for robust pose graph SLAM, IROS 2012",
        verdict: "switch value f(s) > 0.5 (linear: s; sigmoid: 1/(1 + e^−s))",
        params: with_solver(SwitchableParams::docs()),
    }
}

crate::typed_params! {
    /// `sc`'s own parameters (the solver's follow them).
    pub struct SwitchableParams {
        /// standard deviation σ of the switch prior (mean 1, linear; mean 10, sigmoid); smaller keeps more loop closures on
        sigma: f64 = "1.0", unit "switch units (linear: 1; sigmoid: its argument)", range Range::Positive,
        /// linear: f(s) = s, s ∈ [0, 1], starts at 1; sigmoid: f(s) = 1/(1 + e^−s), s ∈ [−10, 10], starts at 10
        switch: SwitchFunction = "linear", unit "linear | sigmoid", range Range::Any,
        /// true: a loop closure read from a Vertigo file with an EDGE_SWITCH_PRIOR gets that prior's σ = 1/√information (the mean stays the switch's "on" value); the others get sigma
        file_priors: bool = "false", unit "bool", range Range::Any,
    }
}

/// Progress forwarding and step stretching on the switchable cost (see [`Stretch`]).
struct Stretched<'f, P> {
    stretch: Stretch<P>,
    progress: &'f mut dyn FnMut(&IterationInfo) -> bool,
    /// The last step was Levenberg–Marquardt's (damped): not stretched.
    damped: bool,
}

impl<P: Pose<D>, const D: usize> Observer<P, D> for Stretched<'_, P> {
    fn before_iteration(&mut self, _iteration: usize, problem: &mut Problem<'_, P, D>) {
        if self.damped {
            self.stretch.forget();
            return;
        }
        self.stretch.apply(problem, |p, poses, scalars| {
            let f = p.cost_at(poses, scalars);
            if f.is_finite() {
                f
            } else {
                f64::INFINITY
            }
        });
    }
    fn after_iteration(&mut self, info: &IterationInfo) -> bool {
        self.damped = info.lambda > 0.0;
        (self.progress)(info)
    }
}

/// Switchable constraints with their prior's σ and switch function.
pub(crate) struct Switchable {
    sigma: f64,
    function: SwitchFunction,
    /// Take each loop closure's σ from its Vertigo switch prior when it has one.
    file_priors: bool,
    /// Per edge: its switch starts off instead of at the prior mean (empty: none; `cps+`'s sc
    /// opinion, `pipeline::cps_plus`).
    start_off: Vec<bool>,
}

impl Switchable {
    pub fn of(p: &Params) -> Result<Switchable> {
        Ok(Switchable::new(&SwitchableParams::from_params(p)?))
    }

    pub fn new(p: &SwitchableParams) -> Switchable {
        Switchable {
            sigma: p.sigma,
            function: p.switch,
            file_priors: p.file_priors,
            start_off: Vec::new(),
        }
    }

    /// The same, with the switches of the edges in `off` starting off (at the switch function's
    /// lower bound, so out of the first analysis) instead of at the prior mean.
    pub fn starting_off(self, off: Vec<bool>) -> Switchable {
        Switchable {
            start_off: off,
            ..self
        }
    }
}

impl Backend for Switchable {
    fn basis(&self) -> Basis {
        Basis::Switch
    }

    fn solve_keeping<P: Pose<D>, const D: usize>(
        &self,
        g: &PoseGraph<P, D>,
        opts: &Options,
        progress: &mut dyn FnMut(&IterationInfo) -> bool,
        kept: &mut Option<SparseSystem>,
    ) -> Result<Solved<P, D>> {
        let lcs = g.loop_closures();
        let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        problem.switch_function = self.function;
        let mut sigma_max = 0.0f64;
        for &k in &lcs {
            let sigma = match g.edges[k].origin {
                Origin::Switchable {
                    prior: Some((_, information)),
                    ..
                } if self.file_priors => 1.0 / information.sqrt(),
                _ => self.sigma,
            };
            sigma_max = sigma_max.max(sigma);
            let v = problem.add_switch(k, sigma);
            if self.start_off.get(k) == Some(&true) {
                let (_, (off, _)) = self.function.start_and_bounds();
                problem.scalars[v] = off;
            }
        }
        let mut observer = Stretched {
            stretch: Stretch::new(),
            progress,
            damped: false,
        };
        let opts = &opts.with_off_scale(off_scale(self.function, sigma_max));
        let mut report = optimize_keeping(&mut problem, opts, &mut observer, kept)?;
        report.final_cost = problem.cost();
        let function = self.function;
        Ok(Solved::at(
            g,
            problem,
            report,
            &lcs,
            |p, k, _| p.edge_switch[k].map_or(1.0, |s| function.value(p.scalars[s])),
            |b| b > 0.5,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{chi2_at, lcs, run_on, square};
    use super::super::Value;
    use super::*;
    use crate::geometry::{SE2, SE3};

    /// At convergence, an interior linear switch minimises s²χ² + ((1 − s)/σ)²: s = 1/(1 + σ²χ²),
    /// so a loop closure is switched below 0.5 when its χ² exceeds 1/σ². A 3 m outlier is off
    /// with σ = 1 and stays on with σ = 0.1; the true loop closures stay on with both.
    fn sc_switch_stationarity_and_sigma<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(3.0, 5);
        let bad = bad.unwrap();
        for sigma in [1.0, 0.1] {
            let s = run_on(
                &g,
                "sc",
                &[
                    ("sigma", Value::Float(sigma)),
                    ("relative_cost_tolerance", Value::Float(1e-14)),
                ],
            );
            for k in lcs(&g) {
                let chi2 = chi2_at(&g, &s.graph.poses, k);
                let want = 1.0 / (1.0 + sigma * sigma * chi2);
                assert!(
                    (s.basis[k] - want).abs() < 1e-6,
                    "σ {sigma} LC {k}: switch {} vs {want}",
                    s.basis[k]
                );
                assert!((s.weights[k] - s.basis[k].powi(2)).abs() < 1e-15);
                assert_eq!(
                    s.accepted[k],
                    k != bad || sigma == 0.1,
                    "σ {sigma} LC {k}: {}",
                    s.basis[k]
                );
            }
            if sigma == 1.0 {
                assert!(s.basis[bad] < 0.01, "{}", s.basis[bad]);
            } else {
                assert!(s.basis[bad] > 0.9, "{}", s.basis[bad]);
            }
        }
    }

    /// `file_priors`: the false loop closure, read with a Vertigo switch prior of information 100
    /// (σ = 0.1), stays on like with `sigma = 0.1`; without the option the method's σ = 1 switches
    /// it off; loop closures without a file prior keep `sigma`.
    #[test]
    fn sc_takes_sigma_from_vertigo_switch_priors_when_asked() {
        let (mut g, bad) = square::<SE2, 3>(3.0, 5);
        let bad = bad.unwrap();
        g.edges[bad].origin = Origin::Switchable {
            switch: 1000,
            initial: 1.0,
            prior: Some((1.0, 100.0)),
        };
        let tight = ("relative_cost_tolerance", Value::Float(1e-14));
        let plain = run_on(&g, "sc", std::slice::from_ref(&tight));
        let filed = run_on(&g, "sc", &[tight, ("file_priors", Value::Bool(true))]);
        assert!(
            plain.basis[bad] < 0.01 && filed.basis[bad] > 0.9,
            "{} {}",
            plain.basis[bad],
            filed.basis[bad]
        );
        // at the optimum every linear switch is 1/(1 + σ_k² χ²_k), with σ_k its own prior's
        for k in lcs(&g) {
            let sigma = if k == bad { 0.1 } else { 1.0 };
            let want = 1.0 / (1.0 + sigma * sigma * chi2_at(&g, &filed.graph.poses, k));
            assert!(
                (filed.basis[k] - want).abs() < 1e-6,
                "LC {k}: {} vs {want}",
                filed.basis[k]
            );
        }
    }

    /// Switches started off: the false loop closure stays off, the true ones come back on, and
    /// the answer is the one from the prior mean (2D and 3D).
    fn starting_off_turns_on_what_fits<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 5);
        let bad = bad.unwrap();
        let params = crate::pipeline::params("sc", &[]).unwrap();
        let opts = params.solver_options().unwrap();
        let mean = run_on(&g, "sc", &[]);
        let off: Vec<bool> = (0..g.edges.len()).map(|k| g.edges[k].is_loop_closure()).collect();
        let from_off = (Switchable::of(&params).unwrap().starting_off(off))
            .solve(&g, &opts, &mut |_| true)
            .unwrap();
        assert!(!from_off.accepted[bad]);
        assert_eq!(from_off.accepted, mean.accepted);
        for (a, b) in from_off.graph.poses.iter().zip(&mean.graph.poses) {
            assert!(a.between(b).log().norm() < 1e-6);
        }
    }

    #[test]
    fn starting_off_turns_on_what_fits_2d_3d() {
        starting_off_turns_on_what_fits::<SE2, 3>();
        starting_off_turns_on_what_fits::<SE3, 6>();
    }

    /// The structure's threshold is the scale of a switch at its equilibrium for χ² = 3000: 1e-3
    /// at σ = 0.1, below the rule's 1e-6 at σ = 1 (the rule's then), none for sigmoid switches.
    #[test]
    fn the_off_scale_follows_the_switch_prior() {
        let at = |sigma: f64| off_scale(SwitchFunction::Linear, sigma);
        assert!((at(0.1) - 1.0 / (31.0f64 * 31.0)).abs() < 1e-15, "{}", at(0.1));
        assert!(at(1.0) < crate::solve::Prune::default().threshold && at(1.0) > 1e-7);
        let s = 1.0 / (1.0 + 0.3f64.powi(2) * OFF_CHI2);
        assert!((at(0.3) - s * s).abs() < 1e-18);
        assert_eq!(off_scale(SwitchFunction::Sigmoid, 0.1), 0.0);
    }

    #[test]
    fn sc_switch_stationarity_and_sigma_2d_3d() {
        sc_switch_stationarity_and_sigma::<SE2, 3>();
        sc_switch_stationarity_and_sigma::<SE3, 6>();
    }

    /// Sigmoid switches (s ∈ [−10, 10], prior mean 10; σ in the argument's units, so switching
    /// off costs about (10/σ)²), and the paper's 30 fixed Gauss–Newton iterations (linear).
    fn sc_sigmoid_and_fixed_iterations<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 9);
        let bad = bad.unwrap();
        let sig = run_on(
            &g,
            "sc",
            &[
                ("switch", Value::Str("sigmoid".into())),
                ("sigma", Value::Float(10.0)),
            ],
        );
        let fixed = run_on(
            &g,
            "sc",
            &[
                ("solver", Value::Str("gn".into())),
                ("max_iterations", Value::Int(30)),
                ("fixed_iterations", Value::Bool(true)),
            ],
        );
        assert_eq!(fixed.report.iterations, 30);
        for s in [&sig, &fixed] {
            for k in lcs(&g) {
                assert_eq!(s.accepted[k], k != bad, "{} LC {k}: {}", P::NAME, s.basis[k]);
                assert!(s.basis[k] >= 0.0 && s.basis[k] <= 1.0);
            }
            assert!(s.basis[bad] < 0.01, "{}", s.basis[bad]);
        }
    }

    #[test]
    fn sc_sigmoid_and_fixed_iterations_2d_3d() {
        sc_sigmoid_and_fixed_iterations::<SE2, 3>();
        sc_sigmoid_and_fixed_iterations::<SE3, 6>();
    }
}
