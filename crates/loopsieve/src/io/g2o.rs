//! The g2o format.
//!
//! - `VERTEX_SE2 id x y θ`
//! - `EDGE_SE2 i j dx dy dθ I11 I12 I13 I22 I23 I33`: the pose of `j` in the frame of `i`,
//!   and the upper triangle of the information matrix row by row in the order (x, y, θ).
//! - `VERTEX_SE3:QUAT id x y z qx qy qz qw` (w last; the quaternion is normalised)
//! - `EDGE_SE3:QUAT i j x y z qx qy qz qw` followed by the 21 values of the upper triangle of
//!   the 6×6 information matrix in the order (x, y, z, then the three rotation components of
//!   g2o's minimal quaternion parametrisation, which is the rotational part of
//!   [`crate::geometry::Pose::edge_error`]), taken as is.
//! - Priors (unary edges: the absolute pose or position of one vertex, error `err(Z⁻¹·X)`):
//!   `EDGE_PRIOR_SE2 v x y θ I11 I12 I13 I22 I23 I33`, `EDGE_PRIOR_SE2_XY v x y I11 I12 I22`
//!   (g2o's `EdgeSE2Prior`, `EdgeSE2XYPrior`); `EDGE_SE3_PRIOR v p x y z qx qy qz qw` + 21
//!   values and `EDGE_SE3_XYZ_PRIOR v p x y z I11 I12 I13 I22 I23 I33` (g2o's `EdgeSE3Prior`,
//!   `EdgeSE3XYZPrior`), where `p` is the id of a `PARAMS_SE3OFFSET p x y z qx qy qz qw` line,
//!   which must be the identity offset. A position prior's error is `t − z` (world frame): a pose
//!   prior with an identity rotation and a zero rotational information block.
//! - Vertigo's robust extensions (Sünderhauf's switchable constraints and Olson's max-mixtures as
//!   written by Vertigo's `generateDataset.py`): `VERTEX_SWITCH s value`,
//!   `EDGE_SWITCH_PRIOR s mean information`, `EDGE_SE2_SWITCHABLE i j s dx dy dθ` + 6 values,
//!   `EDGE_SE3_SWITCHABLE i j s x y z qx qy qz qw` + 21 values, `EDGE_SE2_MAXMIX i j weight dx dy
//!   dθ` + 6 values. Their edges are loop closures; the switch and the weight are kept in
//!   [`crate::Origin`]; switch vertices are not poses. Written back as plain g2o.
//! - `FIX id…` (handled by the shared reader).

use super::{push_fixed, push_values, upper_index, Fields, Record, INFO3_NAMES, INFO6_NAMES};
use crate::geometry::{Matrix, SE2, SE3};
use crate::graph::{AnyGraph, Origin};
use crate::Result;
use std::fmt::Write;

/// The tags this module reads.
pub const TAGS: [&str; 14] = [
    "VERTEX_SE2",
    "EDGE_SE2",
    "VERTEX_SE3:QUAT",
    "EDGE_SE3:QUAT",
    "EDGE_PRIOR_SE2",
    "EDGE_PRIOR_SE2_XY",
    "EDGE_SE3_PRIOR",
    "EDGE_SE3_XYZ_PRIOR",
    "PARAMS_SE3OFFSET",
    "VERTEX_SWITCH",
    "EDGE_SWITCH_PRIOR",
    "EDGE_SE2_SWITCHABLE",
    "EDGE_SE3_SWITCHABLE",
    "EDGE_SE2_MAXMIX",
];

/// True for a vertex or edge tag of g2o this module reads.
pub fn is_tag(tag: &str) -> bool {
    TAGS.contains(&tag)
}

