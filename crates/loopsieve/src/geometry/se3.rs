//! SE(3): spatial rigid motions as a unit quaternion and a translation.

use super::{EdgeLinearization, Matrix, Pose, Vector};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// A spatial pose `(R, t)`; the rotation is a unit quaternion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SE3 {
    pub rot: UnitQuaternion<f64>,
    pub t: Vector3<f64>,
}

/// The skew-symmetric matrix `[v]×` with `[v]× w = v × w`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v[2], v[1], v[2], 0.0, -v[0], -v[1], v[0], 0.0)
}

/// `Exp(φ)` of SO(3), accurate for small angles.
pub fn so3_exp(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    let theta = phi.norm();
    let half = 0.5 * theta;
    // sin(θ/2)/θ with its series near 0
    let k = if theta < 1e-4 {
        0.5 - theta * theta / 48.0
    } else {
        half.sin() / theta
    };
    UnitQuaternion::new_unchecked(Quaternion::new(half.cos(), k * phi[0], k * phi[1], k * phi[2]))
}

/// SO(3)'s right Jacobian `J_r(φ)`: `Exp(φ + ε) = Exp(φ) Exp(J_r(φ) ε)` to first order,
/// `J_r = I − (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²`, with its series near 0.
pub fn so3_right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = skew(phi);
    let (a, b) = if theta < 1e-4 {
        let t2 = theta * theta;
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t2 = theta * theta;
        ((1.0 - theta.cos()) / t2, (theta - theta.sin()) / (t2 * theta))
    };
    Matrix3::identity() - k * a + k * k * b
}

/// `Log(R)` of SO(3), the rotation vector with angle in `[0, π]`; robust near identity and π.
pub fn so3_log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let n = v.norm();
    if n < 1e-8 {
        // θ ≈ 2n, φ ≈ 2 v / w (first order is exact to 1e-16 here)
        return v * (2.0 / w);
    }
    let theta = 2.0 * n.atan2(w);
    v * (theta / n)
}

/// Normalises `(qx, qy, qz, qw)`. A quaternion already unit to within 1e-14 in squared norm
/// is kept bit for bit (so that writing and re-reading a graph is exact); any other is
/// scaled by its largest component first (no overflow) and normalised through
/// [`SE3::from_xyz_quat`] (the readers' rule). Fails with the norm when it is below 1e-9.
pub fn unit_quaternion(q: [f64; 4]) -> std::result::Result<UnitQuaternion<f64>, f64> {
    let n2 = q.iter().map(|v| v * v).sum::<f64>();
    if (n2 - 1.0).abs() <= 1e-14 {
        return Ok(UnitQuaternion::new_unchecked(Quaternion::new(
            q[3], q[0], q[1], q[2],
        )));
    }
    let m = q.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let s = if m > 0.0 { q.map(|v| v / m) } else { q };
    let norm = m * s.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm.is_nan() || norm < 1e-9 {
        return Err(norm);
    }
    Ok(SE3::from_xyz_quat([0.0, 0.0, 0.0, s[0], s[1], s[2], s[3]]).rot)
}

impl SE3 {
    pub fn new(t: Vector3<f64>, rot: UnitQuaternion<f64>) -> Self {
        SE3 { rot, t }
    }
    /// From `x y z qx qy qz qw` (the quaternion is normalised).
    pub fn from_xyz_quat(v: [f64; 7]) -> Self {
        // scale by the largest component first so that no square overflows or underflows
        let m = v[3..].iter().fold(0.0f64, |a, x| a.max(x.abs()));
        let s = if m > 0.0 && m.is_finite() { 1.0 / m } else { 1.0 };
        let q = UnitQuaternion::from_quaternion(Quaternion::new(v[6] * s, v[3] * s, v[4] * s, v[5] * s));
        SE3 {
            rot: q,
            t: Vector3::new(v[0], v[1], v[2]),
        }
    }
    /// The rotation `R = Rz(yaw) · Ry(pitch) · Rx(roll)` (radians).
    pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(roll, pitch, yaw)
    }

    /// The yaw (rotation about z, radians) of the rotation: `atan2(2(wz + xy), 1 − 2(y² + z²))`.
    pub fn yaw(&self) -> f64 {
        let q = self.rot.quaternion();
        let (x, y, z, w) = (q.i, q.j, q.k, q.w);
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// `x y z qx qy qz qw` with `qw ≥ 0`.
    pub fn to_xyz_quat(&self) -> [f64; 7] {
        let q = if self.rot.w < 0.0 {
            -*self.rot.quaternion()
        } else {
            *self.rot.quaternion()
        };
        [self.t[0], self.t[1], self.t[2], q.i, q.j, q.k, q.w]
    }
}

