//! PCM's consistency tests: a loop closure against the odometry, and two loop closures against
//! each other (the module docs of [`super`] give the formulas).

use crate::geometry::{Matrix, Pose, Vector};
use crate::graph::PoseGraph;
use crate::odometry::{adjoint, covariance_of, Chain};
use crate::Result;

/// One loop closure as PCM sees it.
pub(super) struct Lc<P, const D: usize> {
    pub(super) a: usize,
    pub(super) b: usize,
    pub(super) z: P,
    /// Σ_Z = Ω⁻¹ (error coordinates).
    pub(super) cov: Matrix<D>,
    /// G = X_a Z X_b⁻¹ (the global correction the loop closure implies) and Ad(G⁻¹).
    pub(super) g: P,
    pub(super) ad_g_inv: Matrix<D>,
    /// Ad(X_b) Cov δ_Z Ad(X_b)ᵀ: the measurement's covariance moved to the global frame at b.
    pub(super) cov_global: Matrix<D>,
}

impl<P: Pose<D>, const D: usize> Chain<P, D> {
    pub(super) fn loop_closure(&self, graph: &PoseGraph<P, D>, k: usize) -> Result<Lc<P, D>> {
        let e = &graph.edges[k];
        let cov = covariance_of(&e.information, &|| format!("loop closure {k}"))?;
        let cov_delta = self.m_inv * cov * self.m_inv.transpose();
        let g = self.x[e.from]
            .compose(&e.measurement)
            .compose(&self.x[e.to].inverse());
        let adb = self.ad[e.to];
        Ok(Lc {
            a: e.from,
            b: e.to,
            z: e.measurement,
            cov,
            g,
            ad_g_inv: adjoint(&g.inverse(), &self.m_inv),
            cov_global: adb * cov_delta * adb.transpose(),
        })
    }

    /// Loop error of `lc` against the odometry and its covariance.
    pub(super) fn odometry_error(&self, lc: &Lc<P, D>) -> (Vector<D>, Matrix<D>) {
        let p = self.x[lc.a].between(&self.x[lc.b]);
        let lin = P::linearize_edge(&P::identity(), &p, &lc.z);
        let t = lin.j_to * self.ad_inv[lc.b];
        (lin.error, lc.cov + t * self.segment(lc.a, lc.b) * t.transpose())
    }

    /// Error of `i` against the cycle through `j`, and its covariance (see the module docs).
    pub(super) fn pair_error(&self, i: &Lc<P, D>, j: &Lc<P, D>) -> (Vector<D>, Matrix<D>) {
        let (a, b, c, d) = (i.a, i.b, j.a, j.b);
        // P = X_a⁻¹ X_c Z_j X_d⁻¹ X_b = X_a⁻¹ G_j X_b
        let w = j.g.compose(&self.x[b]);
        let p = self.x[a].between(&w);
        let lin = P::linearize_edge(&P::identity(), &p, &i.z);
        // δ_P = Ad(X_b⁻¹) [Ad(G_j⁻¹)(g_c − g_a) + (g_b − g_d) + Ad(X_d) δ_j]
        let ag = j.ad_g_inv;
        let x1 = self.segment(a, c);
        let y1 = self.segment(d, b);
        let mut inner = ag * x1 * ag.transpose() + y1 + j.cov_global;
        // cross-covariance of g_c − g_a and g_b − g_d over the shared odometry
        let (lo1, hi1, s1) = if a <= c { (a, c, 1.0) } else { (c, a, -1.0) };
        let (lo2, hi2, s2) = if d <= b { (d, b, 1.0) } else { (b, d, -1.0) };
        let (lo, hi) = (lo1.max(lo2), hi1.min(hi2));
        if lo < hi {
            let k = (self.s[hi] - self.s[lo]) * (s1 * s2);
            let agk = ag * k;
            inner += agk + agk.transpose();
        }
        let t = lin.j_to * self.ad_inv[b];
        (lin.error, i.cov + t * inner * t.transpose())
    }
}

/// `eᵀ Σ⁻¹ e` (+∞ when Σ is not positive definite): `‖L⁻¹ e‖²` with `L Lᵀ` the Cholesky
/// factorisation of `(Σ + Σᵀ) / 2` (the pairwise tests run it m²/2 times; nalgebra's
/// factorisation and full solve took a third of their time).
pub(super) fn mahalanobis2<const D: usize>(e: &Vector<D>, cov: &Matrix<D>) -> f64 {
    // row by row (Cholesky–Banachiewicz), each row's forward substitution with it
    let mut l = [[0.0f64; D]; D];
    let mut y = [0.0f64; D];
    let mut v = 0.0;
    for i in 0..D {
        let (earlier, rest) = l.split_at_mut(i);
        let row = &mut rest[0];
        for (j, lj) in earlier.iter().enumerate() {
            let s: f64 = row[..j].iter().zip(&lj[..j]).map(|(a, b)| a * b).sum();
            row[j] = (0.5 * (cov[(i, j)] + cov[(j, i)]) - s) / lj[j];
        }
        let d = cov[(i, i)] - row[..i].iter().map(|x| x * x).sum::<f64>();
        if d.is_nan() || d <= 0.0 {
            return f64::INFINITY;
        }
        row[i] = d.sqrt();
        let r = e[i] - row[..i].iter().zip(&y[..i]).map(|(a, b)| a * b).sum::<f64>();
        y[i] = r / row[i];
        v += y[i] * y[i];
    }
    if v.is_nan() {
        f64::INFINITY
    } else {
        v
    }
}