const VERTEX_SE2: [&str; 4] = ["id", "x", "y", "theta"];
const EDGE_SE2: [&str; 11] = [
    "from", "to", "dx", "dy", "dtheta", "I11", "I12", "I13", "I22", "I23", "I33",
];
const VERTEX_SE3: [&str; 8] = ["id", "x", "y", "z", "qx", "qy", "qz", "qw"];
const EDGE_SE3: [&str; 30] = [
    "from", "to", "x", "y", "z", "qx", "qy", "qz", "qw", "I11", "I12", "I13", "I14", "I15", "I16", "I22",
    "I23", "I24", "I25", "I26", "I33", "I34", "I35", "I36", "I44", "I45", "I46", "I55", "I56", "I66",
];
const PRIOR_SE2: [&str; 10] = [
    "vertex", "x", "y", "theta", "I11", "I12", "I13", "I22", "I23", "I33",
];
const PRIOR_SE2_XY: [&str; 6] = ["vertex", "x", "y", "I11", "I12", "I22"];
const INFO2_NAMES: [&str; 3] = ["I11", "I12", "I22"];
const PRIOR_SE3: [&str; 30] = [
    "vertex",
    "parameter",
    "x",
    "y",
    "z",
    "qx",
    "qy",
    "qz",
    "qw",
    "I11",
    "I12",
    "I13",
    "I14",
    "I15",
    "I16",
    "I22",
    "I23",
    "I24",
    "I25",
    "I26",
    "I33",
    "I34",
    "I35",
    "I36",
    "I44",
    "I45",
    "I46",
    "I55",
    "I56",
    "I66",
];
const PRIOR_SE3_XYZ: [&str; 11] = [
    "vertex",
    "parameter",
    "x",
    "y",
    "z",
    "I11",
    "I12",
    "I13",
    "I22",
    "I23",
    "I33",
];
const PARAMS_SE3OFFSET: [&str; 8] = ["id", "x", "y", "z", "qx", "qy", "qz", "qw"];
const VERTEX_SWITCH: [&str; 2] = ["id", "value"];
const EDGE_SWITCH_PRIOR: [&str; 3] = ["switch", "mean", "information"];
const SWITCHABLE_SE2: [&str; 12] = [
    "from", "to", "switch", "dx", "dy", "dtheta", "I11", "I12", "I13", "I22", "I23", "I33",
];
const SWITCHABLE_SE3: [&str; 31] = [
    "from", "to", "switch", "x", "y", "z", "qx", "qy", "qz", "qw", "I11", "I12", "I13", "I14", "I15", "I16",
    "I22", "I23", "I24", "I25", "I26", "I33", "I34", "I35", "I36", "I44", "I45", "I46", "I55", "I56", "I66",
];
const MAXMIX_SE2: [&str; 12] = [
    "from", "to", "weight", "dx", "dy", "dtheta", "I11", "I12", "I13", "I22", "I23", "I33",
];

/// A planar pose-graph edge whose fields start at `at` (measurement, then the information).
fn edge2(f: &Fields, from: i64, to: i64, at: usize, origin: Origin) -> Result<Record> {
    let [x, y, th] = f.nums(at, &["dx", "dy", "dtheta"])?;
    let info = f.symmetric::<3>(at + 3, &INFO3_NAMES, |r, c| upper_index(3, r, c))?;
    Ok(Record::Edge2 {
        from,
        to,
        z: SE2::new(x, y, th),
        info,
        origin,
    })
}

/// A 3D edge whose fields start at `at` (x y z qx qy qz qw, then 21 information values).
fn edge3(f: &Fields, from: i64, to: i64, at: usize, origin: Origin) -> Result<Record> {
    let [x, y, z] = f.nums(at, &["x", "y", "z"])?;
    let rot = f.quaternion(at + 3, &["qx", "qy", "qz", "qw"])?;
    let info = f.symmetric::<6>(at + 7, &INFO6_NAMES, |r, c| upper_index(6, r, c))?;
    Ok(Record::Edge3 {
        from,
        to,
        z: SE3::new(nalgebra::Vector3::new(x, y, z), rot),
        info,
        origin,
    })
}

