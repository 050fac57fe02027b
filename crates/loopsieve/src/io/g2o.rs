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
//! - `FIX id…` (handled by the shared reader).

use super::{push_fixed, push_values, upper_index, Fields, Record, INFO3_NAMES, INFO6_NAMES};
use crate::geometry::{Matrix, SE2, SE3};
use crate::graph::AnyGraph;
use crate::Result;
use std::fmt::Write;

/// The tags this module reads.
pub const TAGS: [&str; 4] = ["VERTEX_SE2", "EDGE_SE2", "VERTEX_SE3:QUAT", "EDGE_SE3:QUAT"];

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
            let from = f.id(0, "from")?;
            let to = f.id(1, "to")?;
            let [x, y, th] = f.nums(2, &["dx", "dy", "dtheta"])?;
            let info = f.symmetric::<3>(5, &INFO3_NAMES, |r, c| upper_index(3, r, c))?;
            Record::Edge2 {
                from,
                to,
                z: SE2::new(x, y, th),
                info,
            }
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
            let from = f.id(0, "from")?;
            let to = f.id(1, "to")?;
            let [x, y, z] = f.nums(2, &["x", "y", "z"])?;
            let rot = f.quaternion(5, &["qx", "qy", "qz", "qw"])?;
            let info = f.symmetric::<6>(9, &INFO6_NAMES, |r, c| upper_index(6, r, c))?;
            Record::Edge3 {
                from,
                to,
                z: SE3::new(nalgebra::Vector3::new(x, y, z), rot),
                info,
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

/// The graph as g2o text: vertices in id order, `FIX` lines, edges in graph order.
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
            for e in &g.edges {
                let _ = write!(out, "EDGE_SE3:QUAT {} {}", g.ids[e.from], g.ids[e.to]);
                push_values(out, &e.measurement.to_xyz_quat());
                push_upper(out, &e.information);
                out.push('\n');
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{random_graph2, random_graph3};
    use super::super::{read_str, write_string, Format, ReadOptions};
    use crate::geometry::testutil::Rng;
    use crate::graph::AnyGraph;

    fn round_trip(g: &AnyGraph) -> AnyGraph {
        let text = write_string(g, Format::G2o);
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
        let out = write_string(&r.graph, Format::G2o);
        assert_eq!(
            out,
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0.1 0.2 0.3\nFIX 0\nEDGE_SE2 1 0 1 2 3 10 1 2 20 3 30\n"
        );
        let text = "VERTEX_SE3:QUAT 4 1 2 3 0 0 -0.6 -0.8\n";
        let r = read_str(text, "a.g2o", None, &ReadOptions::default()).unwrap();
        // w ≥ 0 is written: the quaternion's sign flips
        assert_eq!(
            write_string(&r.graph, Format::G2o),
            "VERTEX_SE3:QUAT 4 1 2 3 -0 -0 0.6 0.8\n"
        );
    }
}
