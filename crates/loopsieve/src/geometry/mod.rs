//! Lie groups of rigid motions with the between-error of a pose-graph edge and its
//! analytic Jacobians.
//!
//! Conventions (see `docs/conventions.md`):
//! - tangent vectors put translation first: SE(2) `(x, y, θ)`, SE(3) `(x, y, z, φx, φy, φz)`;
//! - the solver perturbs a pose on the right: `X ⊞ δ = (R·Exp(φ), t + R·ρ)`;
//! - the edge error is g2o's: `E = Z⁻¹·(Xᵢ⁻¹·Xⱼ)`, `e = (t_E, θ_E)` in 2D and
//!   `e = (t_E, vec(q_E))` in 3D (vector part of the unit quaternion with `w ≥ 0`).

pub mod se2;
pub mod se3;

pub use se2::SE2;
pub use se3::SE3;

use nalgebra::{SMatrix, SVector};
use std::fmt::Debug;

/// A column vector of the tangent space (or of an edge error).
pub type Vector<const D: usize> = SVector<f64, D>;
/// A square matrix of tangent dimension (information matrices, Jacobian blocks).
pub type Matrix<const D: usize> = SMatrix<f64, D, D>;

/// The between-error of an edge at the current estimate, with its Jacobians with respect
/// to the right perturbations of both poses.
#[derive(Clone, Copy, Debug)]
pub struct EdgeLinearization<const D: usize> {
    pub error: Vector<D>,
    pub j_from: Matrix<D>,
    pub j_to: Matrix<D>,
}

/// A rigid-motion group usable as a pose-graph vertex; `D` is its tangent dimension.
pub trait Pose<const D: usize>: Copy + Clone + Debug + PartialEq + Send + Sync + 'static {
    /// `"SE2"` or `"SE3"`.
    const NAME: &'static str;
    /// Spatial dimension: 2 or 3.
    const SPACE_DIM: usize;

    fn identity() -> Self;
    /// `self · other`.
    fn compose(&self, other: &Self) -> Self;
    fn inverse(&self) -> Self;
    /// `self⁻¹ · other`: `other` expressed in the frame of `self`.
    fn between(&self, other: &Self) -> Self {
        self.inverse().compose(other)
    }
    /// The group exponential of a tangent vector (translation first).
    fn exp(xi: &Vector<D>) -> Self;
    /// The group logarithm; inverse of [`Pose::exp`] for rotation angles in `[0, π)`.
    fn log(&self) -> Vector<D>;
    /// The solver's update `X ⊞ δ = (R·Exp(φ), t + R·ρ)`.
    fn retract(&self, delta: &Vector<D>) -> Self;
    /// The inverse of [`Pose::retract`]: `δ` with `self ⊞ δ = other` (rotation angle of
    /// `self⁻¹ other` in `[0, π]`).
    fn local(&self, other: &Self) -> Vector<D>;
    /// `M(δ)` with `X ⊞ (δ + ε) = (X ⊞ δ) ⊞ (M(δ) ε)` to first order in `ε`: it maps a
    /// perturbation in `X`'s tangent to one in `(X ⊞ δ)`'s (a Jacobian taken at `X ⊞ δ`, times
    /// `M(δ)`, is the Jacobian with respect to `δ`).
    fn retract_jacobian(delta: &Vector<D>) -> Matrix<D>;
    /// g2o's between-error of measurement `z` on the edge `from → to`.
    fn edge_error(from: &Self, to: &Self, z: &Self) -> Vector<D>;
    /// Error and analytic Jacobians with respect to `from` and `to`.
    fn linearize_edge(from: &Self, to: &Self, z: &Self) -> EdgeLinearization<D>;
    /// g2o's error of a prior (unary edge) with measurement `z` on the pose `x`: the error of
    /// `E = Z⁻¹·X` (g2o's `EdgeSE2Prior` / `EdgeSE3Prior` with an identity offset), which is
    /// [`Pose::edge_error`] with `from` the identity.
    fn prior_error(x: &Self, z: &Self) -> Vector<D>;
    /// The prior's error and its analytic Jacobian with respect to the right perturbation of `x`.
    fn linearize_prior(x: &Self, z: &Self) -> (Vector<D>, Matrix<D>);
    /// Position as a 3-vector (z = 0 in 2D).
    fn position(&self) -> [f64; 3];
    /// Width of a pose row: 3 (`x y θ`, radians) or 7 (`x y z qx qy qz qw`).
    const ROW: usize;
    /// The pose of a row of [`Pose::ROW`] numbers (the caller checks the width); `None` when a
    /// number is not finite or (3D) the quaternion's norm is below the readers' limit.
    fn from_row(row: &[f64]) -> Option<Self>;
    /// The row of the pose (3D: `qw ≥ 0`).
    fn to_row(&self) -> Vec<f64>;
    /// Difference of two errors, with angle components wrapped where the group needs it
    /// (used by numeric differentiation and tests).
    fn error_difference(a: &Vector<D>, b: &Vector<D>) -> Vector<D>;
}

/// Wraps an angle to `(-π, π]`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    if a > -PI && a <= PI {
        return a;
    }
    let mut r = (a + PI).rem_euclid(2.0 * PI) - PI;
    if r <= -PI {
        r += 2.0 * PI;
    }
    r
}