/// The record of one g2o line, or `None` when the tag is not a g2o vertex or edge tag.
pub(crate) fn parse(f: &Fields) -> Result<Option<Record>> {
    let record = match f.tag {
        "VERTEX_SE2" => {
            f.expect(&VERTEX_SE2)?;
            let id = f.id(0, "id")?;
            let [x, y, th] = f.nums(1, &["x", "y", "theta"])?;
            Record::Vertex2 {
                id,
                pose: SE2::new(x, y, th),
            }
        }
        "EDGE_SE2" => {
            f.expect(&EDGE_SE2)?;
            edge2(f, f.id(0, "from")?, f.id(1, "to")?, 2, Origin::Plain)?
        }
        "EDGE_PRIOR_SE2" => {
            f.expect(&PRIOR_SE2)?;
            let v = f.id(0, "vertex")?;
            let [x, y, th] = f.nums(1, &["x", "y", "theta"])?;
            let info = f.symmetric::<3>(4, &INFO3_NAMES, |r, c| upper_index(3, r, c))?;
            Record::Edge2 {
                from: v,
                to: v,
                z: SE2::new(x, y, th),
                info,
                origin: Origin::PosePrior { parameter: 0 },
            }
        }
        "EDGE_PRIOR_SE2_XY" => {
            f.expect(&PRIOR_SE2_XY)?;
            let v = f.id(0, "vertex")?;
            let [x, y] = f.nums(1, &["x", "y"])?;
            let block = f.symmetric::<2>(3, &INFO2_NAMES, |r, c| upper_index(2, r, c))?;
            let mut info = Matrix::<3>::zeros();
            info.fixed_view_mut::<2, 2>(0, 0).copy_from(&block);
            Record::Edge2 {
                from: v,
                to: v,
                z: SE2::new(x, y, 0.0),
                info,
                origin: Origin::PositionPrior { parameter: 0 },
            }
        }
        "EDGE_SE2_SWITCHABLE" => {
            f.expect(&SWITCHABLE_SE2)?;
            let (from, to) = (f.id(0, "from")?, f.id(1, "to")?);
            let origin = Origin::Switchable {
                switch: f.id(2, "switch")?,
                initial: f64::NAN, // the VERTEX_SWITCH line's, when the file is complete
                prior: None,
            };
            edge2(f, from, to, 3, origin)?
        }
        "EDGE_SE2_MAXMIX" => {
            f.expect(&MAXMIX_SE2)?;
            let (from, to) = (f.id(0, "from")?, f.id(1, "to")?);
            let weight = f.num(2, "weight")?;
            if !(weight > 0.0 && weight <= 1.0) {
                return Err(f.ctx.err(format!(
                    "field 3 (weight) of EDGE_SE2_MAXMIX is {weight}; expected the null hypothesis's \
                     weight in (0, 1] (Vertigo's default is 1e-7)"
                )));
            }
            edge2(f, from, to, 3, Origin::MaxMixture { weight })?
        }
        "VERTEX_SE3:QUAT" => {
            f.expect(&VERTEX_SE3)?;
            let id = f.id(0, "id")?;
            let [x, y, z] = f.nums(1, &["x", "y", "z"])?;
            let rot = f.quaternion(4, &["qx", "qy", "qz", "qw"])?;
            Record::Vertex3 {
                id,
                pose: SE3::new(nalgebra::Vector3::new(x, y, z), rot),
            }
        }
        "EDGE_SE3:QUAT" => {
            f.expect(&EDGE_SE3)?;
            edge3(f, f.id(0, "from")?, f.id(1, "to")?, 2, Origin::Plain)?
        }
        "EDGE_SE3_PRIOR" => {
            f.expect(&PRIOR_SE3)?;
            let v = f.id(0, "vertex")?;
            let parameter = f.id(1, "parameter")?;
            edge3(f, v, v, 2, Origin::PosePrior { parameter })?
        }
        "EDGE_SE3_XYZ_PRIOR" => {
            f.expect(&PRIOR_SE3_XYZ)?;
            let v = f.id(0, "vertex")?;
            let parameter = f.id(1, "parameter")?;
            let [x, y, z] = f.nums(2, &["x", "y", "z"])?;
            let block = f.symmetric::<3>(5, &INFO3_NAMES, |r, c| upper_index(3, r, c))?;
            let mut info = Matrix::<6>::zeros();
            info.fixed_view_mut::<3, 3>(0, 0).copy_from(&block);
            Record::Edge3 {
                from: v,
                to: v,
                z: SE3::new(
                    nalgebra::Vector3::new(x, y, z),
                    nalgebra::UnitQuaternion::identity(),
                ),
                info,
                origin: Origin::PositionPrior { parameter },
            }
        }
        "EDGE_SE3_SWITCHABLE" => {
            f.expect(&SWITCHABLE_SE3)?;
            let (from, to) = (f.id(0, "from")?, f.id(1, "to")?);
            let origin = Origin::Switchable {
                switch: f.id(2, "switch")?,
                initial: f64::NAN, // the VERTEX_SWITCH line's, when the file is complete
                prior: None,
            };
            edge3(f, from, to, 3, origin)?
        }
        "PARAMS_SE3OFFSET" => {
            f.expect(&PARAMS_SE3OFFSET)?;
            let id = f.id(0, "id")?;
            let [x, y, z] = f.nums(1, &["x", "y", "z"])?;
            let rot = f.quaternion(4, &["qx", "qy", "qz", "qw"])?;
            Record::Offset3 {
                id,
                pose: SE3::new(nalgebra::Vector3::new(x, y, z), rot),
            }
        }
        "VERTEX_SWITCH" => {
            f.expect(&VERTEX_SWITCH)?;
            Record::Switch {
                id: f.id(0, "id")?,
                value: f.num(1, "value")?,
            }
        }
        "EDGE_SWITCH_PRIOR" => {
            f.expect(&EDGE_SWITCH_PRIOR)?;
            let id = f.id(0, "switch")?;
            let mean = f.num(1, "mean")?;
            let information = f.num(2, "information")?;
            if information.is_nan() || information <= 0.0 {
                return Err(f.ctx.err(format!(
                    "field 3 (information) of EDGE_SWITCH_PRIOR is {information}; expected a positive \
                     information 1/σ² of the switch prior"
                )));
            }
            Record::SwitchPrior {
                id,
                mean,
                information,
            }
        }
        _ => return Ok(None),
    };
    Ok(Some(record))
}

