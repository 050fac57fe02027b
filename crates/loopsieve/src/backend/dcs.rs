//! `dcs`, dynamic covariance scaling (Agarwal, Tipaldi, Spinello, Stachniss & Burgard, ICRA
//! 2013): each loop closure's residual is scaled by s = min(1, 2Φ/(Φ + χ²)), its information by
//! s², recomputed before every linearisation. The scaled problem is the reweighting of the loss
//! ρ(χ²) = χ² for χ² ≤ Φ, Φ(3χ² − Φ)/(Φ + χ²) beyond (whose derivative is s²).

use super::irls::{finite_weight, Reweighting};
use super::{Basis, Params};
use crate::params::{with_solver, MethodDoc, Range};
use crate::Result;

pub(crate) fn doc() -> MethodDoc {
    MethodDoc {
        name: "dcs",
        summary:
            "dynamic covariance scaling on loop closures: scale s = min(1, 2Φ/(Φ + χ²)), information × s²",
        reference: "Agarwal, Tipaldi, Spinello, Stachniss, Burgard: Robust map optimization using dynamic \
                    covariance scaling, ICRA 2013",
        verdict: "scale s > 0.5 (χ² < 3Φ) at the final poses",
        params: with_solver(DcsParams::docs()),
    }
}

crate::typed_params! {
    /// `dcs`'s own parameters (the solver's follow them).
    pub struct DcsParams {
        /// Φ: loop closures with χ² ≤ Φ keep their full information
        phi: f64 = "1.0", unit "χ² (dimensionless)", range Range::Positive,
    }
}

/// Dynamic covariance scaling (Agarwal et al. 2013): the scale `min(1, 2Φ/(Φ + χ²))` of the
/// residual; the information is multiplied by its square.
pub fn dcs_scale(chi2: f64, phi: f64) -> f64 {
    (2.0 * phi / (phi + chi2)).min(1.0)
}

/// The loss whose reweighting weight is DCS's s²: χ² for χ² ≤ Φ, Φ(3χ² − Φ)/(Φ + χ²) beyond
/// (continuous with a continuous derivative at Φ; bounded by 3Φ).
pub fn dcs_loss(chi2: f64, phi: f64) -> f64 {
    if chi2 <= phi {
        chi2
    } else if chi2.is_infinite() {
        3.0 * phi
    } else {
        phi * (3.0 * chi2 - phi) / (phi + chi2)
    }
}

/// DCS with its Φ.
pub(crate) struct Dcs {
    phi: f64,
}

impl Dcs {
    pub fn of(p: &Params) -> Result<Dcs> {
        Ok(Dcs::new(&DcsParams::from_params(p)?))
    }

    pub fn new(p: &DcsParams) -> Dcs {
        Dcs { phi: p.phi }
    }
}

impl Reweighting for Dcs {
    fn weight(&self, chi2: f64, _dof: usize) -> f64 {
        let s = finite_weight(dcs_scale(chi2, self.phi));
        s * s
    }
    fn basis(&self) -> Basis {
        Basis::Scale
    }
    fn basis_of(&self, weight: f64) -> f64 {
        weight.sqrt()
    }
    fn rho(&self, chi2: f64, _dof: usize) -> f64 {
        dcs_loss(chi2, self.phi)
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{chi2_at, lcs, run_on, square};
    use super::super::Value;
    use super::*;
    use crate::geometry::{Pose, SE2, SE3};

    #[test]
    fn dcs_scale_formula() {
        assert_eq!(dcs_scale(0.0, 1.0), 1.0);
        assert_eq!(dcs_scale(1.0, 1.0), 1.0); // χ² ≤ Φ: unscaled
        assert!((dcs_scale(3.0, 1.0) - 0.5).abs() < 1e-15); // s = 0.5 at χ² = 3Φ
        assert!((dcs_scale(99.0, 5.0) - 10.0 / 104.0).abs() < 1e-15);
        assert_eq!(finite_weight(f64::NAN), 0.0);
    }

    #[test]
    fn dcs_loss_derivative_is_the_squared_scale() {
        for phi in [0.5, 1.0, 5.0] {
            for chi2 in [0.1, 0.4, 0.999 * phi, 1.001 * phi, 2.0, 3.0 * phi, 10.0, 1e3, 1e6] {
                let h = 1e-6 * (1.0 + chi2);
                let num = (dcs_loss(chi2 + h, phi) - dcs_loss(chi2 - h, phi)) / (2.0 * h);
                let s = dcs_scale(chi2, phi);
                assert!(
                    (num - s * s).abs() < 1e-6 * (1.0 + s * s),
                    "Φ {phi} χ² {chi2}: {num} vs {}",
                    s * s
                );
            }
            assert!((dcs_loss(phi, phi) - phi).abs() < 1e-15);
            assert_eq!(dcs_loss(f64::INFINITY, phi), 3.0 * phi);
        }
    }

    fn dcs_scale_is_the_formula_at_the_final_poses<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 3);
        for phi in [1.0, 5.0] {
            let s = run_on(&g, "dcs", &[("phi", Value::Float(phi))]);
            for k in lcs(&g) {
                let chi2 = chi2_at(&g, &s.graph.poses, k);
                let want = (2.0 * phi / (phi + chi2)).min(1.0);
                assert!((s.basis[k] - want).abs() < 1e-12, "{k}: {} vs {want}", s.basis[k]);
                assert!((s.weights[k] - want * want).abs() < 1e-12);
                assert_eq!(s.accepted[k], want > 0.5);
            }
            assert!(s.basis[bad.unwrap()] < 0.01);
        }
    }

    #[test]
    fn dcs_scale_formula_2d_3d() {
        dcs_scale_is_the_formula_at_the_final_poses::<SE2, 3>();
        dcs_scale_is_the_formula_at_the_final_poses::<SE3, 6>();
    }
}
