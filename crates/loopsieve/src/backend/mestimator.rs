//! M-estimators on loop closures (odometry stays Gaussian): `huber`, `cauchy`, `geman-mcclure`,
//! `tukey`, `welsch`, iteratively reweighted inside the solver.
//!
//! Every kernel is written on `s = r² = eᵀΩe` (the edge's χ²) with a scale `c` that is a
//! χ-distance (units of the whitened error norm `r`). `ρ(s) ≈ s` near 0 and the iteratively
//! reweighted least-squares weight is `w = ρ′(s)` — equal to the classic `ψ(r)/r` of the scalar
//! loss `ρ(r²)/2`. The default scales are the classic scalar ones (95 % asymptotic efficiency on a
//! Gaussian scalar residual; GTSAM's and Ceres' convention), applied to the whitened error norm
//! of the whole 3- or 6-dimensional error: an inlier's r² is then χ²_d-distributed (mean d), so a
//! scale of c downweights inliers with r > c — pass a larger `scale` for d-dimensional
//! calibration (e.g. √χ²_d(0.95): 2.80 in 2D, 3.55 in 3D).

use super::irls::{finite_weight, Reweighting};
use super::Params;
use crate::params::{with_solver, MethodDoc, ParamDoc, Range};
use crate::Result;

/// An M-estimator kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `ρ = s` for `s ≤ c²`, else `2c√s − c²`.
    Huber,
    /// `ρ = c² ln(1 + s/c²)`.
    Cauchy,
    /// `ρ = c² s / (c² + s)`.
    GemanMcClure,
    /// `ρ = c²/3 · (1 − (1 − s/c²)³)` for `s ≤ c²`, else `c²/3`.
    Tukey,
    /// `ρ = c² (1 − exp(−s/c²))`.
    Welsch,
}

impl Kernel {
    pub const ALL: [Kernel; 5] = [
        Kernel::Huber,
        Kernel::Cauchy,
        Kernel::GemanMcClure,
        Kernel::Tukey,
        Kernel::Welsch,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Huber => "huber",
            Kernel::Cauchy => "cauchy",
            Kernel::GemanMcClure => "geman-mcclure",
            Kernel::Tukey => "tukey",
            Kernel::Welsch => "welsch",
        }
    }

    pub fn from_name(name: &str) -> Option<Kernel> {
        Kernel::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The default scale `c` (χ-distance).
    pub fn default_scale(self) -> f64 {
        match self {
            Kernel::Huber => 1.345,
            Kernel::Cauchy => 2.3849,
            Kernel::GemanMcClure => 1.0,
            Kernel::Tukey => 4.6851,
            Kernel::Welsch => 2.9846,
        }
    }

    /// `ρ(s)`.
    pub fn rho(self, s: f64, c: f64) -> f64 {
        let c2 = c * c;
        match self {
            Kernel::Huber => {
                if s <= c2 {
                    s
                } else {
                    2.0 * c * s.sqrt() - c2
                }
            }
            Kernel::Cauchy => c2 * (s / c2).ln_1p(),
            Kernel::GemanMcClure => c2 * s / (c2 + s),
            Kernel::Tukey => {
                if s <= c2 {
                    let u = 1.0 - s / c2;
                    c2 / 3.0 * (1.0 - u * u * u)
                } else {
                    c2 / 3.0
                }
            }
            Kernel::Welsch => -c2 * (-s / c2).exp_m1(),
        }
    }

    /// `ρ′(s)`, the weight of the edge's information.
    pub fn weight(self, s: f64, c: f64) -> f64 {
        let c2 = c * c;
        match self {
            Kernel::Huber => {
                if s <= c2 {
                    1.0
                } else {
                    c / s.sqrt()
                }
            }
            Kernel::Cauchy => 1.0 / (1.0 + s / c2),
            Kernel::GemanMcClure => {
                let d = c2 + s;
                c2 * c2 / (d * d)
            }
            Kernel::Tukey => {
                if s <= c2 {
                    let u = 1.0 - s / c2;
                    u * u
                } else {
                    0.0
                }
            }
            Kernel::Welsch => (-s / c2).exp(),
        }
    }

    /// Where `ρ` is defined piecewise (`s` values), for the continuity tests.
    pub fn breakpoints(self, c: f64) -> Vec<f64> {
        match self {
            Kernel::Huber | Kernel::Tukey => vec![c * c],
            _ => Vec::new(),
        }
    }
}