/// Appends the upper triangle of `m`, row by row.
pub(crate) fn push_upper<const D: usize>(out: &mut String, m: &Matrix<D>) {
    for r in 0..D {
        for c in r..D {
            push_values(out, &[m[(r, c)]]);
        }
    }
}

/// The graph as g2o text: vertices in id order, `FIX` lines, in 3D a `PARAMS_SE3OFFSET` line
/// (identity) for every offset parameter the priors use, then the edges in graph order. Priors
/// are written under their own tags ([`Origin::PositionPrior`] as the position prior, any other
/// as the pose prior); Vertigo's switchable and max-mixture edges as plain edges.
pub(crate) fn write(graph: &AnyGraph, out: &mut String) {
    match graph {
        AnyGraph::Planar(g) => {
            for (id, p) in g.ids.iter().zip(&g.poses) {
                let _ = write!(out, "VERTEX_SE2 {id}");
                push_values(out, &[p.x, p.y, p.theta]);
                out.push('\n');
            }
            push_fixed(out, &g.ids, &g.fixed);
            for e in &g.edges {
                let z = &e.measurement;
                if e.is_prior() {
                    let v = g.ids[e.from];
                    if let Origin::PositionPrior { .. } = e.origin {
                        let _ = write!(out, "EDGE_PRIOR_SE2_XY {v}");
                        push_values(out, &[z.x, z.y]);
                        push_upper(out, &e.information.fixed_view::<2, 2>(0, 0).into_owned());
                    } else {
                        let _ = write!(out, "EDGE_PRIOR_SE2 {v}");
                        push_values(out, &[z.x, z.y, z.theta]);
                        push_upper(out, &e.information);
                    }
                    out.push('\n');
                    continue;
                }
                let _ = write!(out, "EDGE_SE2 {} {}", g.ids[e.from], g.ids[e.to]);
                push_values(out, &[z.x, z.y, z.theta]);
                push_upper(out, &e.information);
                out.push('\n');
            }
        }
        AnyGraph::Spatial(g) => {
            for (id, p) in g.ids.iter().zip(&g.poses) {
                let _ = write!(out, "VERTEX_SE3:QUAT {id}");
                push_values(out, &p.to_xyz_quat());
                out.push('\n');
            }
            push_fixed(out, &g.ids, &g.fixed);
            let mut parameters: Vec<i64> = g
                .edges
                .iter()
                .filter(|e| e.is_prior())
                .map(|e| prior_parameter(e.origin))
                .collect();
            parameters.sort_unstable();
            parameters.dedup();
            for p in parameters {
                let _ = writeln!(out, "PARAMS_SE3OFFSET {p} 0 0 0 0 0 0 1");
            }
            for e in &g.edges {
                if e.is_prior() {
                    let (v, p) = (g.ids[e.from], prior_parameter(e.origin));
                    if let Origin::PositionPrior { .. } = e.origin {
                        let _ = write!(out, "EDGE_SE3_XYZ_PRIOR {v} {p}");
                        push_values(out, &super::xyz(&e.measurement.t));
                        push_upper(out, &e.information.fixed_view::<3, 3>(0, 0).into_owned());
                    } else {
                        let _ = write!(out, "EDGE_SE3_PRIOR {v} {p}");
                        push_values(out, &e.measurement.to_xyz_quat());
                        push_upper(out, &e.information);
                    }
                    out.push('\n');
                    continue;
                }
                let _ = write!(out, "EDGE_SE3:QUAT {} {}", g.ids[e.from], g.ids[e.to]);
                push_values(out, &e.measurement.to_xyz_quat());
                push_upper(out, &e.information);
                out.push('\n');
            }
        }
    }
}

