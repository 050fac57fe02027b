//! numpy arrays ⇄ engine graphs. 2D poses are rows `x y θ`; 3D poses are rows
//! `x y z qx qy qz qw`. Edge endpoints cross the boundary as file ids.

use loopsieve::geometry::Pose;
use loopsieve::geometry::{Matrix, SE2, SE3};
use loopsieve::graph::{AnyGraph, Edge, Origin, PoseGraph, Role};
use loopsieve::Error;
use nalgebra::Vector3;
use numpy::ndarray::{Array1, Array2, Array3, ArrayView2, ArrayView3};
use std::collections::HashMap;

pub fn poses_array(g: &AnyGraph) -> Array2<f64> {
    match g {
        AnyGraph::Planar(g) => {
            let mut a = Array2::zeros((g.poses.len(), 3));
            for (k, p) in g.poses.iter().enumerate() {
                a[[k, 0]] = p.x;
                a[[k, 1]] = p.y;
                a[[k, 2]] = p.theta;
            }
            a
        }
        AnyGraph::Spatial(g) => {
            let mut a = Array2::zeros((g.poses.len(), 7));
            for (k, p) in g.poses.iter().enumerate() {
                for (j, v) in p.to_xyz_quat().iter().enumerate() {
                    a[[k, j]] = *v;
                }
            }
            a
        }
    }
}

pub fn measurements_array(g: &AnyGraph) -> Array2<f64> {
    match g {
        AnyGraph::Planar(g) => {
            let mut a = Array2::zeros((g.edges.len(), 3));
            for (k, e) in g.edges.iter().enumerate() {
                a[[k, 0]] = e.measurement.x;
                a[[k, 1]] = e.measurement.y;
                a[[k, 2]] = e.measurement.theta;
            }
            a
        }
        AnyGraph::Spatial(g) => {
            let mut a = Array2::zeros((g.edges.len(), 7));
            for (k, e) in g.edges.iter().enumerate() {
                for (j, v) in e.measurement.to_xyz_quat().iter().enumerate() {
                    a[[k, j]] = *v;
                }
            }
            a
        }
    }
}

fn info_of<P, const D: usize>(edges: &[Edge<P, D>]) -> Array3<f64> {
    let mut a = Array3::zeros((edges.len(), D, D));
    for (k, e) in edges.iter().enumerate() {
        for r in 0..D {
            for c in 0..D {
                a[[k, r, c]] = e.information[(r, c)];
            }
        }
    }
    a
}

pub fn information_array(g: &AnyGraph) -> Array3<f64> {
    match g {
        AnyGraph::Planar(g) => info_of(&g.edges),
        AnyGraph::Spatial(g) => info_of(&g.edges),
    }
}

/// `(from, to)` of every edge, as vertex ids (`ids = true`) or as row indices of the poses.
pub fn edge_ends(g: &AnyGraph, ids: bool) -> (Array1<i64>, Array1<i64>) {
    fn ends<P, const D: usize>(g: &PoseGraph<P, D>, ids: bool) -> (Array1<i64>, Array1<i64>) {
        let name = |k: usize| if ids { g.ids[k] } else { k as i64 };
        (
            g.edges.iter().map(|e| name(e.from)).collect(),
            g.edges.iter().map(|e| name(e.to)).collect(),
        )
    }
    loopsieve::on_graph!(g, g => ends(g, ids))
}

pub fn ids_of(g: &AnyGraph) -> &[i64] {
    g.ids()
}

/// Every edge's role as its code (0 odometry, 1 loop closure, 2 known inlier, 3 prior).
pub fn role_codes(g: &AnyGraph) -> Vec<u8> {
    g.roles().into_iter().map(Role::code).collect()
}

/// Role codes as given by a caller, checked.
pub fn roles_from_codes(codes: &[u8]) -> Result<Vec<Role>, Error> {
    codes
        .iter()
        .enumerate()
        .map(|(k, &c)| {
            Role::from_code(c).ok_or_else(|| {
                bad(format!(
                    "edge {k}: role code {c} is not 0 (odometry), 1 (loop closure), 2 (known inlier) or 3 (prior)"
                ))
            })
        })
        .collect()
}

/// A copy of `g` with the given role codes.
pub fn with_roles(g: &AnyGraph, codes: &[u8]) -> Result<AnyGraph, Error> {
    let mut out = g.clone();
    out.set_roles(&roles_from_codes(codes)?)?;
    Ok(out)
}

pub fn fixed_of(g: &AnyGraph) -> Vec<i64> {
    let ids = ids_of(g);
    match g {
        AnyGraph::Planar(g) => g.fixed.iter().map(|&k| ids[k]).collect(),
        AnyGraph::Spatial(g) => g.fixed.iter().map(|&k| ids[k]).collect(),
    }
}

fn bad(msg: String) -> Error {
    Error::Graph(msg)
}

