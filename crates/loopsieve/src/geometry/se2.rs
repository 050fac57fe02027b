//! SE(2): planar rigid motions `(x, y, θ)`.

use super::{wrap_angle, EdgeLinearization, Matrix, Pose, Vector};
use nalgebra::{Matrix2, Vector2};

/// A planar pose; `theta` is kept in `(-π, π]` by every operation that produces one. Made by
/// [`SE2::new`] only, which also keeps `cos θ` and `sin θ`: an edge's error and Jacobians then
/// take no trigonometric function (its poses' and measurement's are computed once, when each is
/// made), which was a tenth of a 2D solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SE2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    cos: f64,
    sin: f64,
}

impl SE2 {
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        let theta = wrap_angle(theta);
        let (sin, cos) = theta.sin_cos();
        SE2 {
            x,
            y,
            theta,
            cos,
            sin,
        }
    }
    /// `R(θ)` from the kept cosine and sine.
    #[inline]
    fn r(&self) -> Matrix2<f64> {
        Matrix2::new(self.cos, -self.sin, self.sin, self.cos)
    }
    /// `R(θ_to − θ_from − θ_z)` from the three kept cosines and sines (angle differences).
    #[inline]
    fn r_error(from: &Self, to: &Self, z: &Self) -> Matrix2<f64> {
        let (c1, s1) = (
            to.cos * from.cos + to.sin * from.sin,
            to.sin * from.cos - to.cos * from.sin,
        );
        let (c, s) = (c1 * z.cos + s1 * z.sin, s1 * z.cos - c1 * z.sin);
        Matrix2::new(c, -s, s, c)
    }
    #[inline]
    fn t(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }
}

/// `(sin θ / θ, (1 − cos θ) / θ)` with their series near 0.
fn v_coefficients(theta: f64) -> (f64, f64) {
    if theta.abs() < 1e-4 {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, theta / 2.0 - theta * t2 / 24.0)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / theta)
    }
}

impl Pose<3> for SE2 {
    const NAME: &'static str = "SE2";
    const SPACE_DIM: usize = 2;
    const ROW: usize = 3;

    fn from_row(row: &[f64]) -> Option<Self> {
        let [x, y, theta] = <[f64; 3]>::try_from(row).ok()?;
        [x, y, theta]
            .iter()
            .all(|v| v.is_finite())
            .then(|| SE2::new(x, y, theta))
    }

    fn to_row(&self) -> Vec<f64> {
        vec![self.x, self.y, self.theta]
    }

    fn identity() -> Self {
        SE2::new(0.0, 0.0, 0.0)
    }

    fn compose(&self, o: &Self) -> Self {
        let (s, c) = (self.sin, self.cos);
        SE2::new(
            self.x + c * o.x - s * o.y,
            self.y + s * o.x + c * o.y,
            self.theta + o.theta,
        )
    }

    fn inverse(&self) -> Self {
        let (s, c) = (self.sin, self.cos);
        SE2::new(-c * self.x - s * self.y, s * self.x - c * self.y, -self.theta)
    }

    fn exp(xi: &Vector<3>) -> Self {
        let (a, b) = v_coefficients(xi[2]);
        SE2::new(a * xi[0] - b * xi[1], b * xi[0] + a * xi[1], xi[2])
    }

    fn log(&self) -> Vector<3> {
        let (a, b) = v_coefficients(self.theta);
        // V = [[a, -b], [b, a]], V⁻¹ = [[a, b], [-b, a]] / (a² + b²)
        let det = a * a + b * b;
        Vector::<3>::new(
            (a * self.x + b * self.y) / det,
            (-b * self.x + a * self.y) / det,
            self.theta,
        )
    }

    fn retract(&self, d: &Vector<3>) -> Self {
        let (s, c) = (self.sin, self.cos);
        SE2::new(
            self.x + c * d[0] - s * d[1],
            self.y + s * d[0] + c * d[1],
            self.theta + d[2],
        )
    }

    fn local(&self, other: &Self) -> Vector<3> {
        let (s, c) = (self.sin, self.cos);
        let (dx, dy) = (other.x - self.x, other.y - self.y);
        Vector::<3>::new(
            c * dx + s * dy,
            -s * dx + c * dy,
            wrap_angle(other.theta - self.theta),
        )
    }