/// The offset-parameter id a 3D prior is written with (0 unless the file gave one).
fn prior_parameter(origin: Origin) -> i64 {
    match origin {
        Origin::PosePrior { parameter } | Origin::PositionPrior { parameter } => parameter,
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{random_graph2, random_graph3};
    use super::super::{read_str, write_string, Format, ReadOptions};
    use crate::geometry::testutil::Rng;
    use crate::graph::AnyGraph;

    fn round_trip(g: &AnyGraph) -> AnyGraph {
        let text = write_string(g, Format::G2o).unwrap();
        let r = read_str(&text, "rt.g2o", None, &ReadOptions::default()).unwrap();
        assert!(!r.initialized && r.warnings.is_empty());
        r.graph
    }

    #[test]
    fn g2o_2d_round_trip_is_exact() {
        let mut rng = Rng(21);
        for k in 0..20 {
            let g = AnyGraph::Planar(random_graph2(&mut rng, 2 + k, k));
            assert_eq!(round_trip(&g), g);
        }
    }

    #[test]
    fn g2o_3d_round_trip_is_exact() {
        let mut rng = Rng(22);
        for k in 0..20 {
            let g = AnyGraph::Spatial(random_graph3(&mut rng, 2 + k, k));
            let back = round_trip(&g);
            assert_eq!(back, g);
            // bit for bit, up to the sign of the quaternion (w ≥ 0 is written)
            let (AnyGraph::Spatial(a), AnyGraph::Spatial(b)) = (&g, &back) else {
                panic!()
            };
            for (p, q) in a.poses.iter().zip(&b.poses) {
                assert_eq!(
                    p.to_xyz_quat().map(f64::to_bits),
                    q.to_xyz_quat().map(f64::to_bits)
                );
            }
        }
    }

    #[test]
    fn g2o_writer_layout() {
        let text = "VERTEX_SE2 1 0.1 0.2 0.3\nVERTEX_SE2 0 0 0 0\nFIX 0\nEDGE_SE2 1 0 1 2 3 10 1 2 20 3 30\n";
        let r = read_str(text, "a.g2o", None, &ReadOptions::default()).unwrap();
        let out = write_string(&r.graph, Format::G2o).unwrap();
        assert_eq!(
            out,
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0.1 0.2 0.3\nFIX 0\nEDGE_SE2 1 0 1 2 3 10 1 2 20 3 30\n"
        );
        let text = "VERTEX_SE3:QUAT 4 1 2 3 0 0 -0.6 -0.8\n";
        let r = read_str(text, "a.g2o", None, &ReadOptions::default()).unwrap();
        // w ≥ 0 is written: the quaternion's sign flips
        assert_eq!(
            write_string(&r.graph, Format::G2o).unwrap(),
            "VERTEX_SE3:QUAT 4 1 2 3 -0 -0 0.6 0.8\n"
        );
    }
}
