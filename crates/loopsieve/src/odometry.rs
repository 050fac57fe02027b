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
#[derive(Clone)]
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
    /// The odometry edge of each step `k → k + 1` with its measurement and information, which
    /// [`Chain::extend`] checks before it keeps the prefix.
    steps: Vec<(usize, P, Matrix<D>)>,
}

impl<P: Pose<D>, const D: usize> Chain<P, D> {
    /// The chain of `graph`'s odometry edges; `who` names the caller in errors.
    pub(crate) fn new(graph: &PoseGraph<P, D>, who: &str) -> Result<Self> {
        Self::extend(graph, who, None)
    }

    /// [`Chain::new`], continuing `previous` (the chain of a graph this one grew from by appending:
    /// an online session's last update) where its steps are still `graph`'s — the same edge, the
    /// same measurement and information, bit for bit — so that only the poses added since are
    /// composed: the same chain, bit for bit, as [`Chain::new`] (each prefix entry depends only on
    /// the steps before it).
    pub(crate) fn extend(graph: &PoseGraph<P, D>, who: &str, previous: Option<Chain<P, D>>) -> Result<Self> {
        let n = graph.poses.len();
        let mut step: Vec<Option<usize>> = vec![None; n.saturating_sub(1)];
        for (k, e) in graph.edges.iter().enumerate() {
            if e.to == e.from + 1 && e.is_odometry() && step[e.from].is_none() {
                step[e.from] = Some(k);
            }
        }
        let same = |c: &Chain<P, D>| {
            c.x.len() <= n
                && c.steps.iter().enumerate().all(|(k, &(ek, z, info))| {
                    step[k] == Some(ek)
                        && graph.edges[ek].measurement == z
                        && graph.edges[ek].information == info
                })
        };
        if let Some(chain) = previous.filter(same) {
            return chain.grow(graph, who, &step);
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
        let chain = Chain {
            x,
            s,
            ad,
            ad_inv,
            m_inv,
            m,
            steps: Vec::with_capacity(n),
        };
        chain.grow(graph, who, &step)
    }

    /// Composes the steps from the chain's last pose to `graph`'s last (`step`: the odometry edge
    /// of each step).
    fn grow(mut self, graph: &PoseGraph<P, D>, who: &str, step: &[Option<usize>]) -> Result<Self> {
        let n = graph.poses.len();
        let (x, s, ad, ad_inv, m_inv) = (
            &mut self.x,
            &mut self.s,
            &mut self.ad,
            &mut self.ad_inv,
            self.m_inv,
        );
        for k in x.len() - 1..n.saturating_sub(1) {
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
            self.steps.push((ek, e.measurement, e.information));
        }
        Ok(self)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Vector, SE2, SE3};
    use crate::solve::testutil::synthetic;

    fn same<P: Pose<D>, const D: usize>(a: &Chain<P, D>, b: &Chain<P, D>) -> bool {
        let rows = |c: &Chain<P, D>| c.x.iter().map(|x| x.to_row()).collect::<Vec<_>>();
        rows(a) == rows(b) && a.s == b.s && a.ad == b.ad && a.ad_inv == b.ad_inv && a.steps == b.steps
    }

    /// The graph of the first `n` poses of `g` (its edges among them, in order).
    fn prefix<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, n: usize) -> PoseGraph<P, D> {
        let mut p = g.clone();
        p.poses.truncate(n);
        p.ids.truncate(n);
        p.edges.retain(|e| e.from < n && e.to < n);
        p
    }

    fn extended_is_fresh<P: Pose<D>, const D: usize>() {
        let (g, _) = synthetic::<P, D>(60, 7);
        let fresh = Chain::new(&g, "test").unwrap();
        for n in [1, 2, 25, 60] {
            let grown = Chain::extend(&g, "test", Some(Chain::new(&prefix(&g, n), "test").unwrap())).unwrap();
            assert!(same(&grown, &fresh), "{} from {n} poses", P::NAME);
        }
        // a step that changed since: composed afresh, not continued
        let mut changed = g.clone();
        let mut off = Vector::<D>::zeros();
        off[0] = 0.5;
        changed.edges[10].measurement = changed.edges[10].measurement.compose(&P::exp(&off));
        let from_old_prefix = |h: &PoseGraph<P, D>| {
            Chain::extend(h, "test", Some(Chain::new(&prefix(&g, 30), "test").unwrap()))
        };
        let grown = from_old_prefix(&changed).unwrap();
        assert!(same(&grown, &Chain::new(&changed, "test").unwrap()));
        assert!(!same(&grown, &fresh));
        changed.edges[10] = g.edges[10].clone();
        changed.edges[10].information *= 2.0;
        let grown = from_old_prefix(&changed).unwrap();
        assert!(same(&grown, &Chain::new(&changed, "test").unwrap()));
        // a longer chain than the graph (not a prefix): afresh
        let short = prefix(&g, 20);
        let grown = Chain::extend(&short, "test", Some(fresh.clone())).unwrap();
        assert!(same(&grown, &Chain::new(&short, "test").unwrap()));
    }

    #[test]
    fn an_extended_chain_is_the_fresh_one_bit_for_bit_2d_3d() {
        extended_is_fresh::<SE2, 3>();
        extended_is_fresh::<SE3, 6>();
    }
}
