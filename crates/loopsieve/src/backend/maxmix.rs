//! `maxmix`, max-mixtures (Olson & Agarwal, RSS 2012 / IJRR 2013) on loop closures: each is the
//! inlier Gaussian (weight 1, information Ω) or a null hypothesis (weight w, information s·Ω),
//! whichever is more likely at the current poses, chosen before every linearisation.

use super::irls::Reweighting;
use super::Params;
use crate::params::{with_solver, MethodDoc, Range};
use crate::Result;

pub(crate) fn doc() -> MethodDoc {
    MethodDoc {
        name: "maxmix",
        summary:
            "max-mixtures on loop closures: each is the inlier Gaussian (weight 1, information Ω) or a null \
                  hypothesis (weight w, information s·Ω), whichever is more likely at the current poses, \
                  chosen before every linearisation",
        reference: "Olson & Agarwal: Inference on networks of mixtures for robust robot mapping, RSS 2012 \
                    (IJRR 2013)",
        verdict: "the inlier component wins at the final poses (weight 1): χ² < (−2 ln w − d ln s)/(1 − s)",
        params: with_solver(MaxMixParams::docs()),
    }
}

crate::typed_params! {
    /// `maxmix`'s own parameters (the solver's follow them).
    pub struct MaxMixParams {
        /// w: weight of the null hypothesis
        null_weight: f64 = "1e-3", unit "mixture weight (relative to the inlier's 1), in (0, 1]", range Range::Interval { low: 0.0, low_open: true, high: 1.0, high_open: false },
        /// s: the null hypothesis' information is s·Ω (covariance × 1/s)
        null_scale: f64 = "1e-6", unit "information factor, in (0, 1)", range Range::open(0.0, 1.0),
    }
}

/// Max-mixtures: the null component's cost offset `−2 ln w − d ln s` (χ² units) relative to
/// the inlier component, for null weight `w` and information scale `s`, `d` the error's
/// dimension. Both components' negative log-likelihoods, times two and without the common
/// `−ln det Ω + d ln 2π`, are `χ²` (inlier, weight 1) and `s χ² + offset` (null).
pub fn maxmix_null_offset(null_weight: f64, null_scale: f64, dof: usize) -> f64 {
    -2.0 * null_weight.ln() - dof as f64 * null_scale.ln()
}

/// Max-mixtures: true when the inlier component is the more likely one at this χ²
/// (`χ² < s χ² + offset`).
pub fn maxmix_inlier_wins(chi2: f64, null_scale: f64, offset: f64) -> bool {
    chi2 < null_scale * chi2 + offset
}

/// Max-mixtures with the null component's weight and information scale.
pub(crate) struct MaxMix {
    null_weight: f64,
    null_scale: f64,
}

impl MaxMix {
    pub fn of(p: &Params) -> Result<MaxMix> {
        Ok(MaxMix::new(&MaxMixParams::from_params(p)?))
    }

    pub fn new(p: &MaxMixParams) -> MaxMix {
        MaxMix {
            null_weight: p.null_weight,
            null_scale: p.null_scale,
        }
    }
}

impl Reweighting for MaxMix {
    fn weight(&self, chi2: f64, dof: usize) -> f64 {
        let offset = maxmix_null_offset(self.null_weight, self.null_scale, dof);
        if maxmix_inlier_wins(chi2, self.null_scale, offset) {
            1.0
        } else {
            self.null_scale
        }
    }
    /// The null component's scale: a loop closure on it is off (for pruning).
    fn off_scale(&self) -> f64 {
        self.null_scale
    }
    /// The more likely component's negative log-likelihood (× 2, without the common constant).
    fn rho(&self, chi2: f64, dof: usize) -> f64 {
        let offset = maxmix_null_offset(self.null_weight, self.null_scale, dof);
        chi2.min(self.null_scale * chi2 + offset)
    }
    /// The inlier component (weight exactly 1) won.
    fn accepts(&self, basis: f64) -> bool {
        basis == 1.0
    }
    /// The null component's constant −2 ln w − d ln s.
    fn cost_offset(&self, weight: f64, dof: usize) -> f64 {
        if weight == 1.0 {
            0.0
        } else {
            maxmix_null_offset(self.null_weight, self.null_scale, dof)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{chi2_at, run_on, square};
    use super::super::Value;
    use super::*;
    use crate::geometry::{Pose, SE2, SE3};

    #[test]
    fn maxmix_component_choice() {
        // w = 1e-3, s = 1e-6, d = 3: the null component wins above χ² = (−2 ln w − 3 ln s)/(1 − s)
        let off = maxmix_null_offset(1e-3, 1e-6, 3);
        assert!((off - (2.0 * 1e3f64.ln() + 3.0 * 1e6f64.ln())).abs() < 1e-12);
        let threshold = off / (1.0 - 1e-6);
        assert!((threshold - 55.262).abs() < 1e-3, "{threshold}");
        assert!(maxmix_inlier_wins(threshold * 0.999, 1e-6, off));
        assert!(!maxmix_inlier_wins(threshold * 1.001, 1e-6, off));
        // the likelihoods themselves (1D error, Ω = 1): compare w_j N(e; 0, Ω_j⁻¹) directly
        let lik = |w: f64, info: f64, e: f64| {
            w * (info / (2.0 * std::f64::consts::PI)).sqrt() * (-0.5 * info * e * e).exp()
        };
        let off1 = maxmix_null_offset(1e-3, 1e-6, 1);
        for e in [0.5, 3.0, 3.7, 3.8, 10.0, 1e3] {
            let inlier = lik(1.0, 1.0, e) > lik(1e-3, 1e-6, e);
            assert_eq!(maxmix_inlier_wins(e * e, 1e-6, off1), inlier, "e = {e}");
        }
    }

    /// maxmix: a loop closure is on its null component exactly when χ² exceeds the documented
    /// threshold at the final poses; the reported cost includes the null components' constant.
    #[test]
    fn maxmix_verdict_is_the_threshold_at_the_final_poses() {
        fn check<P: Pose<D>, const D: usize>() {
            let (g, _) = square::<P, D>(20.0, 3);
            let s = run_on(&g, "maxmix", &[("null_weight", Value::Float(0.01))]);
            let offset = maxmix_null_offset(0.01, 1e-6, D);
            let mut cost = 0.0;
            for (k, e) in g.edges.iter().enumerate() {
                let chi2 = chi2_at(&g, &s.graph.poses, k);
                if !e.is_loop_closure() {
                    cost += chi2;
                    continue;
                }
                let inlier = chi2 < offset / (1.0 - 1e-6);
                assert_eq!(s.accepted[k], inlier, "{k}: χ² {chi2}");
                assert_eq!(s.weights[k], if inlier { 1.0 } else { 1e-6 });
                cost += if inlier { chi2 } else { 1e-6 * chi2 + offset };
            }
            assert!(
                (s.report.final_cost - cost).abs() < 1e-9 * cost,
                "{} vs {cost}",
                s.report.final_cost
            );
        }
        check::<SE2, 3>();
        check::<SE3, 6>();
    }
}
