//! The back-ends: how loop closures are treated during the solve and how a verdict is read from
//! the result. Each takes a graph and its parameters and returns the optimised poses, the
//! solver's report, a per-edge weight and, per loop closure, the verdict and its basis (weight,
//! DCS scale or switch value).
//!
//! Robust back-ends act on loop closures only; odometry and known inliers stay Gaussian
//! (weight 1).
//!
//! One file per back-end, each with its documentation, its parameters and its tests, behind one
//! trait ([`Backend`]):
//!
//! | file | methods |
//! |---|---|
//! | `l2.rs` | `l2` |
//! | `mestimator.rs` | `huber`, `cauchy`, `geman-mcclure`, `tukey`, `welsch` (the kernels and their ρ, ρ′) |
//! | `dcs.rs` | `dcs` |
//! | `maxmix.rs` | `maxmix` |
//! | `switchable.rs` | `sc` |
//! | `gnc.rs` | `gnc` (and the GNC loop `pcm+gnc` reuses) |
//!
//! `irls.rs` is the iteratively reweighted solve the M-estimators, DCS and max-mixtures share,
//! `stretch.rs` the step stretching it and `sc` use where they converge linearly;
//! `cps_switchable.rs` is CPS's stage B (penalty-scaled switchable constraints over stage A's
//! clusters). The registry, the pipelines that put a selector ([`crate::select`]) before a
//! back-end, and the outcome live in [`crate::pipeline`].

pub mod cps_switchable;
pub mod dcs;
pub mod gnc;
mod irls;
pub mod l2;
pub mod maxmix;
pub mod mestimator;
mod stretch;
pub mod switchable;
#[cfg(test)]
pub(crate) mod testutil;

pub use crate::params::{Params, Value};

use crate::geometry::Pose;
use crate::graph::PoseGraph;
use crate::solve::linear::SparseSystem;
use crate::solve::{IterationInfo, Options, Problem, Report};
use crate::{Error, Result};

/// What a loop closure's verdict is read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Basis {
    /// The information weight (l2, M-estimators).
    Weight,
    /// The DCS residual scale s (weight = s²).
    Scale,
    /// The switch value f(s) (weight = f(s)²).
    Switch,
}

impl Basis {
    pub fn name(self) -> &'static str {
        match self {
            Basis::Weight => "weight",
            Basis::Scale => "scale",
            Basis::Switch => "switch",
        }
    }
}

/// What a back-end's solve of one graph gives.
pub(crate) struct Solved<P, const D: usize> {
    pub graph: PoseGraph<P, D>,
    pub report: Report,
    /// Per edge: the final scale of its information.
    pub weights: Vec<f64>,
    /// Per edge: what the verdict is read from (odometry: its weight, 1).
    pub basis: Vec<f64>,
    /// Per edge: accepted (odometry always).
    pub accepted: Vec<bool>,
}

impl<P: Pose<D>, const D: usize> Solved<P, D> {
    /// The result at the problem's final state: per edge the scale of its information, and for
    /// each loop closure in `lcs` the verdict's basis (`basis_of(problem, edge, weight)`) and the
    /// verdict (`accepts(basis)`); odometry keeps basis = weight and is accepted.
    pub(crate) fn at(
        g: &PoseGraph<P, D>,
        problem: Problem<'_, P, D>,
        report: Report,
        lcs: &[usize],
        basis_of: impl Fn(&Problem<'_, P, D>, usize, f64) -> f64,
        accepts: impl Fn(f64) -> bool,
    ) -> Solved<P, D> {
        let weights: Vec<f64> = (0..g.edges.len()).map(|k| problem.edge_scale(k)).collect();
        let mut basis = weights.clone();
        let mut accepted = vec![true; g.edges.len()];
        for &k in lcs {
            basis[k] = basis_of(&problem, k, weights[k]);
            accepted[k] = accepts(basis[k]);
        }
        let mut graph = g.clone();
        graph.poses = problem.poses;
        Solved {
            graph,
            report,
            weights,
            basis,
            accepted,
        }
    }
}

/// One method, its parameters checked: how loop closures are treated during the solve and how
/// a verdict is read from the result.
pub(crate) trait Backend {
    /// What the verdicts are read from.
    fn basis(&self) -> Basis;
    /// Solves `g` from its current poses; `progress` is called after every iteration and
    /// returning false stops the solve.
    fn solve<P: Pose<D>, const D: usize>(
        &self,
        g: &PoseGraph<P, D>,
        opts: &Options,
        progress: &mut dyn FnMut(&IterationInfo) -> bool,
    ) -> Result<Solved<P, D>> {
        self.solve_keeping(g, opts, progress, &mut None)
    }

