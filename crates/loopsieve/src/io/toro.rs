//! The TORO format (`.graph`).
//!
//! - `VERTEX2 id x y θ` (also the tag `VERTEX`)
//! - `EDGE2 i j dx dy dθ` (also the tag `EDGE`) followed by six information values in the
//!   order **I11 I12 I22 I33 I13 I23** (xx, xy, yy, θθ, xθ, yθ): unlike g2o's row-by-row
//!   order, the θθ entry comes before the off-diagonal θ entries.
//! - `VERTEX3 id x y z roll pitch yaw`
//! - `EDGE3 i j x y z roll pitch yaw` followed by the 21 values of the upper triangle of the
//!   6×6 information matrix, row by row, in the order (x, y, z, roll, pitch, yaw).
//!
//! Angles are ZYX Euler angles, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`, converted to and from
//! quaternions ([`quaternion_from_rpy`], [`rpy_from_quaternion`]).
//!
//! **3D information is mapped to first order.** TORO's 3D information refers to errors in
//! (x, y, z, roll, pitch, yaw); ours to (x, y, z, vec(q)) with vec(q) the vector part of the
//! error quaternion ([`crate::geometry`]). Near a zero error the Euler-angle error is the
//! rotation vector φ and vec(q) ≈ φ/2, so `e_toro ≈ J·e_ours` with `J = diag(I, 2I)` and the
//! reader uses `Ω = Jᵀ Ω_toro J`: the rotation block ×4, the translation–rotation block ×2.
//! The writer divides them back (powers of two, so a round trip is exact). The 2D
//! information is converted exactly (it is only reordered).

use super::{push_fixed, push_values, upper_index, xyz, Fields, Record, INFO6_NAMES};
use crate::geometry::{Matrix, SE2, SE3};
use crate::graph::{AnyGraph, Origin};
use crate::Result;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::fmt::Write;

/// The tags this module reads.
pub const TAGS: [&str; 6] = ["VERTEX2", "EDGE2", "VERTEX", "EDGE", "VERTEX3", "EDGE3"];

/// True for a vertex or edge tag of TORO.
pub fn is_tag(tag: &str) -> bool {
    TAGS.contains(&tag)
}

const VERTEX2: [&str; 4] = ["id", "x", "y", "theta"];
/// TORO's 2D information order.
const INFO2_NAMES: [&str; 6] = ["I11", "I12", "I22", "I33", "I13", "I23"];
const EDGE2: [&str; 11] = [
    "from", "to", "dx", "dy", "dtheta", "I11", "I12", "I22", "I33", "I13", "I23",
];
const VERTEX3: [&str; 7] = ["id", "x", "y", "z", "roll", "pitch", "yaw"];
const EDGE3: [&str; 29] = [
    "from", "to", "x", "y", "z", "roll", "pitch", "yaw", "I11", "I12", "I13", "I14", "I15", "I16", "I22",
    "I23", "I24", "I25", "I26", "I33", "I34", "I35", "I36", "I44", "I45", "I46", "I55", "I56", "I66",
];

/// Position of the 2D information entry `(r, c)`, `r ≤ c`, in TORO's order
/// I11 I12 I22 I33 I13 I23.
pub(crate) fn info2_slot(r: usize, c: usize) -> usize {
    match (r, c) {
        (0, 0) => 0,
        (0, 1) => 1,
        (1, 1) => 2,
        (2, 2) => 3,
        (0, 2) => 4,
        _ => 5, // (1, 2)
    }
}

/// The entries `(r, c)` of the 2D information in TORO's file order.
const INFO2_ORDER: [(usize, usize); 6] = [(0, 0), (0, 1), (1, 1), (2, 2), (0, 2), (1, 2)];

/// `Rz(yaw)·Ry(pitch)·Rx(roll)` as a unit quaternion.
pub fn quaternion_from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    let q = Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    );
    UnitQuaternion::new_normalize(q)
}