/// Row `k` of `a` (`x y z qx qy qz qw`) as a pose, with the reader's quaternion rules
/// (scaled before normalising; a norm below 1e-9 is an error).
fn se3_row(a: ArrayView2<f64>, k: usize, what: &str) -> Result<SE3, Error> {
    let q = loopsieve::io::unit_quaternion([a[[k, 3]], a[[k, 4]], a[[k, 5]], a[[k, 6]]]).map_err(|_| {
        bad(format!(
            "{what} row {k} has a zero-norm quaternion (or a non-finite one)"
        ))
    })?;
    Ok(SE3::new(Vector3::new(a[[k, 0]], a[[k, 1]], a[[k, 2]]), q))
}

/// Replaces the poses of `g` with the rows of `poses` (same layout as [`poses_array`]).
pub fn with_poses(g: &AnyGraph, poses: ArrayView2<f64>) -> Result<AnyGraph, Error> {
    let n = g.num_poses();
    let width = if g.dimension() == 2 { 3 } else { 7 };
    if poses.shape() != [n, width] {
        return Err(bad(format!(
            "poses must have shape ({n}, {width}), got {:?}",
            poses.shape()
        )));
    }
    if poses.iter().any(|v| !v.is_finite()) {
        return Err(bad("poses contain NaN or infinite values".into()));
    }
    Ok(match g {
        AnyGraph::Planar(g) => {
            let mut out = g.clone();
            for (k, p) in out.poses.iter_mut().enumerate() {
                *p = SE2::new(poses[[k, 0]], poses[[k, 1]], poses[[k, 2]]);
            }
            AnyGraph::Planar(out)
        }
        AnyGraph::Spatial(g) => {
            let mut out = g.clone();
            for (k, p) in out.poses.iter_mut().enumerate() {
                *p = se3_row(poses, k, "poses")?;
            }
            AnyGraph::Spatial(out)
        }
    })
}

/// Every edge's origin as a code: 0 plain, 1 pose prior, 2 position prior, 3 switchable (Vertigo),
/// 4 max-mixture (Vertigo).
pub fn origin_codes(g: &AnyGraph) -> Vec<u8> {
    g.origins()
        .into_iter()
        .map(|o| match o {
            Origin::Plain => 0,
            Origin::PosePrior { .. } => 1,
            Origin::PositionPrior { .. } => 2,
            Origin::Switchable { .. } => 3,
            Origin::MaxMixture { .. } => 4,
        })
        .collect()
}

/// Per edge Vertigo's values: switch id (−1 when none), the switch's initial value, its prior's
/// mean and information, the max-mixture weight (NaN when none).
pub fn vertigo_arrays(g: &AnyGraph) -> (Array1<i64>, Array2<f64>) {
    let origins = g.origins();
    let mut ids = Array1::from_elem(origins.len(), -1i64);
    let mut values = Array2::from_elem((origins.len(), 4), f64::NAN);
    for (k, o) in origins.into_iter().enumerate() {
        match o {
            Origin::Switchable {
                switch,
                initial,
                prior,
            } => {
                ids[k] = switch;
                values[[k, 0]] = initial;
                if let Some((mean, information)) = prior {
                    values[[k, 1]] = mean;
                    values[[k, 2]] = information;
                }
            }
            Origin::MaxMixture { weight } => values[[k, 3]] = weight,
            _ => {}
        }
    }
    (ids, values)
}

/// The origin of a prior given as arrays: a position prior when its measurement has the identity
/// rotation and its information no rotational rows or columns, else a pose prior.
fn prior_origin<P: Pose<D>, const D: usize>(z: &P, info: &Matrix<D>) -> Origin {
    let k = P::SPACE_DIM;
    let rotation_free = (0..D).all(|r| (0..D).all(|c| (r < k && c < k) || info[(r, c)] == 0.0));
    if rotation_free && P::log(z).iter().skip(k).all(|&v| v == 0.0) {
        Origin::PositionPrior { parameter: 0 }
    } else {
        Origin::PosePrior { parameter: 0 }
    }
}

