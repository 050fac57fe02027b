//! Pose rows ⇄ the engine's geometry, for the metrics and the outlier injection (Python does
//! no pose algebra of its own). 2D rows are `x y θ`; 3D rows are `x y z qx qy qz qw`.

use loopsieve::geometry::{Pose, SE2, SE3};
use loopsieve::Error;
use numpy::ndarray::{Array2, Array3, ArrayView2, ArrayView3};

fn rows_of(a: &ArrayView2<f64>) -> Result<usize, Error> {
    match a.shape()[1] {
        3 => Ok(2),
        7 => Ok(3),
        w => Err(Error::Graph(format!(
            "pose rows must have 3 (x y θ) or 7 (x y z qx qy qz qw) columns, got {w}"
        ))),
    }
}

fn se2(a: &ArrayView2<f64>, k: usize) -> SE2 {
    SE2::new(a[[k, 0]], a[[k, 1]], a[[k, 2]])
}

fn se3(a: &ArrayView2<f64>, k: usize) -> SE3 {
    SE3::from_xyz_quat(std::array::from_fn(|j| a[[k, j]]))
}

/// The inverse of every row (the same relative pose read from the other end).
pub fn invert(a: ArrayView2<f64>) -> Result<Array2<f64>, Error> {
    let dim = rows_of(&a)?;
    let mut out = Array2::zeros(a.raw_dim());
    for k in 0..a.shape()[0] {
        if dim == 2 {
            let p = SE2::new(a[[k, 0]], a[[k, 1]], a[[k, 2]]).inverse();
            out.row_mut(k).assign(&numpy::ndarray::arr1(&[p.x, p.y, p.theta]));
        } else {
            let p = se3(&a, k).inverse().to_xyz_quat();
            out.row_mut(k).assign(&numpy::ndarray::arr1(&p));
        }
    }
    Ok(out)
}

/// `a[k] ∘ b[k]` for every row (the pose `b` given in the frame of `a`, expressed in the frame
/// `a` is given in); either side may be a single row, which is then used for every row of the other.
pub fn compose(a: ArrayView2<f64>, b: ArrayView2<f64>) -> Result<Array2<f64>, Error> {
    let dim = rows_of(&a)?;
    if rows_of(&b)? != dim {
        return Err(Error::Graph(format!(
            "cannot compose {}-column rows with {}-column rows",
            a.shape()[1],
            b.shape()[1]
        )));
    }
    let (na, nb) = (a.shape()[0], b.shape()[0]);
    if na != nb && na != 1 && nb != 1 {
        return Err(Error::Graph(format!(
            "cannot compose {na} rows with {nb} rows (give equal counts, or one row for all)"
        )));
    }
    let n = if na == 1 { nb } else { na };
    let mut out = Array2::zeros((n, a.shape()[1]));
    for k in 0..n {
        let (ka, kb) = (if na == 1 { 0 } else { k }, if nb == 1 { 0 } else { k });
        if dim == 2 {
            let p = se2(&a, ka).compose(&se2(&b, kb));
            out.row_mut(k).assign(&numpy::ndarray::arr1(&[p.x, p.y, p.theta]));
        } else {
            let p = se3(&a, ka).compose(&se3(&b, kb)).to_xyz_quat();
            out.row_mut(k).assign(&numpy::ndarray::arr1(&p));
        }
    }
    Ok(out)
}

/// The rotation matrix of every row: (N, 2, 2) or (N, 3, 3).
pub fn rotations(a: ArrayView2<f64>) -> Result<Array3<f64>, Error> {
    let dim = rows_of(&a)?;
    let n = a.shape()[0];
    let mut out = Array3::zeros((n, dim, dim));
    for k in 0..n {
        if dim == 2 {
            let (s, c) = a[[k, 2]].sin_cos();
            out[[k, 0, 0]] = c;
            out[[k, 0, 1]] = -s;
            out[[k, 1, 0]] = s;
            out[[k, 1, 1]] = c;
        } else {
            let r = se3(&a, k).rot.to_rotation_matrix().into_inner();
            for i in 0..3 {
                for j in 0..3 {
                    out[[k, i, j]] = r[(i, j)];
                }
            }
        }
    }
    Ok(out)
}

/// The yaw of every 3D row (2D rows: θ).
pub fn yaw(a: ArrayView2<f64>) -> Result<Vec<f64>, Error> {
    let dim = rows_of(&a)?;
    Ok((0..a.shape()[0])
        .map(|k| if dim == 2 { a[[k, 2]] } else { se3(&a, k).yaw() })
        .collect())
}

/// Quaternions `qx qy qz qw` (w ≥ 0) of `R = Rz(yaw) · Ry(pitch) · Rx(roll)` for rows
/// `roll pitch yaw`.
pub fn quaternions_from_rpy(a: ArrayView2<f64>) -> Result<Array2<f64>, Error> {
    if a.shape()[1] != 3 {
        return Err(Error::Graph(format!(
            "rows must be roll pitch yaw (3 columns), got {}",
            a.shape()[1]
        )));
    }
    let mut out = Array2::zeros((a.shape()[0], 4));
    for k in 0..a.shape()[0] {
        let q = SE3::rotation_from_rpy(a[[k, 0]], a[[k, 1]], a[[k, 2]]);
        let p = SE3::new(nalgebra::Vector3::zeros(), q).to_xyz_quat();
        out.row_mut(k).assign(&numpy::ndarray::arr1(&p[3..]));
    }
    Ok(out)
}

/// `qx qy qz qw` (w ≥ 0, the engine's convention) of (N, 3, 3) rotation matrices, which the caller
/// has checked to be rotations (nalgebra's conversion, accurate near π).
pub fn quaternions_from_matrices(a: ArrayView3<f64>) -> Result<Array2<f64>, Error> {
    if a.shape()[1] != 3 || a.shape()[2] != 3 {
        return Err(Error::Graph(format!(
            "rotation matrices must be (N, 3, 3), got (N, {}, {})",
            a.shape()[1],
            a.shape()[2]
        )));
    }
    let mut out = Array2::zeros((a.shape()[0], 4));
    for k in 0..a.shape()[0] {
        let m = nalgebra::Matrix3::from_fn(|i, j| a[[k, i, j]]);
        let r = nalgebra::Rotation3::from_matrix_unchecked(m);
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
        let p = SE3::new(nalgebra::Vector3::zeros(), q).to_xyz_quat();
        out.row_mut(k).assign(&numpy::ndarray::arr1(&p[3..]));
    }
    Ok(out)
}