    /// [`Backend::solve`] on the analysed structure in `kept` where it holds the solve's pattern
    /// (an online session's previous update's: [`crate::solve::optimize_keeping`]), leaving in
    /// `kept` the one the solve ended on. The back-ends whose solve is one loop of iterations take
    /// it; `gnc`, whose iterations are solves, analyses its own.
    fn solve_keeping<P: Pose<D>, const D: usize>(
        &self,
        g: &PoseGraph<P, D>,
        opts: &Options,
        progress: &mut dyn FnMut(&IterationInfo) -> bool,
        kept: &mut Option<SparseSystem>,
    ) -> Result<Solved<P, D>>;
}

/// Declares [`Named`], the back-end a method name selects (static dispatch over the method
/// files): one line per back-end — its variant and type, the registry names it serves and how
/// its resolved parameters `p` make it.
macro_rules! backends {
    ($($variant:ident($ty:ty) = $names:pat => |$p:ident| $make:expr;)+) => {
        pub(crate) enum Named {
            $($variant($ty),)+
        }

        impl Named {
            /// The back-end of `p.method` with `p`'s values (pipelines with a selector are not
            /// back-ends: see [`crate::pipeline`]).
            pub fn of(p: &Params) -> Result<Named> {
                Ok(match p.method {
                    $($names => {
                        let $p = p;
                        Named::$variant($make)
                    })+
                    name => return Err(Error::Parameter(format!("method {name:?} is not a back-end"))),
                })
            }
        }

        impl Backend for Named {
            fn basis(&self) -> Basis {
                match self {
                    $(Named::$variant(b) => b.basis(),)+
                }
            }

            fn solve_keeping<P: Pose<D>, const D: usize>(
                &self,
                g: &PoseGraph<P, D>,
                opts: &Options,
                progress: &mut dyn FnMut(&IterationInfo) -> bool,
                kept: &mut Option<SparseSystem>,
            ) -> Result<Solved<P, D>> {
                match self {
                    $(Named::$variant(b) => b.solve_keeping(g, opts, progress, kept),)+
                }
            }
        }
    };
}

backends! {
    L2(l2::L2) = "l2" => |_p| l2::L2;
    MEstimator(mestimator::MEstimator) = "huber" | "cauchy" | "geman-mcclure" | "tukey" | "welsch" => |p| {
        let kernel = mestimator::Kernel::from_name(p.method).expect("a kernel name");
        mestimator::MEstimator::of(kernel, p)?
    };
    Dcs(dcs::Dcs) = "dcs" => |p| dcs::Dcs::of(p)?;
    MaxMix(maxmix::MaxMix) = "maxmix" => |p| maxmix::MaxMix::of(p)?;
    Switchable(switchable::Switchable) = "sc" => |p| switchable::Switchable::of(p)?;
    Gnc(gnc::Gnc) = "gnc" => |p| gnc::Gnc::of(p)?;
}

#[cfg(test)]
mod tests {
    use super::testutil::{dist, lcs, run_on, square};
    use super::*;
    use crate::geometry::{SE2, SE3};

    const ROBUST: [&str; 7] = ["huber", "cauchy", "geman-mcclure", "tukey", "welsch", "dcs", "sc"];
    const MIXTURE_GNC: [&str; 2] = ["maxmix", "gnc"];