fn build<P: Pose<D>, const D: usize>(
    ids: &[i64],
    poses: Vec<P>,
    from: &[i64],
    to: &[i64],
    meas: Vec<P>,
    info: ArrayView3<f64>,
    fixed: &[i64],
) -> Result<PoseGraph<P, D>, Error> {
    let mut order: Vec<usize> = (0..ids.len()).collect();
    order.sort_by_key(|&k| ids[k]);
    let sorted_ids: Vec<i64> = order.iter().map(|&k| ids[k]).collect();
    if let Some(w) = sorted_ids.windows(2).find(|w| w[0] == w[1]) {
        return Err(bad(format!("duplicate vertex id {}", w[0])));
    }
    let max = loopsieve::io::MAX_ID;
    if let Some(id) = sorted_ids.iter().find(|id| !(-max..=max).contains(*id)) {
        return Err(bad(format!(
            "vertex id {id} is outside ±2^53 (ids must be exact as TUM timestamps)"
        )));
    }
    let index: HashMap<i64, usize> = sorted_ids.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let look = |id: i64, what: &str, k: usize| {
        index
            .get(&id)
            .copied()
            .ok_or_else(|| bad(format!("edge {k}: {what} vertex {id} does not exist")))
    };
    let mut edges = Vec::with_capacity(from.len());
    for k in 0..from.len() {
        let (f, t) = (look(from[k], "source", k)?, look(to[k], "target", k)?);
        let raw = Matrix::<D>::from_fn(|r, c| info[[k, r, c]]);
        // asymmetry at rounding level (e.g. an inverted covariance) is symmetrised away
        let information = (raw + raw.transpose()) * 0.5;
        // an edge from a vertex to itself is a prior (its absolute pose); a position prior has
        // no rotational information, and its translation block must be positive definite
        let origin = if f == t {
            prior_origin(&meas[k], &information)
        } else {
            Origin::Plain
        };
        let mut checked = information;
        if let Origin::PositionPrior { .. } = origin {
            for r in P::SPACE_DIM..D {
                checked[(r, r)] = 1.0;
            }
        }
        if !raw.iter().all(|v| v.is_finite())
            || (raw - raw.transpose()).abs().max() > 1e-9 * raw.abs().max()
            || !loopsieve::io::is_spd(&checked)
        {
            return Err(bad(if f == t {
                format!(
                    "edge {k} (a prior on vertex {}): information matrix is not symmetric positive definite \
                     (a position prior: its translation block, with zero rotational rows and columns and an \
                     identity rotation)",
                    from[k]
                )
            } else {
                format!(
                    "edge {k} ({} → {}): information matrix is not symmetric positive definite",
                    from[k], to[k]
                )
            }));
        }
        edges.push(Edge {
            origin,
            ..Edge::new(f, t, meas[k], information)
        });
    }
    let mut fixed = fixed
        .iter()
        .map(|&id| {
            index
                .get(&id)
                .copied()
                .ok_or_else(|| bad(format!("fixed vertex {id} does not exist")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    fixed.sort_unstable();
    fixed.dedup();
    Ok(PoseGraph {
        ids: sorted_ids,
        poses: order.iter().map(|&k| poses[k]).collect(),
        edges,
        fixed,
    })
}

/// A graph from arrays (ids in any order; edges by vertex id, an edge from a vertex to itself a
/// prior; roles by the readers' rule unless role codes are given).
#[allow(clippy::too_many_arguments)]
pub fn from_arrays(
    dim: usize,
    ids: &[i64],
    poses: ArrayView2<f64>,
    from: &[i64],
    to: &[i64],
    meas: ArrayView2<f64>,
    info: ArrayView3<f64>,
    fixed: &[i64],
    roles: Option<&[u8]>,
) -> Result<AnyGraph, Error> {
    let (width, d) = match dim {
        2 => (3, 3),
        3 => (7, 6),
        _ => return Err(bad(format!("dimension must be 2 or 3, got {dim}"))),
    };
    let (n, m) = (ids.len(), from.len());
    if poses.shape() != [n, width] || to.len() != m || meas.shape() != [m, width] || info.shape() != [m, d, d]
    {
        return Err(bad(format!(
            "array shapes do not fit a {dim}D graph of {n} poses and {m} edges: poses {:?} (want ({n}, {width})), \
             to {} (want {m}), measurements {:?} (want ({m}, {width})), information {:?} (want ({m}, {d}, {d}))",
            poses.shape(),
            to.len(),
            meas.shape(),
            info.shape()
        )));
    }
    if poses.iter().chain(meas.iter()).any(|v| !v.is_finite()) {
        return Err(bad("poses or measurements contain NaN or infinite values".into()));
    }
    let mut g = if dim == 2 {
        let p = (0..n)
            .map(|k| SE2::new(poses[[k, 0]], poses[[k, 1]], poses[[k, 2]]))
            .collect();
        let z = (0..m)
            .map(|k| SE2::new(meas[[k, 0]], meas[[k, 1]], meas[[k, 2]]))
            .collect();
        AnyGraph::Planar(build::<SE2, 3>(ids, p, from, to, z, info, fixed)?)
    } else {
        let quat = se3_row;
        let p = (0..n)
            .map(|k| quat(poses, k, "poses"))
            .collect::<Result<Vec<_>, _>>()?;
        let z = (0..m)
            .map(|k| quat(meas, k, "measurements"))
            .collect::<Result<Vec<_>, _>>()?;
        AnyGraph::Spatial(build::<SE3, 6>(ids, p, from, to, z, info, fixed)?)
    };
    if let Some(codes) = roles {
        g.set_roles(&roles_from_codes(codes)?)?;
    }
    Ok(g)
}