/// Numerically differentiated edge Jacobians (central differences of step `h` through
/// [`Pose::retract`]). Used to check the analytic ones.
pub fn numeric_edge_jacobians<P: Pose<D>, const D: usize>(
    from: &P,
    to: &P,
    z: &P,
    h: f64,
) -> (Matrix<D>, Matrix<D>) {
    let mut j_from = Matrix::<D>::zeros();
    let mut j_to = Matrix::<D>::zeros();
    for k in 0..D {
        let mut d = Vector::<D>::zeros();
        d[k] = h;
        let plus = P::edge_error(&from.retract(&d), to, z);
        let minus = P::edge_error(&from.retract(&(-d)), to, z);
        j_from.set_column(k, &(P::error_difference(&plus, &minus) / (2.0 * h)));
        let plus = P::edge_error(from, &to.retract(&d), z);
        let minus = P::edge_error(from, &to.retract(&(-d)), z);
        j_to.set_column(k, &(P::error_difference(&plus, &minus) / (2.0 * h)));
    }
    (j_from, j_to)
}

/// Numerically differentiated Jacobian of [`Pose::prior_error`] (central differences of step
/// `h` through [`Pose::retract`]). Used to check the analytic one.
pub fn numeric_prior_jacobian<P: Pose<D>, const D: usize>(x: &P, z: &P, h: f64) -> Matrix<D> {
    let mut j = Matrix::<D>::zeros();
    for k in 0..D {
        let mut d = Vector::<D>::zeros();
        d[k] = h;
        let plus = P::prior_error(&x.retract(&d), z);
        let minus = P::prior_error(&x.retract(&(-d)), z);
        j.set_column(k, &(P::error_difference(&plus, &minus) / (2.0 * h)));
    }
    j
}

#[cfg(test)]
pub(crate) mod testutil {
    /// A small deterministic generator for tests (xorshift64*), so tests need no crate.
    pub struct Rng(pub u64);
    impl Rng {
        pub fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        /// Uniform in [lo, hi).
        pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
        }
        /// `Exp` of a tangent vector with components uniform in [−scale, scale): pose noise.
        pub fn pose_noise<P: super::Pose<D>, const D: usize>(&mut self, scale: f64) -> P {
            let mut v = super::Vector::<D>::zeros();
            for k in 0..D {
                v[k] = self.uniform(-scale, scale);
            }
            P::exp(&v)
        }
    }

    /// Asserts [`super::Pose::local`] inverts [`super::Pose::retract`] and that
    /// [`super::Pose::retract_jacobian`] is the derivative of `X ⊞ (δ + ε)` in `ε`, seen through
    /// an edge's error: `J_from(X ⊞ δ) M(δ)` equals central differences of
    /// `ε ↦ e(X ⊞ (δ + ε), to, z)`, on `n` random cases with `|δ|` up to `scale` per component.
    pub fn assert_retract_jacobian<P: super::Pose<D>, const D: usize>(rng: &mut Rng, scale: f64, n: usize) {
        for case in 0..n {
            let x: P = rng.pose_noise(3.0);
            let to: P = rng.pose_noise(3.0);
            let z: P = rng.pose_noise(3.0);
            let mut delta = super::Vector::<D>::zeros();
            for k in 0..D {
                delta[k] = rng.uniform(-scale, scale);
            }
            let moved = x.retract(&delta);
            let back = x.local(&moved);
            assert!(
                (back - delta).abs().max() < 1e-9,
                "local {case}: {back} vs {delta}"
            );
            let m = P::retract_jacobian(&delta);
            let lin = P::linearize_edge(&moved, &to, &z);
            let analytic = lin.j_from * m;
            let h = 1e-6;
            for k in 0..D {
                let (mut dp, mut dm) = (delta, delta);
                dp[k] += h;
                dm[k] -= h;
                let ep = P::edge_error(&x.retract(&dp), &to, &z);
                let em = P::edge_error(&x.retract(&dm), &to, &z);
                let col = P::error_difference(&ep, &em) / (2.0 * h);
                for r in 0..D {
                    assert!(
                        (analytic[(r, k)] - col[r]).abs() < 1e-6,
                        "retract Jacobian {case} ({r}, {k}): {} vs {}",
                        analytic[(r, k)],
                        col[r]
                    );
                }
            }
        }
    }

    /// Asserts that the analytic edge Jacobians `lin` equal central differences at
    /// `(from, to, z)` to 1e-6 (`case` labels the failure).
    pub fn assert_jacobians_match_numeric<P: super::Pose<D>, const D: usize>(
        lin: &super::EdgeLinearization<D>,
        from: &P,
        to: &P,
        z: &P,
        case: usize,
    ) {
        let (nf, nt) = super::numeric_edge_jacobians(from, to, z, 1e-6);
        assert!(
            (lin.j_from - nf).abs().max() < 1e-6,
            "from {case}: {} vs {}",
            lin.j_from,
            nf
        );
        assert!(
            (lin.j_to - nt).abs().max() < 1e-6,
            "to {case}: {} vs {}",
            lin.j_to,
            nt
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
        assert_eq!(wrap_angle(0.3), 0.3);
    }
}