    fn false_loop_closure_is_rejected<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 7);
        let bad = bad.unwrap();
        // l2 accepts everything
        let s = run_on(&g, "l2", &[]);
        assert!(s.accepted.iter().all(|&a| a) && s.weights.iter().all(|&w| w == 1.0));
        let (clean, _) = square::<P, D>(0.0, 7);
        let c = run_on(&clean, "l2", &[]);
        let off = |s: &Solved<P, D>| {
            s.graph
                .poses
                .iter()
                .zip(&c.graph.poses)
                .map(|(a, b)| dist(a.position(), b.position()))
                .fold(0.0, f64::max)
        };
        let l2_off = off(&s);
        assert!(
            l2_off > 1.0,
            "{}: l2 is not distorted by the false LC ({l2_off})",
            P::NAME
        );
        for method in ROBUST {
            for solver in ["auto", "gn", "lm"] {
                if method == "huber" && solver == "gn" {
                    continue; // undamped GN with IRLS-Huber oscillates in 3D here
                }
                let s = run_on(&g, method, &[("solver", Value::Str(solver.into()))]);
                let what = format!("{} {method} {solver}", P::NAME);
                assert!(!s.accepted[bad], "{what}: false LC accepted ({})", s.basis[bad]);
                // (IRLS with Huber's slowly varying weights converges linearly: not asserted)
                assert!(
                    s.report.converged || method == "huber",
                    "{what}: {}",
                    s.report.termination
                );
                // odometry stays Gaussian
                for (k, e) in g.edges.iter().enumerate() {
                    if !e.is_loop_closure() {
                        assert_eq!(s.weights[k], 1.0);
                        assert!(s.accepted[k]);
                    }
                }
                if method == "huber" {
                    // convex: the outlier keeps a bounded, non-zero pull
                    assert!(off(&s) < 0.8 * l2_off, "{what}: {} vs l2 {l2_off}", off(&s));
                    continue;
                }
                for k in lcs(&g) {
                    if k != bad {
                        assert!(s.accepted[k], "{what}: true LC {k} rejected ({})", s.basis[k]);
                    }
                }
                // the trajectory is that of the clean graph (Cauchy's influence decays only as 1/r)
                let bound = if method == "cauchy" {
                    0.1 * l2_off
                } else {
                    1e-3 * l2_off
                };
                assert!(off(&s) < bound, "{what}: {} m from the clean optimum", off(&s));
            }
        }
    }

    #[test]
    fn false_loop_closure_is_rejected_2d() {
        false_loop_closure_is_rejected::<SE2, 3>();
    }

    #[test]
    fn false_loop_closure_is_rejected_3d() {
        false_loop_closure_is_rejected::<SE3, 6>();
    }

    /// The largest position difference between two solutions, relative to the first's extent.
    fn relative_gap<P: Pose<D>, const D: usize>(a: &Solved<P, D>, b: &Solved<P, D>) -> f64 {
        let pos: Vec<[f64; 3]> = a.graph.poses.iter().map(|p| p.position()).collect();
        let extent = (0..3)
            .map(|i| {
                let (lo, hi) = pos.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                    (l.min(p[i]), h.max(p[i]))
                });
                hi - lo
            })
            .fold(0.0, f64::max);
        a.graph
            .poses
            .iter()
            .zip(&b.graph.poses)
            .map(|(x, y)| dist(x.position(), y.position()))
            .fold(0.0, f64::max)
            / extent
    }

    /// Runs `method` with its defaults and `prune` as given.
    fn run_pruned<P: Pose<D>, const D: usize>(
        g: &PoseGraph<P, D>,
        method: &str,
        prune: Option<crate::solve::Prune>,
    ) -> Solved<P, D> {
        let p = crate::pipeline::params(method, &[]).unwrap();
        let mut opts = p.solver_options().unwrap();
        opts.prune = prune;
        Named::of(&p).unwrap().solve(g, &opts, &mut |_| true).unwrap()
    }

    /// With and without pruning every method reaches the same poses (1e-6 of the extent) and
    /// verdicts; the false loop closure is pruned where its scale collapses (and may end out of
    /// the structure: the steps are the full system's).
    fn pruning_keeps_the_fixed_point<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 7);
        let bad = bad.unwrap();
        let rule = Some(crate::solve::Prune::on_any_size());
        for method in ["l2"].into_iter().chain(ROBUST).chain(MIXTURE_GNC) {
            let off = run_pruned(&g, method, None);
            let on = run_pruned(&g, method, rule);
            let what = format!("{} {method}", P::NAME);
            assert_eq!(on.accepted, off.accepted, "{what}");
            let gap = relative_gap(&off, &on);
            assert!(gap <= 1e-6, "{what}: {gap}");
            assert!(
                on.report.hessian_nnz <= off.report.hessian_nnz,
                "{what}: at most the full structure at the end"
            );
            if ["dcs", "sc", "gnc", "maxmix", "tukey"].contains(&method) {
                assert!(
                    on.report.pruned_peak >= 1,
                    "{what}: the outlier (basis {}) was not pruned",
                    on.basis[bad]
                );
            }
        }
    }

    #[test]
    fn pruning_keeps_the_fixed_point_2d() {
        pruning_keeps_the_fixed_point::<SE2, 3>();
    }

    #[test]
    fn pruning_keeps_the_fixed_point_3d() {
        pruning_keeps_the_fixed_point::<SE3, 6>();
    }

    /// True loop closures with bad initial residuals (the second lap's initial guess is 30 m off)
    /// are pruned at once (`iterations` 1), come back as the poses converge and are accepted; the
    /// false one stays rejected, and the result is the unpruned one.
    fn pruned_true_loop_closures_come_back<P: Pose<D>, const D: usize>() {
        let (mut g, bad) = square::<P, D>(20.0, 3);
        let bad = bad.unwrap();
        let mut shift = crate::geometry::Vector::<D>::zeros();
        shift[0] = 30.0;
        shift[1] = 20.0;
        for k in 41..g.poses.len() {
            g.poses[k] = P::exp(&shift).compose(&g.poses[k]);
        }
        let eager = crate::solve::Prune {
            iterations: 1,
            ..crate::solve::Prune::on_any_size()
        };
        let true_lcs: Vec<usize> = lcs(&g).into_iter().filter(|&k| k != bad).collect();
        for method in ["dcs", "maxmix", "geman-mcclure", "welsch"] {
            let off = run_pruned(&g, method, None);
            let on = run_pruned(&g, method, Some(eager));
            let what = format!("{} {method}", P::NAME);
            assert!(
                on.report.pruned_peak >= true_lcs.len(),
                "{what}: only {} pruned",
                on.report.pruned_peak
            );
            for &k in &true_lcs {
                assert!(
                    on.accepted[k],
                    "{what}: true loop closure {k} not back ({})",
                    on.basis[k]
                );
            }
            assert!(!on.accepted[bad], "{what}");
            assert_eq!(on.accepted, off.accepted, "{what}");
            assert!(on.report.hessian_nnz <= off.report.hessian_nnz, "{what}");
            let gap = relative_gap(&off, &on);
            assert!(gap <= 1e-6, "{what}: {gap}");
        }
    }

    #[test]
    fn pruned_true_loop_closures_come_back_2d() {
        pruned_true_loop_closures_come_back::<SE2, 3>();
    }

    #[test]
    fn pruned_true_loop_closures_come_back_3d() {
        pruned_true_loop_closures_come_back::<SE3, 6>();
    }

    #[test]
    fn every_method_is_deterministic() {
        let (g, _) = square::<SE3, 6>(20.0, 2);
        for m in ROBUST.into_iter().chain(MIXTURE_GNC) {
            let a = run_on(&g, m, &[]);
            let b = run_on(&g, m, &[]);
            assert_eq!(a.graph.poses, b.graph.poses, "{m}");
            assert_eq!(a.weights, b.weights, "{m}");
            assert_eq!(a.basis, b.basis, "{m}");
        }
    }
}
