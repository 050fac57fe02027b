//! The odometry chain 0 → 1 → … → N−1 as a prefix structure: dead-reckoned poses and, to first
//! order, the covariance of the odometry between any two poses in O(1) (used by PCM's and CPS's
//! consistency tests).
//!
//! With the prefix poses `X_k = Z_0 ⋯ Z_{k−1}` and right perturbations `Z_k ⊞ δ_k`
//! (`Cov δ_k = M⁻¹ Σ_k M⁻ᵀ`, `M` the error's derivative at zero), moving every perturbation to the
//! left gives, to first order, `X_q ≈ Exp(g_q) X_q` with `g_q = Σ_{k<q} Ad(X_{k+1}) δ_k`, a sum of
//! independent terms. So `S_q = Cov g_q = Σ_{k<q} Ad(X_{k+1}) Cov δ_k Ad(X_{k+1})ᵀ` is a prefix sum,
//! and any segment's covariance is `S_hi − S_lo`. The right perturbation of `X_p⁻¹ X_q` is
//! `Ad(X_q⁻¹)(g_q − g_p)`. Adjoints come from the between Jacobians of [`crate::geometry`]: at zero
//! error `∂e/∂δ_from = −M Ad(Y⁻¹)` for the edge `I → Y`.

use crate::geometry::{Matrix, Pose};
use crate::graph::PoseGraph;
use crate::{Error, Result};
use nalgebra::Cholesky;

/// `Ad(Y)` in retract coordinates, from the between Jacobians: for the edge `I → Y⁻¹` measured as
/// `Y⁻¹`, `∂e/∂δ_from = −M Ad(Y)`.
pub(crate) fn adjoint<P: Pose<D>, const D: usize>(y: &P, m_inv: &Matrix<D>) -> Matrix<D> {
    let yi = y.inverse();
    let lin = P::linearize_edge(&P::identity(), &yi, &yi);
    -(m_inv * lin.j_from)
}

pub(crate) fn covariance_of<const D: usize>(
    information: &Matrix<D>,
    what: &dyn Fn() -> String,
) -> Result<Matrix<D>> {
    Cholesky::new(*information)
        .map(|c| c.inverse())
        .ok_or_else(|| Error::Graph(format!("the information of {} is not positive definite", what())))
}

/// The odometry chain with prefix poses, prefix covariances and adjoints, and the loop closures'
/// covariances.
pub(crate) struct Chain<P, const D: usize> {
    /// X_k = Z_0 ⋯ Z_{k−1}.
    pub(crate) x: Vec<P>,
    /// S_k = Cov g_k (global, retract coordinates).
    pub(crate) s: Vec<Matrix<D>>,
    /// Ad(X_k) and Ad(X_k⁻¹).
    pub(crate) ad: Vec<Matrix<D>>,
    pub(crate) ad_inv: Vec<Matrix<D>>,
    pub(crate) m_inv: Matrix<D>,
    /// M, the error's derivative with respect to `to` at zero error.
    pub(crate) m: Matrix<D>,
}

impl<P: Pose<D>, const D: usize> Chain<P, D> {
    /// The chain of `graph`'s odometry edges; `who` names the caller in errors.
    pub(crate) fn new(graph: &PoseGraph<P, D>, who: &str) -> Result<Self> {
        let n = graph.poses.len();
        let mut step: Vec<Option<usize>> = vec![None; n.saturating_sub(1)];
        for (k, e) in graph.edges.iter().enumerate() {
            if e.to == e.from + 1 && e.is_odometry() && step[e.from].is_none() {
                step[e.from] = Some(k);
            }
        }
        let m = P::linearize_edge(&P::identity(), &P::identity(), &P::identity()).j_to;
        let m_inv = m
            .try_inverse()
            .ok_or_else(|| Error::Graph(format!("{who}: singular error derivative")))?;
        let mut x = Vec::with_capacity(n);
        let mut s = Vec::with_capacity(n);
        let mut ad = Vec::with_capacity(n);
        let mut ad_inv = Vec::with_capacity(n);
        x.push(P::identity());
        s.push(Matrix::<D>::zeros());
        ad.push(Matrix::<D>::identity());
        ad_inv.push(Matrix::<D>::identity());
        for k in 0..n.saturating_sub(1) {
            let Some(ek) = step[k] else {
                return Err(Error::Graph(format!(
                    "{who} needs the odometry chain 0 → 1 → … → N−1 (an edge from every vertex id to the next): \
                     no odometry edge joins vertex {} to vertex {}{}",
                    graph.ids[k],
                    graph.ids[k] + 1,
                    if graph.ids[k + 1] != graph.ids[k] + 1 {
                        format!(" (the next vertex id is {})", graph.ids[k + 1])
                    } else {
                        String::new()
                    }
                )));
            };
            let e = &graph.edges[ek];
            let cov = covariance_of(&e.information, &|| format!("odometry edge {ek}"))?;
            let cov_delta = m_inv * cov * m_inv.transpose();
            let next = x[k].compose(&e.measurement);
            let a = adjoint(&next, &m_inv);
            let sk = s[k] + a * cov_delta * a.transpose();
            s.push(0.5 * (sk + sk.transpose()));
            ad_inv.push(adjoint(&next.inverse(), &m_inv));
            ad.push(a);
            x.push(next);
        }
        Ok(Chain {
            x,
            s,
            ad,
            ad_inv,
            m_inv,
            m,
        })
    }

    /// Cov(g_q − g_p) = |S_q − S_p|.
    pub(crate) fn segment(&self, p: usize, q: usize) -> Matrix<D> {
        if q >= p {
            self.s[q] - self.s[p]
        } else {
            self.s[p] - self.s[q]
        }
    }
}

impl<P: Pose<D>, const D: usize> Chain<P, D> {
    /// The odometry from pose `p` to pose `q` (`p < q`) as one relative measurement
    /// `X_p⁻¹ X_q` with its covariance in error coordinates, `M Ad(X_q⁻¹)(S_q − S_p) Ad(X_q⁻¹)ᵀ Mᵀ`.
    pub(crate) fn composed(&self, p: usize, q: usize) -> (P, Matrix<D>) {
        let z = self.x[p].between(&self.x[q]);
        let t = self.m * self.ad_inv[q];
        let cov = t * self.segment(p, q) * t.transpose();
        (z, 0.5 * (cov + cov.transpose()))
    }
}