/// `V(φ)` of the SE(3) exponential and its inverse.
fn v_matrix(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let th = th2.sqrt();
    let k = skew(phi);
    let (a, b) = if th < 1e-4 {
        (0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0)
    } else {
        ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
    };
    Matrix3::identity() + k * a + k * k * b
}

fn v_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let th = th2.sqrt();
    let k = skew(phi);
    // 1/θ² − cot(θ/2)/(2θ), finite on [0, π]
    let c = if th < 1e-4 {
        1.0 / 12.0 + th2 / 720.0
    } else {
        1.0 / th2 - 0.5 / (th * (0.5 * th).tan())
    };
    Matrix3::identity() - k * 0.5 + k * k * c
}

impl Pose<6> for SE3 {
    const NAME: &'static str = "SE3";
    const SPACE_DIM: usize = 3;
    const ROW: usize = 7;

    fn from_row(row: &[f64]) -> Option<Self> {
        let v = <[f64; 7]>::try_from(row).ok()?;
        if !v.iter().all(|x| x.is_finite()) {
            return None;
        }
        let q = unit_quaternion([v[3], v[4], v[5], v[6]]).ok()?;
        Some(SE3::new(Vector3::new(v[0], v[1], v[2]), q))
    }

    fn to_row(&self) -> Vec<f64> {
        self.to_xyz_quat().to_vec()
    }

    fn identity() -> Self {
        SE3 {
            rot: UnitQuaternion::identity(),
            t: Vector3::zeros(),
        }
    }

    fn compose(&self, o: &Self) -> Self {
        let q = self.rot * o.rot;
        // renormalise so that long compositions (dead reckoning) stay unit
        SE3 {
            rot: UnitQuaternion::new_normalize(*q.quaternion()),
            t: self.t + self.rot * o.t,
        }
    }

    fn inverse(&self) -> Self {
        let ri = self.rot.inverse();
        SE3 {
            rot: ri,
            t: -(ri * self.t),
        }
    }

    fn exp(xi: &Vector<6>) -> Self {
        let rho = Vector3::new(xi[0], xi[1], xi[2]);
        let phi = Vector3::new(xi[3], xi[4], xi[5]);
        SE3 {
            rot: so3_exp(&phi),
            t: v_matrix(&phi) * rho,
        }
    }

    fn log(&self) -> Vector<6> {
        let phi = so3_log(&self.rot);
        let rho = v_inverse(&phi) * self.t;
        Vector::<6>::new(rho[0], rho[1], rho[2], phi[0], phi[1], phi[2])
    }

    fn retract(&self, d: &Vector<6>) -> Self {
        let rho = Vector3::new(d[0], d[1], d[2]);
        let phi = Vector3::new(d[3], d[4], d[5]);
        let q = self.rot * so3_exp(&phi);
        SE3 {
            rot: UnitQuaternion::new_normalize(*q.quaternion()),
            t: self.t + self.rot * rho,
        }
    }

    fn local(&self, other: &Self) -> Vector<6> {
        let rho = self.rot.inverse() * (other.t - self.t);
        let phi = so3_log(&(self.rot.inverse() * other.rot));
        Vector::<6>::new(rho[0], rho[1], rho[2], phi[0], phi[1], phi[2])
    }