    fn retract_jacobian(delta: &Vector<3>) -> Matrix<3> {
        // the translation is added in X's frame, read in (X ⊞ δ)'s: rotated by −δθ
        let (s, c) = delta[2].sin_cos();
        Matrix::<3>::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
    }

    fn edge_error(from: &Self, to: &Self, z: &Self) -> Vector<3> {
        let a = from.r().transpose() * (to.t() - from.t());
        let et = z.r().transpose() * (a - z.t());
        Vector::<3>::new(et[0], et[1], wrap_angle(to.theta - from.theta - z.theta))
    }

    fn linearize_edge(from: &Self, to: &Self, z: &Self) -> EdgeLinearization<3> {
        let ri_t = from.r().transpose();
        let rz_t = z.r().transpose();
        let a = ri_t * (to.t() - from.t());
        let et = rz_t * (a - z.t());
        let e_theta = wrap_angle(to.theta - from.theta - z.theta);
        // d e_t / d θ_i = −R_zᵀ·J·a with J the 90° rotation: J·a = (−a_y, a_x).
        let dth = -(rz_t * Vector2::new(-a[1], a[0]));
        let re = Self::r_error(from, to, z);
        let mut j_from = Matrix::<3>::zeros();
        let mut j_to = Matrix::<3>::zeros();
        j_from.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-rz_t));
        j_from[(0, 2)] = dth[0];
        j_from[(1, 2)] = dth[1];
        j_from[(2, 2)] = -1.0;
        j_to.fixed_view_mut::<2, 2>(0, 0).copy_from(&re);
        j_to[(2, 2)] = 1.0;
        EdgeLinearization {
            error: Vector::<3>::new(et[0], et[1], e_theta),
            j_from,
            j_to,
        }
    }

    fn prior_error(x: &Self, z: &Self) -> Vector<3> {
        let et = z.r().transpose() * (x.t() - z.t());
        Vector::<3>::new(et[0], et[1], wrap_angle(x.theta - z.theta))
    }

    fn linearize_prior(x: &Self, z: &Self) -> (Vector<3>, Matrix<3>) {
        // t_E = R_zᵀ (t − t_z): ∂/∂ρ = R_zᵀ R = R(θ − θ_z); θ_E = θ − θ_z: ∂/∂δθ = 1
        let mut j = Matrix::<3>::zeros();
        j.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&Self::r_error(z, x, &SE2::identity()));
        j[(2, 2)] = 1.0;
        (Self::prior_error(x, z), j)
    }

    fn position(&self) -> [f64; 3] {
        [self.x, self.y, 0.0]
    }

    fn error_difference(a: &Vector<3>, b: &Vector<3>) -> Vector<3> {
        Vector::<3>::new(a[0] - b[0], a[1] - b[1], wrap_angle(a[2] - b[2]))
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{assert_jacobians_match_numeric, assert_retract_jacobian, Rng};
    use super::*;
    use std::f64::consts::PI;

    fn random_pose(rng: &mut Rng, angle: f64) -> SE2 {
        SE2::new(rng.uniform(-10.0, 10.0), rng.uniform(-10.0, 10.0), angle)
    }

    fn close(a: &SE2, b: &SE2, tol: f64) -> bool {
        (a.x - b.x).abs() < tol && (a.y - b.y).abs() < tol && wrap_angle(a.theta - b.theta).abs() < tol
    }

    #[test]
    fn local_inverts_retract_and_its_jacobian_matches_differences() {
        let mut rng = Rng(0x005e_ed3d);
        assert_retract_jacobian::<SE2, 3>(&mut rng, 0.8, 50);
        assert_retract_jacobian::<SE2, 3>(&mut rng, 1e-6, 10);
    }

    #[test]
    fn group_axioms() {
        let mut rng = Rng(7);
        for _ in 0..200 {
            let a = {
                let th = rng.uniform(-PI, PI);
                random_pose(&mut rng, th)
            };
            let b = {
                let th = rng.uniform(-PI, PI);
                random_pose(&mut rng, th)
            };
            let c = {
                let th = rng.uniform(-PI, PI);
                random_pose(&mut rng, th)
            };
            assert!(close(&a.compose(&a.inverse()), &SE2::identity(), 1e-12));
            assert!(close(
                &a.compose(&b).compose(&c),
                &a.compose(&b.compose(&c)),
                1e-10
            ));
            assert!(close(&a.compose(&a.between(&b)), &b, 1e-10));
        }
    }

    #[test]
    fn exp_log_roundtrip() {
        let mut rng = Rng(11);
        let angles = [0.0, 1e-9, -1e-7, 1e-5, 0.5, -2.0, PI - 1e-9, -PI + 1e-6, 3.0];
        for &th in &angles {
            let xi = Vector::<3>::new(rng.uniform(-5.0, 5.0), rng.uniform(-5.0, 5.0), th);
            let back = SE2::exp(&xi).log();
            assert!((back - xi).norm() < 1e-9, "theta {th}: {xi:?} vs {back:?}");
        }
        // exp of a pure rotation is a rotation about the origin; exp of a pure translation is it.
        let p = SE2::exp(&Vector::<3>::new(1.0, 2.0, 0.0));
        assert!(close(&p, &SE2::new(1.0, 2.0, 0.0), 1e-15));
    }

    #[test]
    fn between_error_zero_at_measurement() {
        let mut rng = Rng(3);
        let a = random_pose(&mut rng, 2.0);
        let b = random_pose(&mut rng, -2.5);
        let e = SE2::edge_error(&a, &b, &a.between(&b));
        assert!(e.norm() < 1e-12);
    }

    #[test]
    fn prior_error_is_the_edge_error_from_the_identity_and_its_jacobian_is_exact() {
        let mut rng = Rng(43);
        let special = [PI - 1e-6, -PI + 1e-6, 1e-9, 0.0, PI / 2.0];
        for k in 0..300 {
            let th = if k % 3 == 0 {
                special[k / 3 % special.len()]
            } else {
                rng.uniform(-PI, PI)
            };
            let x = random_pose(&mut rng, th);
            // a prior near the pose (error angle near ±π for some) or anywhere
            let z = if k % 2 == 0 {
                x.compose(&SE2::new(0.3, -0.1, PI - 1e-4))
            } else {
                let th = rng.uniform(-PI, PI);
                random_pose(&mut rng, th)
            };
            let (e, j) = SE2::linearize_prior(&x, &z);
            let binary = SE2::edge_error(&SE2::identity(), &x, &z);
            assert!((e - binary).norm() < 1e-12, "{e} vs {binary}");
            assert!(SE2::prior_error(&z, &z).norm() < 1e-15);
            let n = crate::geometry::numeric_prior_jacobian(&x, &z, 1e-6);
            assert!((j - n).abs().max() < 1e-6, "{k}: {j} vs {n}");
        }
    }

    #[test]
    fn analytic_jacobians_match_numeric() {
        let mut rng = Rng(42);
        let special = [PI - 1e-6, -PI + 1e-6, 1e-9, 0.0, PI / 2.0];
        for k in 0..300 {
            let ang = |rng: &mut Rng, k: usize| {
                if k.is_multiple_of(3) {
                    special[k / 3 % special.len()]
                } else {
                    rng.uniform(-PI, PI)
                }
            };
            let a = {
                let th = ang(&mut rng, k);
                random_pose(&mut rng, th)
            };
            let b = {
                let th = ang(&mut rng, k + 1);
                random_pose(&mut rng, th)
            };
            // measurement close to or far from the truth, including an error angle near ±π
            let z = if k % 2 == 0 {
                a.between(&b).compose(&SE2::new(0.1, -0.2, PI - 1e-4))
            } else {
                {
                    let th = ang(&mut rng, k + 2);
                    random_pose(&mut rng, th)
                }
            };
            let lin = SE2::linearize_edge(&a, &b, &z);
            assert!((lin.error - SE2::edge_error(&a, &b, &z)).norm() < 1e-12);
            assert_jacobians_match_numeric(&lin, &a, &b, &z, k);
        }
    }
}
