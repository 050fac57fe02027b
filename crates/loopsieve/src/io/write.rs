//! Helpers shared by the writers: values in Rust's shortest round-trip representation,
//! `FIX` lines, and small pose conversions.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Appends ` v` for each value (shortest round-trip representation).
pub(crate) fn push_values(out: &mut String, values: &[f64]) {
    use std::fmt::Write;
    for v in values {
        let _ = write!(out, " {v}");
    }
}

/// A 3D pose's yaw quaternion for a planar angle.
pub(crate) fn yaw_quaternion(theta: f64) -> UnitQuaternion<f64> {
    let (s, c) = (0.5 * theta).sin_cos();
    UnitQuaternion::new_unchecked(Quaternion::new(c, 0.0, 0.0, s))
}

/// The `FIX` lines of a graph (one id per line).
pub(crate) fn push_fixed(out: &mut String, ids: &[i64], fixed: &[usize]) {
    use std::fmt::Write;
    for &k in fixed {
        let _ = writeln!(out, "FIX {}", ids[k]);
    }
}

/// The translation of a 3D pose as an array.
#[inline]
pub(crate) fn xyz(t: &Vector3<f64>) -> [f64; 3] {
    [t[0], t[1], t[2]]
}
