//! The χ² distribution: its CDF (the regularised lower incomplete gamma function) and its
//! quantile, for inlier thresholds at a confidence ("c² = χ²_p(d)").
//!
//! `ln Γ` is Stirling's series after shifting the argument above 10; `P(a, x)` is its power
//! series below `x = a + 1` and the continued fraction of `Q = 1 − P` above (the textbook
//! expansions, e.g. Abramowitz & Stegun 6.5.29 and 6.5.31); the quantile is a bisection on the
//! CDF, which is monotone, so it cannot diverge.

use std::f64::consts::PI;

/// `ln Γ(x)` for `x > 0` (relative error below 1e-14 for the arguments used here).
pub fn ln_gamma(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 || !x.is_finite() {
        return f64::NAN;
    }
    // lnΓ(x) = lnΓ(x + n) − ln(x (x+1) … (x+n−1)), with x + n ≥ 15
    let mut product = 1.0;
    let mut z = x;
    while z < 15.0 {
        product *= z;
        z += 1.0;
    }
    let shift = product.ln();
    let z2 = z * z;
    let series = 1.0 / (12.0 * z) - 1.0 / (360.0 * z * z2) + 1.0 / (1260.0 * z * z2 * z2)
        - 1.0 / (1680.0 * z * z2 * z2 * z2)
        + 1.0 / (1188.0 * z * z2 * z2 * z2 * z2);
    (z - 0.5) * z.ln() - z + 0.5 * (2.0 * PI).ln() + series - shift
}

/// The regularised lower incomplete gamma function `P(a, x) = γ(a, x) / Γ(a)`, `a > 0`, `x ≥ 0`.
pub fn gamma_p(a: f64, x: f64) -> f64 {
    if a.is_nan() || a <= 0.0 || x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return 0.0;
    }
    if x == f64::INFINITY {
        return 1.0;
    }
    let log_front = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // P = e^{−x} x^a / Γ(a+1) · Σ_n x^n / ((a+1)…(a+n))
        let mut term = 1.0 / a;
        let mut sum = term;
        let mut d = a;
        for _ in 0..10_000 {
            d += 1.0;
            term *= x / d;
            sum += term;
            if term.abs() < sum.abs() * 1e-17 {
                break;
            }
        }
        (sum.ln() + log_front).exp().min(1.0)
    } else {
        // Q = e^{−x} x^a / Γ(a) · 1/(x + 1 − a − 1(1−a)/(x + 3 − a − …)), modified Lentz
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        let q = (h.ln() + log_front).exp();
        (1.0 - q).clamp(0.0, 1.0)
    }
}

/// CDF of the χ² distribution with `dof` degrees of freedom.
pub fn chi2_cdf(x: f64, dof: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    gamma_p(0.5 * dof, 0.5 * x)
}

/// The `p`-quantile of the χ² distribution with `dof > 0` degrees of freedom, `0 < p < 1`:
/// the `x` with `chi2_cdf(x, dof) = p`. `None` outside those ranges.
pub fn chi2_quantile(p: f64, dof: f64) -> Option<f64> {
    if !(p > 0.0 && p < 1.0 && dof > 0.0 && dof.is_finite()) {
        return None;
    }
    let mut lo = 0.0;
    let mut hi = dof.max(1.0);
    while chi2_cdf(hi, dof) < p {
        lo = hi;
        hi *= 2.0;
        if hi > 1e300 {
            return None;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if chi2_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_known_values() {
        assert!((ln_gamma(1.0)).abs() < 1e-14);
        assert!((ln_gamma(0.5) - PI.sqrt().ln()).abs() < 1e-14);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
        assert!((ln_gamma(3.5) - (15.0 / 8.0 * PI.sqrt()).ln()).abs() < 1e-13);
        assert!((ln_gamma(100.0) - 359.134_205_369_575_4).abs() < 1e-10);
        assert!(ln_gamma(0.0).is_nan() && ln_gamma(-1.0).is_nan());
    }

    #[test]
    fn chi2_cdf_closed_forms() {
        // dof 2: 1 − e^{−x/2}; dof 1: erf(√(x/2)) at x = 1: 0.682689492137086
        for x in [0.01, 0.5, 1.0, 3.0, 10.0, 40.0] {
            let want = 1.0 - (-x / 2.0f64).exp();
            assert!((chi2_cdf(x, 2.0) - want).abs() < 1e-14, "{x}");
        }
        assert!((chi2_cdf(1.0, 1.0) - 0.682_689_492_137_086).abs() < 1e-13);
        assert_eq!(chi2_cdf(0.0, 3.0), 0.0);
        assert_eq!(chi2_cdf(f64::INFINITY, 3.0), 1.0);
    }

    #[test]
    fn chi2_quantile_known_values() {
        // standard tables (e.g. NIST/SEMATECH e-Handbook), four decimals
        let table = [
            (0.95, 3.0, 7.8147),
            (0.99, 3.0, 11.3449),
            (0.99, 6.0, 16.8119),
            (0.95, 6.0, 12.5916),
            (0.95, 1.0, 3.8415),
            (0.5, 2.0, 1.3863),
            (0.999, 6.0, 22.4577),
            (0.9, 3.0, 6.2514),
        ];
        for (p, d, want) in table {
            let x = chi2_quantile(p, d).unwrap();
            assert!((x - want).abs() < 6e-5, "χ²_{p}({d}) = {x}, table {want}");
            assert!((chi2_cdf(x, d) - p).abs() < 1e-12);
        }
        // dof 2 in closed form: −2 ln(1 − p)
        for p in [1e-6, 0.3, 0.99, 1.0 - 1e-6] {
            let x = chi2_quantile(p, 2.0).unwrap();
            let want = -2.0 * (1.0 - p).ln();
            assert!((x - want).abs() < 1e-8 * (1.0 + want), "{p}: {x} vs {want}");
        }
        for bad in [0.0, 1.0, -0.5, f64::NAN] {
            assert!(chi2_quantile(bad, 3.0).is_none());
        }
        assert!(chi2_quantile(0.5, 0.0).is_none());
    }
}
