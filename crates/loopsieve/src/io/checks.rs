//! Value checks shared by the readers (and the Python bindings): the id range, quaternion
//! normalisation (from [`crate::geometry`]), the symmetric-positive-definite test of information matrices, and the
//! index of an entry in a stored upper triangle.

pub use crate::geometry::se3::unit_quaternion;
use crate::geometry::Matrix;

/// Ids beyond this magnitude are refused: they could not be written exactly as TUM
/// timestamps (and overflow-prone arithmetic on ids, such as `id + 1`, stays safe).
pub const MAX_ID: i64 = 1 << 53;

/// Position of entry `(r, c)`, `r ≤ c`, in the row-by-row upper triangle of a `d×d` matrix.
#[inline]
pub(crate) fn upper_index(d: usize, r: usize, c: usize) -> usize {
    r * d - r * (r + 1) / 2 + c
}

/// True when `m` is symmetric and its Cholesky factorisation (of `m` scaled by its largest
/// entry, so that no product overflows) has only positive finite pivots.
pub fn is_spd<const D: usize>(m: &Matrix<D>) -> bool {
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return false;
    }
    let mut l = [[0.0f64; D]; D];
    for i in 0..D {
        for j in 0..=i {
            if m[(i, j)] != m[(j, i)] {
                return false;
            }
            let s = m[(i, j)] / scale - l[i][..j].iter().zip(&l[j][..j]).map(|(a, b)| a * b).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return false;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{assert_has, fails, read};
    use super::*;
    use crate::graph::AnyGraph;

    #[test]
    fn spd_check() {
        assert!(is_spd(&Matrix::<3>::identity()));
        assert!(!is_spd(&Matrix::<3>::zeros()));
        let mut m = Matrix::<3>::identity();
        m[(0, 1)] = 0.5;
        assert!(!is_spd(&m), "asymmetric");
        m[(1, 0)] = 0.5;
        assert!(is_spd(&m));
        m[(2, 2)] = f64::NAN;
        assert!(!is_spd(&m));
    }

    #[test]
    fn io_error_zero_quaternion() {
        let e = fails("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 0\n");
        assert_has(
            &e,
            &["t.g2o:2:", "quaternion", "(nearly) zero", "VERTEX_SE3:QUAT"],
        );
        assert_has(
            &fails("VERTEX_SE3:QUAT 0 0 0 0 1e-12 0 0 0\n"),
            &["t.g2o:1:", "(nearly) zero"],
        );
        // huge and tiny-but-fine quaternions are normalised without overflow
        let r =
            read("VERTEX_SE3:QUAT 0 0 0 0 0 0 1e300 1e300\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1e-5\n").unwrap();
        let AnyGraph::Spatial(g) = &r.graph else { panic!() };
        assert!((g.poses[0].rot.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(g.poses[1].rot.angle() < 1e-15);
        // non-finite quaternions are caught as numbers
        assert_has(
            &fails("VERTEX_SE3:QUAT 0 0 0 0 0 0 inf 1\n"),
            &["t.g2o:1:", "qz", "not finite"],
        );
    }
}