const KERNEL_REFERENCE: &str = "robust M-estimation: Huber 1964, Holland & Welsch 1977 (default scales: 95 % asymptotic \
     efficiency on Gaussian scalar residuals; Geman–McClure: GTSAM's default c = 1); applied to the whitened error \
     norm of loop closures";

fn kernel_summary(k: Kernel) -> &'static str {
    match k {
        Kernel::Huber => {
            "Huber kernel on loop closures: ρ(s) = s for s ≤ c², 2c√s − c² beyond; weight min(1, c/√s)"
        }
        Kernel::Cauchy => "Cauchy kernel on loop closures: ρ(s) = c² ln(1 + s/c²); weight 1/(1 + s/c²)",
        Kernel::GemanMcClure => {
            "Geman–McClure kernel on loop closures: ρ(s) = c²s/(c² + s); weight c⁴/(c² + s)²"
        }
        Kernel::Tukey => {
            "Tukey biweight on loop closures: ρ(s) = c²/3 (1 − (1 − s/c²)³) for s ≤ c², c²/3 beyond; weight \
             (1 − s/c²)², 0 beyond c"
        }
        Kernel::Welsch => "Welsch kernel on loop closures: ρ(s) = c²(1 − exp(−s/c²)); weight exp(−s/c²)",
    }
}

fn kernel_default(k: Kernel) -> &'static str {
    match k {
        Kernel::Huber => "1.345",
        Kernel::Cauchy => "2.3849",
        Kernel::GemanMcClure => "1.0",
        Kernel::Tukey => "4.6851",
        Kernel::Welsch => "2.9846",
    }
}

pub(crate) fn docs() -> Vec<MethodDoc> {
    Kernel::ALL
        .into_iter()
        .map(|k| MethodDoc {
            name: k.name(),
            summary: kernel_summary(k),
            reference: KERNEL_REFERENCE,
            verdict: "weight ρ′(χ²) > 0.5 at the final poses",
            params: with_solver(MEstimatorParams::docs_for(k)),
        })
        .collect()
}

crate::typed_params! {
    /// An M-estimator's own parameter (the solver's follow it); the default scale is Huber's, see
    /// [`MEstimatorParams::of_kernel`].
    pub struct MEstimatorParams {
        /// kernel scale c, in units of r = sqrt(eᵀΩe); s = r² is the loop closure's χ²
        scale: f64 = "1.345", unit "χ-distance (whitened error norm)", range Range::Positive,
    }
}

impl MEstimatorParams {
    /// The documented default of kernel `k`.
    pub fn of_kernel(k: Kernel) -> MEstimatorParams {
        MEstimatorParams {
            scale: crate::params::parse_default("scale", kernel_default(k)),
        }
    }

    fn docs_for(k: Kernel) -> Vec<ParamDoc> {
        let mut d = MEstimatorParams::docs();
        d[0].default = kernel_default(k);
        d
    }
}

/// A kernel with its scale.
pub(crate) struct MEstimator {
    kernel: Kernel,
    scale: f64,
}

impl MEstimator {
    pub fn of(kernel: Kernel, p: &Params) -> Result<MEstimator> {
        Ok(MEstimator::new(kernel, &MEstimatorParams::from_params(p)?))
    }

    pub fn new(kernel: Kernel, p: &MEstimatorParams) -> MEstimator {
        MEstimator {
            kernel,
            scale: p.scale,
        }
    }
}