/// `(roll, pitch, yaw)` with `R = Rz(yaw)·Ry(pitch)·Rx(roll)`, pitch in `[-π/2, π/2]`.
/// Accurate to rounding away from gimbal lock (pitch = ±π/2, where roll and yaw are not
/// separately defined).
pub fn rpy_from_quaternion(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let r = q.to_rotation_matrix().into_inner();
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let pitch = (-r[(2, 0)]).atan2(r[(0, 0)].hypot(r[(1, 0)]));
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    [roll, pitch, yaw]
}

fn pose3(f: &Fields, start: usize) -> Result<SE3> {
    let [x, y, z, roll, pitch, yaw] = f.nums(start, &["x", "y", "z", "roll", "pitch", "yaw"])?;
    Ok(SE3::new(
        Vector3::new(x, y, z),
        quaternion_from_rpy(roll, pitch, yaw),
    ))
}

/// The record of one TORO line, or `None` when the tag is not a TORO tag.
pub(crate) fn parse(f: &Fields) -> Result<Option<Record>> {
    let record = match f.tag {
        "VERTEX2" | "VERTEX" => {
            f.expect(&VERTEX2)?;
            let id = f.id(0, "id")?;
            let [x, y, th] = f.nums(1, &["x", "y", "theta"])?;
            Record::Vertex2 {
                id,
                pose: SE2::new(x, y, th),
            }
        }
        "EDGE2" | "EDGE" => {
            f.expect(&EDGE2)?;
            let from = f.id(0, "from")?;
            let to = f.id(1, "to")?;
            let [x, y, th] = f.nums(2, &["dx", "dy", "dtheta"])?;
            let info = f.symmetric::<3>(5, &INFO2_NAMES, info2_slot)?;
            Record::Edge2 {
                from,
                to,
                z: SE2::new(x, y, th),
                info,
                origin: Origin::Plain,
            }
        }
        "VERTEX3" => {
            f.expect(&VERTEX3)?;
            let id = f.id(0, "id")?;
            Record::Vertex3 {
                id,
                pose: pose3(f, 1)?,
            }
        }
        "EDGE3" => {
            f.expect(&EDGE3)?;
            let from = f.id(0, "from")?;
            let to = f.id(1, "to")?;
            let z = pose3(f, 2)?;
            let info = f.symmetric::<6>(8, &INFO6_NAMES, |r, c| upper_index(6, r, c))?;
            Record::Edge3 {
                from,
                to,
                z,
                info: rpy_to_quaternion_information(&info, 2.0),
                origin: Origin::Plain,
            }
        }
        _ => return Ok(None),
    };
    Ok(Some(record))
}

/// `Jᵀ Ω J` with `J = diag(I, k·I)`: the rotation block scaled by k², the cross blocks by k
/// (k = 2 reads TORO's Euler-angle information, k = ½ writes it; see the module docs).
fn rpy_to_quaternion_information(info: &Matrix<6>, k: f64) -> Matrix<6> {
    Matrix::<6>::from_fn(|r, c| {
        let f = match (r >= 3, c >= 3) {
            (false, false) => 1.0,
            (true, true) => k * k,
            _ => k,
        };
        info[(r, c)] * f
    })
}

fn push_pose3(out: &mut String, p: &SE3) {
    push_values(out, &xyz(&p.t));
    push_values(out, &rpy_from_quaternion(&p.rot));
}