    fn retract_jacobian(delta: &Vector<6>) -> Matrix<6> {
        // ρ is added in X's frame, read in (X ⊞ δ)'s: Exp(φ)ᵀ; φ through SO(3)'s right Jacobian
        let phi = Vector3::new(delta[3], delta[4], delta[5]);
        let rt = so3_exp(&phi).inverse().to_rotation_matrix().into_inner();
        let mut m = Matrix::<6>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        m.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&so3_right_jacobian(&phi));
        m
    }

    fn edge_error(from: &Self, to: &Self, z: &Self) -> Vector<6> {
        let e = z.inverse().compose(&from.between(to));
        let q = e.rot.quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        Vector::<6>::new(e.t[0], e.t[1], e.t[2], s * q.i, s * q.j, s * q.k)
    }

    fn linearize_edge(from: &Self, to: &Self, z: &Self) -> EdgeLinearization<6> {
        let ri_t = from.rot.inverse().to_rotation_matrix().into_inner();
        let rz_t = z.rot.inverse().to_rotation_matrix().into_inner();
        let a = ri_t * (to.t - from.t);
        let qe = z.rot.inverse() * from.rot.inverse() * to.rot;
        let qe = qe.quaternion();
        let (w, v) = if qe.w < 0.0 {
            (-qe.w, -qe.imag())
        } else {
            (qe.w, qe.imag())
        };
        let re = UnitQuaternion::new_unchecked(*qe)
            .to_rotation_matrix()
            .into_inner();
        let et = rz_t * (a - z.t);
        let vx = skew(&v);
        let wi = Matrix3::identity() * w;

        let mut j_from = Matrix::<6>::zeros();
        let mut j_to = Matrix::<6>::zeros();
        j_from.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-rz_t));
        j_from.fixed_view_mut::<3, 3>(0, 3).copy_from(&(rz_t * skew(&a)));
        j_from
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(-(wi - vx) * rz_t * 0.5));
        j_to.fixed_view_mut::<3, 3>(0, 0).copy_from(&re);
        j_to.fixed_view_mut::<3, 3>(3, 3).copy_from(&((wi + vx) * 0.5));
        EdgeLinearization {
            error: Vector::<6>::new(et[0], et[1], et[2], v[0], v[1], v[2]),
            j_from,
            j_to,
        }
    }

    fn prior_error(x: &Self, z: &Self) -> Vector<6> {
        let e = z.inverse().compose(x);
        let q = e.rot.quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        Vector::<6>::new(e.t[0], e.t[1], e.t[2], s * q.i, s * q.j, s * q.k)
    }

    fn linearize_prior(x: &Self, z: &Self) -> (Vector<6>, Matrix<6>) {
        // t_E = R_zᵀ (t − t_z): ∂/∂ρ = R_zᵀ R = R_E; vec(q_E) of q_E = q_z⁻¹ q:
        // ∂/∂φ = ½ (w I + [v]×) (q_E = (w, v), w ≥ 0)
        let rz_t = z.rot.inverse().to_rotation_matrix().into_inner();
        let qe = z.rot.inverse() * x.rot;
        let qe = qe.quaternion();
        let (w, v) = if qe.w < 0.0 {
            (-qe.w, -qe.imag())
        } else {
            (qe.w, qe.imag())
        };
        let re = UnitQuaternion::new_unchecked(*qe)
            .to_rotation_matrix()
            .into_inner();
        let et = rz_t * (x.t - z.t);
        let mut j = Matrix::<6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&re);
        j.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&((Matrix3::identity() * w + skew(&v)) * 0.5));
        (Vector::<6>::new(et[0], et[1], et[2], v[0], v[1], v[2]), j)
    }

    fn position(&self) -> [f64; 3] {
        [self.t[0], self.t[1], self.t[2]]
    }

    fn error_difference(a: &Vector<6>, b: &Vector<6>) -> Vector<6> {
        a - b
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{assert_jacobians_match_numeric, assert_retract_jacobian, Rng};
    use super::*;
    use std::f64::consts::PI;

    fn random_axis(rng: &mut Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
            );
            if v.norm() > 0.1 && v.norm() <= 1.0 {
                return v.normalize();
            }
        }
    }

    fn random_pose(rng: &mut Rng, angle: f64) -> SE3 {
        let t = Vector3::new(
            rng.uniform(-10.0, 10.0),
            rng.uniform(-10.0, 10.0),
            rng.uniform(-10.0, 10.0),
        );
        SE3 {
            rot: so3_exp(&(random_axis(rng) * angle)),
            t,
        }
    }

    fn dist(a: &SE3, b: &SE3) -> f64 {
        (a.t - b.t).norm() + a.rot.angle_to(&b.rot)
    }

    #[test]
    fn local_inverts_retract_and_its_jacobian_matches_differences() {
        let mut rng = Rng(0x005e_ed6d);
        assert_retract_jacobian::<SE3, 6>(&mut rng, 0.8, 50);
        assert_retract_jacobian::<SE3, 6>(&mut rng, 1e-6, 10);
    }

    #[test]
    fn group_axioms() {
        let mut rng = Rng(5);
        for _ in 0..200 {
            let a = {
                let th = rng.uniform(0.0, PI);
                random_pose(&mut rng, th)
            };
            let b = {
                let th = rng.uniform(0.0, PI);
                random_pose(&mut rng, th)
            };
            let c = {
                let th = rng.uniform(0.0, PI);
                random_pose(&mut rng, th)
            };
            assert!(dist(&a.compose(&a.inverse()), &SE3::identity()) < 1e-12);
            assert!(dist(&a.compose(&b).compose(&c), &a.compose(&b.compose(&c))) < 1e-10);
            assert!(dist(&a.compose(&a.between(&b)), &b) < 1e-10);
        }
    }

    #[test]
    fn so3_exp_log_roundtrip_near_identity_and_pi() {
        let mut rng = Rng(9);
        for &angle in &[0.0, 1e-12, 1e-9, 1e-6, 1e-4, 0.3, 2.0, PI - 1e-4, PI - 1e-9] {
            for _ in 0..20 {
                let phi = random_axis(&mut rng) * angle;
                let back = so3_log(&so3_exp(&phi));
                assert!(
                    (back - phi).norm() < 1e-9 * (1.0 + angle),
                    "angle {angle}: {phi} vs {back}"
                );
            }
        }
    }

    #[test]
    fn se3_exp_log_roundtrip() {
        let mut rng = Rng(13);
        for &angle in &[0.0, 1e-10, 1e-5, 1.0, 3.0, PI - 1e-6] {
            for _ in 0..20 {
                let phi = random_axis(&mut rng) * angle;
                let rho = Vector3::new(
                    rng.uniform(-3.0, 3.0),
                    rng.uniform(-3.0, 3.0),
                    rng.uniform(-3.0, 3.0),
                );
                let xi = Vector::<6>::new(rho[0], rho[1], rho[2], phi[0], phi[1], phi[2]);
                let back = SE3::exp(&xi).log();
                assert!((back - xi).norm() < 1e-8, "angle {angle}: {xi} vs {back}");
            }
        }
    }

    #[test]
    fn quaternion_io_keeps_w_nonnegative_and_normalises() {
        let p = SE3::from_xyz_quat([1.0, 2.0, 3.0, 0.0, 0.0, 2.0, -2.0]);
        let v = p.to_xyz_quat();
        assert!(v[6] >= 0.0);
        let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
        assert!((n - 1.0).abs() < 1e-15);
    }

    #[test]
    fn analytic_jacobians_match_numeric() {
        let mut rng = Rng(77);
        let angles = [1e-9, 1e-5, 0.7, 2.5, PI - 1e-3, PI - 1e-7];
        for k in 0..300 {
            let a = random_pose(&mut rng, angles[k % angles.len()]);
            let b = random_pose(&mut rng, angles[(k / 6) % angles.len()]);
            let z = match k % 3 {
                // measurement near the truth: error near identity
                0 => a
                    .between(&b)
                    .compose(&SE3::exp(&Vector::<6>::new(0.01, -0.02, 0.03, 1e-3, 2e-3, -1e-3))),
                // error rotation near π (w of the error quaternion near 0, both signs)
                1 => a.between(&b).compose(&SE3 {
                    rot: so3_exp(&(random_axis(&mut rng) * (PI - 1e-2))),
                    t: Vector3::new(0.5, 0.1, -0.3),
                }),
                _ => random_pose(&mut rng, angles[(k / 3) % angles.len()]),
            };
            let lin = SE3::linearize_edge(&a, &b, &z);
            assert!((lin.error - SE3::edge_error(&a, &b, &z)).norm() < 1e-12);
            // The error is discontinuous where the error rotation is exactly π (w = 0 flips
            // the quaternion's sign); central differences straddling it are meaningless.
            let w = (z.inverse().compose(&a.between(&b))).rot.w.abs();
            if w < 1e-4 {
                continue;
            }
            assert_jacobians_match_numeric(&lin, &a, &b, &z, k);
        }
    }

    #[test]
    fn prior_error_is_the_edge_error_from_the_identity_and_its_jacobian_is_exact() {
        let mut rng = Rng(78);
        let angles = [1e-9, 1e-5, 0.7, 2.5, PI - 1e-3, PI - 1e-7];
        for k in 0..300 {
            let x = random_pose(&mut rng, angles[k % angles.len()]);
            let z = match k % 3 {
                0 => x.compose(&SE3::exp(&Vector::<6>::new(0.01, -0.02, 0.03, 1e-3, 2e-3, -1e-3))),
                1 => x.compose(&SE3 {
                    rot: so3_exp(&(random_axis(&mut rng) * (PI - 1e-2))),
                    t: Vector3::new(0.5, 0.1, -0.3),
                }),
                _ => random_pose(&mut rng, angles[(k / 3) % angles.len()]),
            };
            let (e, j) = SE3::linearize_prior(&x, &z);
            let binary = SE3::edge_error(&SE3::identity(), &x, &z);
            assert!((e - binary).norm() < 1e-12, "{e} vs {binary}");
            assert!(SE3::prior_error(&z, &z).norm() < 1e-15);
            if z.inverse().compose(&x).rot.w.abs() < 1e-4 {
                continue; // the error's sign flip at an error rotation of exactly π
            }
            let n = crate::geometry::numeric_prior_jacobian(&x, &z, 1e-6);
            assert!((j - n).abs().max() < 1e-6, "{k}: {j} vs {n}");
        }
    }
}