impl Reweighting for MEstimator {
    fn weight(&self, chi2: f64, _dof: usize) -> f64 {
        finite_weight(self.kernel.weight(chi2, self.scale))
    }
    fn rho(&self, chi2: f64, _dof: usize) -> f64 {
        self.kernel.rho(chi2, self.scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(c: f64) -> Vec<f64> {
        let mut v: Vec<f64> = (1..400)
            .map(|k| (k as f64 * 0.05).powi(2) * c * c / 4.0)
            .collect();
        v.extend([
            1e-6,
            1e-3,
            0.3 * c * c,
            0.999 * c * c,
            1.001 * c * c,
            50.0 * c * c,
        ]);
        v.sort_by(f64::total_cmp);
        v
    }

    #[test]
    fn rho_prime_matches_numeric_derivative() {
        for k in Kernel::ALL {
            for c in [k.default_scale(), 0.5, 3.0] {
                for s in grid(c) {
                    // stay off the breakpoints, where ρ′ is continuous but the FD stencil straddles
                    let h = 1e-6 * (1.0 + s);
                    if k.breakpoints(c).iter().any(|b| (s - b).abs() < 2.0 * h) {
                        continue;
                    }
                    let num = (k.rho(s + h, c) - k.rho(s - h, c)) / (2.0 * h);
                    let w = k.weight(s, c);
                    assert!(
                        (num - w).abs() < 1e-6 * (1.0 + w.abs()),
                        "{} c={c} s={s}: numeric {num} vs ρ′ {w}",
                        k.name()
                    );
                }
            }
        }
    }

    /// The weight is the IRLS weight ψ(r)/r of the scalar loss L(r) = ρ(r²)/2.
    #[test]
    fn weight_is_psi_over_r_numerically() {
        for k in Kernel::ALL {
            let c = k.default_scale();
            for s in grid(c) {
                let r = s.sqrt();
                let h = 1e-6 * (1.0 + r);
                if k.breakpoints(c).iter().any(|b| (r - b.sqrt()).abs() < 2.0 * h) {
                    continue;
                }
                let loss = |r: f64| k.rho(r * r, c) / 2.0;
                let psi = (loss(r + h) - loss(r - h)) / (2.0 * h);
                let w = k.weight(s, c);
                assert!(
                    (psi / r - w).abs() < 1e-5 * (1.0 + w),
                    "{} s={s}: ψ/r {} vs weight {w}",
                    k.name(),
                    psi / r
                );
            }
        }
    }

    #[test]
    fn rho_is_s_near_zero_weight_one_and_monotone() {
        for k in Kernel::ALL {
            let c = k.default_scale();
            assert_eq!(k.rho(0.0, c), 0.0, "{}", k.name());
            assert!((k.weight(0.0, c) - 1.0).abs() < 1e-15, "{}", k.name());
            let s = 1e-6;
            assert!((k.rho(s, c) / s - 1.0).abs() < 1e-5, "{}", k.name());
            let mut prev = 0.0;
            for s in grid(c) {
                let r = k.rho(s, c);
                assert!(r >= prev - 1e-12, "{}: ρ not non-decreasing at {s}", k.name());
                let w = k.weight(s, c);
                assert!((0.0..=1.0).contains(&w), "{}: weight {w} at {s}", k.name());
                prev = r;
            }
        }
    }

    #[test]
    fn rho_and_weight_continuous_at_breakpoints() {
        for k in [Kernel::Huber, Kernel::Tukey] {
            for c in [k.default_scale(), 0.7] {
                for b in k.breakpoints(c) {
                    let e = 1e-9 * b;
                    assert!((k.rho(b - e, c) - k.rho(b + e, c)).abs() < 1e-7, "{} ρ", k.name());
                    assert!(
                        (k.weight(b - e, c) - k.weight(b + e, c)).abs() < 1e-7,
                        "{} ρ′",
                        k.name()
                    );
                }
            }
        }
        // Tukey saturates at c²/3 with zero weight beyond c
        let c = Kernel::Tukey.default_scale();
        assert_eq!(Kernel::Tukey.rho(10.0 * c * c, c), c * c / 3.0);
        assert_eq!(Kernel::Tukey.weight(10.0 * c * c, c), 0.0);
    }

    #[test]
    fn names_round_trip() {
        for k in Kernel::ALL {
            assert_eq!(Kernel::from_name(k.name()), Some(k));
        }
        assert_eq!(Kernel::from_name("l2"), None);
    }

    #[test]
    fn documented_default_scales_are_the_kernels() {
        for k in Kernel::ALL {
            assert_eq!(
                kernel_default(k).parse::<f64>().unwrap(),
                k.default_scale(),
                "{}",
                k.name()
            );
        }
    }
}