/// The graph as TORO text: vertices in id order, `FIX` lines, edges in graph order.
pub(crate) fn write(graph: &AnyGraph, out: &mut String) {
    match graph {
        AnyGraph::Planar(g) => {
            for (id, p) in g.ids.iter().zip(&g.poses) {
                let _ = write!(out, "VERTEX2 {id}");
                push_values(out, &[p.x, p.y, p.theta]);
                out.push('\n');
            }
            push_fixed(out, &g.ids, &g.fixed);
            for e in &g.edges {
                let z = &e.measurement;
                let _ = write!(out, "EDGE2 {} {}", g.ids[e.from], g.ids[e.to]);
                push_values(out, &[z.x, z.y, z.theta]);
                for (r, c) in INFO2_ORDER {
                    push_values(out, &[e.information[(r, c)]]);
                }
                out.push('\n');
            }
        }
        AnyGraph::Spatial(g) => {
            for (id, p) in g.ids.iter().zip(&g.poses) {
                let _ = write!(out, "VERTEX3 {id}");
                push_pose3(out, p);
                out.push('\n');
            }
            push_fixed(out, &g.ids, &g.fixed);
            for e in &g.edges {
                let _ = write!(out, "EDGE3 {} {}", g.ids[e.from], g.ids[e.to]);
                push_pose3(out, &e.measurement);
                super::g2o::push_upper(out, &rpy_to_quaternion_information(&e.information, 0.5));
                out.push('\n');
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{random_graph2, random_graph3, random_quaternion};
    use super::super::{read_str, write_string, Format, ReadOptions};
    use super::*;
    use crate::geometry::testutil::Rng;
    use crate::graph::{Edge, Graph2};
    use std::f64::consts::PI;

    fn read(text: &str, label: &str) -> AnyGraph {
        let r = read_str(text, label, None, &ReadOptions::default()).unwrap();
        assert!(!r.initialized && r.warnings.is_empty());
        r.graph
    }

    #[test]
    fn toro_info_order_tables_agree() {
        for (k, &(r, c)) in INFO2_ORDER.iter().enumerate() {
            assert_eq!(info2_slot(r, c), k);
        }
    }

    #[test]
    fn toro_2d_round_trip_is_exact() {
        let mut rng = Rng(31);
        for k in 0..20 {
            let g = AnyGraph::Planar(random_graph2(&mut rng, 2 + k, k));
            let text = write_string(&g, Format::Toro).unwrap();
            assert!(text.starts_with("VERTEX2 "));
            assert_eq!(read(&text, "rt.graph"), g);
        }
    }

    #[test]
    fn toro_3d_round_trip_within_1e_12() {
        let mut rng = Rng(32);
        for k in 0..20 {
            let AnyGraph::Spatial(mut g) = AnyGraph::Spatial(random_graph3(&mut rng, 2 + k, k)) else {
                unreachable!()
            };
            // stay away from gimbal lock, where roll and yaw are not separately defined
            for p in g
                .poses
                .iter_mut()
                .chain(g.edges.iter_mut().map(|e| &mut e.measurement))
            {
                while rpy_from_quaternion(&p.rot)[1].abs() > 1.4 {
                    p.rot = random_quaternion(&mut rng);
                }
            }
            let g = AnyGraph::Spatial(g);
            let text = write_string(&g, Format::Toro).unwrap();
            assert!(text.starts_with("VERTEX3 "));
            let (AnyGraph::Spatial(a), AnyGraph::Spatial(b)) = (&g, &read(&text, "rt.graph")) else {
                panic!("expected 3D graphs")
            };
            assert_eq!((&a.ids, &a.fixed), (&b.ids, &b.fixed));
            let close = |p: &SE3, q: &SE3| (p.t - q.t).norm() < 1e-12 && p.rot.angle_to(&q.rot) < 1e-12;
            assert!(a.poses.iter().zip(&b.poses).all(|(p, q)| close(p, q)));
            for (e, f) in a.edges.iter().zip(&b.edges) {
                assert_eq!((e.from, e.to, e.information), (f.from, f.to, f.information));
                assert!(close(&e.measurement, &f.measurement));
            }
        }
    }

    #[test]
    fn rpy_conversion_is_zyx() {
        let (r, p, y) = (0.3, -0.4, 2.5);
        let q = quaternion_from_rpy(r, p, y);
        let ax =
            |v: Vector3<f64>, a: f64| UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(v), a);
        let expected = ax(Vector3::z(), y) * ax(Vector3::y(), p) * ax(Vector3::x(), r);
        assert!(q.angle_to(&expected) < 1e-15);
        let back = rpy_from_quaternion(&q);
        assert!((back[0] - r).abs() < 1e-14 && (back[1] - p).abs() < 1e-14 && (back[2] - y).abs() < 1e-14);
        // pure yaw is the planar angle
        let q = quaternion_from_rpy(0.0, 0.0, PI - 0.1);
        assert!((rpy_from_quaternion(&q)[2] - (PI - 0.1)).abs() < 1e-15);
    }

    #[test]
    fn toro_3d_information_is_mapped_to_the_quaternion_error() {
        // identity information on (x, y, z, roll, pitch, yaw) and a 0.1 rad yaw error:
        // TORO's χ² is 0.1² = 0.01; ours must agree to first order
        let text = "VERTEX3 0 0 0 0 0 0 0\nVERTEX3 1 1 0 0 0 0 0.1\n\
                    EDGE3 0 1 1 0 0 0 0 0 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1\n";
        let r = read_str(text, "t.graph", None, &ReadOptions::default()).unwrap();
        let AnyGraph::Spatial(g) = &r.graph else {
            panic!("3D expected")
        };
        let info = g.edges[0].information;
        assert_eq!(
            info,
            Matrix::<6>::from_diagonal(&nalgebra::Vector6::new(1.0, 1.0, 1.0, 4.0, 4.0, 4.0))
        );
        let e =
            <SE3 as crate::geometry::Pose<6>>::edge_error(&g.poses[0], &g.poses[1], &g.edges[0].measurement);
        let chi2 = e.dot(&(info * e));
        assert!((chi2 - 0.01).abs() < 1e-4, "{chi2}");
        // and the writer gives TORO's numbers back exactly
        let back = read_str(
            &write_string(&r.graph, Format::Toro).unwrap(),
            "u.graph",
            None,
            &ReadOptions::default(),
        )
        .unwrap();
        // angles go through quaternions and come back to rounding; the information exactly
        let AnyGraph::Spatial(h) = &back.graph else {
            panic!("3D expected")
        };
        assert_eq!(h.edges[0].information, info);
        assert!(write_string(&r.graph, Format::Toro)
            .unwrap()
            .contains(" 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1"));
    }

    #[test]
    fn toro_tags_and_information_order() {
        // VERTEX/EDGE are TORO 2D; the six values are I11 I12 I22 I33 I13 I23
        let g = read(
            "VERTEX 0 0 0 0\nVERTEX 1 1 0 0\nEDGE 0 1 1 0 0 11 12 22 33 13 23\n",
            "x.graph",
        );
        let AnyGraph::Planar(g) = g else { panic!() };
        let i = g.edges[0].information;
        assert_eq!(
            i,
            Matrix::<3>::new(11.0, 12.0, 13.0, 12.0, 22.0, 23.0, 13.0, 23.0, 33.0)
        );
    }

    #[test]
    fn g2o_to_toro_to_g2o_2d_reorders_the_information() {
        // a known non-diagonal SPD information in (x, y, θ)
        let info = Matrix::<3>::new(10.0, 1.5, -2.25, 1.5, 20.0, 3.125, -2.25, 3.125, 30.0);
        let mut g = Graph2::new();
        g.ids = vec![0, 1];
        g.poses = vec![SE2::new(0.0, 0.0, 0.0), SE2::new(1.0, 0.5, 0.25)];
        g.edges = vec![Edge::new(0, 1, SE2::new(1.0, 0.5, 0.25), info)];
        let g = AnyGraph::Planar(g);
        let g2o_text = write_string(&g, Format::G2o).unwrap();
        assert!(
            g2o_text.contains("EDGE_SE2 0 1 1 0.5 0.25 10 1.5 -2.25 20 3.125 30\n"),
            "{g2o_text}"
        );
        let from_g2o = read(&g2o_text, "a.g2o");
        let toro_text = write_string(&from_g2o, Format::Toro).unwrap();
        // TORO order: xx xy yy θθ xθ yθ
        assert!(
            toro_text.contains("EDGE2 0 1 1 0.5 0.25 10 1.5 20 30 -2.25 3.125\n"),
            "{toro_text}"
        );
        let from_toro = read(&toro_text, "a.graph");
        let AnyGraph::Planar(h) = &from_toro else { panic!() };
        assert_eq!(h.edges[0].information, info);
        assert_eq!(write_string(&from_toro, Format::G2o).unwrap(), g2o_text);
        assert_eq!(from_toro, g);
    }
}
