//! Tests of g2o's prior tags and of Vertigo's robust-extension files (reading, checks, writing).

use super::testutil::{assert_has, fails, opts, planar, random_graph2, random_graph3, random_spd, read};
use super::{read_str, write_string, Format};
use crate::geometry::testutil::Rng;
use crate::geometry::{Matrix, Pose, SE2, SE3};
use crate::graph::{AnyGraph, Edge, Origin, PoseGraph, Role};

fn spatial(g: &AnyGraph) -> &crate::Graph3 {
    match g {
        AnyGraph::Spatial(g) => g,
        AnyGraph::Planar(_) => panic!("expected a 3D graph"),
    }
}

/// Written g2o text read back: the same graph, bit for bit.
fn round_trip(g: &AnyGraph) -> AnyGraph {
    let text = write_string(g, Format::G2o).unwrap();
    let r = read_str(&text, "rt.g2o", None, &opts()).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert!(!r.initialized && r.warnings.is_empty(), "{:?}", r.warnings);
    r.graph
}

/// Adds a pose prior and a position prior on random vertices (position priors: identity
/// rotation, zero rotational information).
fn add_priors<P: Pose<D>, const D: usize>(rng: &mut Rng, g: &mut PoseGraph<P, D>, pose: P, position: P) {
    let n = g.poses.len() as u64;
    let v = (rng.next_u64() % n) as usize;
    g.edges.push(Edge::prior(v, pose, random_spd(rng)));
    let v = (rng.next_u64() % n) as usize;
    let mut info = Matrix::<D>::zeros();
    let k = P::SPACE_DIM;
    let block = random_spd::<D>(rng);
    for r in 0..k {
        for c in 0..k {
            info[(r, c)] = block[(r, c)];
        }
    }
    g.edges.push(Edge {
        origin: Origin::PositionPrior { parameter: 0 },
        ..Edge::prior(v, position, info)
    });
}

#[test]
fn priors_2d_read_with_their_roles_and_write_back_exactly() {
    // ids with gaps and an offset; a pose prior on a middle vertex, position priors on two others
    let text = "VERTEX_SE2 100 0 0 0\nVERTEX_SE2 103 1 0 0.5\nVERTEX_SE2 107 2 1 1\n\
                EDGE_SE2 100 103 1 0 0.5 100 0 0 100 0 1000\nEDGE_SE2 103 107 1 1 0.5 100 0 0 100 0 1000\n\
                EDGE_PRIOR_SE2 103 1.5 -0.25 0.5 10 1 0.5 20 0 30\n\
                EDGE_PRIOR_SE2_XY 100 0.125 0.5 4 1 5\nEDGE_PRIOR_SE2_XY 107 2 1 9 0 9\n";
    let r = read(text).unwrap();
    let g = planar(&r);
    assert_eq!(g.ids, vec![100, 103, 107]);
    assert!(g.fixed.is_empty());
    let roles: Vec<Role> = g.edges.iter().map(|e| e.role).collect();
    use Role::*;
    assert_eq!(roles, vec![Odometry, Odometry, Prior, Prior, Prior]);
    assert_eq!(g.num_loop_closures(), 0);
    assert_eq!(g.priors(), vec![2, 3, 4]);
    let p = &g.edges[2];
    assert_eq!((p.from, p.to), (1, 1));
    assert_eq!(p.measurement, SE2::new(1.5, -0.25, 0.5));
    assert_eq!(
        p.information,
        Matrix::<3>::new(10.0, 1.0, 0.5, 1.0, 20.0, 0.0, 0.5, 0.0, 30.0)
    );
    assert_eq!(p.origin, Origin::PosePrior { parameter: 0 });
    let q = &g.edges[3];
    assert_eq!((q.from, q.to), (0, 0));
    assert_eq!(q.measurement, SE2::new(0.125, 0.5, 0.0));
    assert_eq!(
        q.information,
        Matrix::<3>::new(4.0, 1.0, 0.0, 1.0, 5.0, 0.0, 0.0, 0.0, 0.0)
    );
    assert_eq!(q.origin, Origin::PositionPrior { parameter: 0 });
    // the file as written is the file read: every tag and every number
    assert_eq!(write_string(&r.graph, Format::G2o).unwrap(), text);
    assert_eq!(round_trip(&r.graph), r.graph);
    // TORO has no prior
    let e = write_string(&r.graph, Format::Toro).unwrap_err().to_string();
    assert_has(&e, &["3 priors", "TORO", "g2o"]);
}

#[test]
fn priors_3d_read_with_their_offset_parameter_and_write_back_exactly() {
    let info21 = "10 0 0 0 0 0 10 0 0 0 0 10 0 0 0 40 0 0 40 0 40";
    let text = format!(
        "VERTEX_SE3:QUAT -5 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 2 1 0 0 0 0 0.6 0.8\n\
         PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\nPARAMS_SE3OFFSET 7 0 0 0 0 0 0 1\n\
         EDGE_SE3:QUAT -5 2 1 0 0 0 0 0.6 0.8 {info21}\n\
         EDGE_SE3_PRIOR 2 7 1 0.5 0.25 0 0 0.6 0.8 {info21}\n\
         EDGE_SE3_XYZ_PRIOR -5 0 0.5 0.25 -1 4 1 0 5 0 6\n"
    );
    let r = read(&text).unwrap();
    let g = spatial(&r.graph);
    assert_eq!(g.num_priors(), 2);
    assert_eq!(g.num_loop_closures(), 0);
    let p = &g.edges[1];
    assert_eq!((p.from, p.to, p.role), (1, 1, Role::Prior));
    assert_eq!(p.origin, Origin::PosePrior { parameter: 7 });
    let q = &g.edges[2];
    assert_eq!((q.from, q.to, q.role), (0, 0, Role::Prior));
    assert_eq!(q.origin, Origin::PositionPrior { parameter: 0 });
    assert_eq!(q.measurement.to_xyz_quat(), [0.5, 0.25, -1.0, 0.0, 0.0, 0.0, 1.0]);
    assert!(q.information.fixed_view::<3, 6>(3, 0).iter().all(|&v| v == 0.0));
    assert_eq!(q.information[(0, 1)], 1.0);
    assert_eq!(q.information[(2, 2)], 6.0);
    assert_eq!(write_string(&r.graph, Format::G2o).unwrap(), text);
    assert_eq!(round_trip(&r.graph), r.graph);
}

#[test]
fn random_graphs_with_priors_round_trip_bit_for_bit() {
    let mut rng = Rng(31);
    for k in 0..20 {
        let mut g = random_graph2(&mut rng, 2 + k, k);
        let (a, b) = (
            g.poses[0],
            SE2::new(rng.uniform(-9.0, 9.0), rng.uniform(-9.0, 9.0), 0.0),
        );
        add_priors(&mut rng, &mut g, a.compose(&SE2::new(0.1, 0.2, 0.3)), b);
        let g = AnyGraph::Planar(g);
        assert_eq!(round_trip(&g), g);
        let mut g = random_graph3(&mut rng, 2 + k, k);
        let b = SE3::new(
            nalgebra::Vector3::new(rng.uniform(-9.0, 9.0), 1.0, -2.0),
            nalgebra::UnitQuaternion::identity(),
        );
        let a = g.poses[1];
        add_priors(&mut rng, &mut g, a, b);
        let g = AnyGraph::Spatial(g);
        let back = round_trip(&g);
        assert_eq!(back, g);
        for (e, f) in spatial(&g).edges.iter().zip(&spatial(&back).edges) {
            assert_eq!(
                e.measurement.to_xyz_quat().map(f64::to_bits),
                f.measurement.to_xyz_quat().map(f64::to_bits)
            );
        }
    }
}

#[test]
fn io_error_bad_priors() {
    let v2 = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n";
    // a pose prior needs full-rank information; a position prior a positive definite 2×2 block
    let e = fails(&format!("{v2}EDGE_PRIOR_SE2 1 0 0 0 1 0 0 1 0 0\n"));
    assert_has(
        &e,
        &[
            "t.g2o:3:",
            "prior on vertex 1",
            "EDGE_PRIOR_SE2",
            "not symmetric positive definite",
        ],
    );
    let e = fails(&format!("{v2}EDGE_PRIOR_SE2_XY 0 1 2 1 2 1\n"));
    assert_has(
        &e,
        &[
            "t.g2o:3:",
            "prior on vertex 0",
            "EDGE_PRIOR_SE2_XY",
            "not symmetric positive definite",
        ],
    );
    let e = fails(&format!("{v2}EDGE_PRIOR_SE2_XY 0 1 2 1 0\n"));
    assert_has(
        &e,
        &[
            "t.g2o:3:",
            "expected 6 fields for EDGE_PRIOR_SE2_XY, got 5",
            "I22",
        ],
    );
    let e = fails(&format!("{v2}EDGE_PRIOR_SE2 5 0 0 0 1 0 0 1 0 1\n"));
    assert_has(&e, &["t.g2o:3:", "vertex 5"]);
    // 3D: the offset parameter must be defined and the identity
    let v3 = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n";
    let e = fails(&format!("{v3}EDGE_SE3_XYZ_PRIOR 0 3 1 2 3 1 0 0 1 0 1\n"));
    assert_has(
        &e,
        &[
            "t.g2o:2:",
            "offset parameter 3",
            "PARAMS_SE3OFFSET 3 0 0 0 0 0 0 1",
        ],
    );
    let e = fails(&format!(
        "{v3}PARAMS_SE3OFFSET 3 0.1 0 0 0 0 0 1\nEDGE_SE3_XYZ_PRIOR 0 3 1 2 3 1 0 0 1 0 1\n"
    ));
    assert_has(&e, &["t.g2o:3:", "parameter 3 (line 2)", "not the identity"]);
    let e = fails("VERTEX_SE2 0 0 0 0\nPARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\n");
    assert_has(&e, &["t.g2o:2:", "PARAMS_SE3OFFSET 0", "2D"]);
    let e = fails(&format!(
        "{v3}PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\nPARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\n"
    ));
    assert_has(&e, &["t.g2o:3:", "duplicate PARAMS_SE3OFFSET id 0"]);
    // a plain edge from a vertex to itself is still a self-loop
    assert_has(
        &fails(&format!("{v2}EDGE_SE2 1 1 0 0 0 1 0 0 1 0 1\n")),
        &["self-loop"],
    );
}

#[test]
fn roles_keep_priors_and_only_priors_unary() {
    let r = read("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_PRIOR_SE2 0 0 0 0 1 0 0 1 0 1\n")
        .unwrap();
    let mut g = r.graph.clone();
    let e = g
        .set_roles(&[Role::Odometry, Role::KnownInlier])
        .unwrap_err()
        .to_string();
    assert_has(&e, &["edge 1 (0 → 0) is a prior", "known_inlier"]);
    let e = g.set_roles(&[Role::Prior, Role::Prior]).unwrap_err().to_string();
    assert_has(&e, &["edge 0 (0 → 1) joins two vertices", "cannot be a prior"]);
    g.set_roles(&[Role::KnownInlier, Role::Prior]).unwrap();
    assert_eq!(Role::from_name("prior"), Some(Role::Prior));
    assert_eq!(Role::from_code(3), Some(Role::Prior));
    assert_eq!(Role::by_order(4, 4), Role::Prior);
}

// ---- Vertigo ---------------------------------------------------------------------------------

/// A 2D file as Vertigo's `generateDataset.py --switchable` writes it: the vertices and odometry
/// copied, every loop closure of the input as a switch, its prior and a switchable edge (the
/// input's numbers kept as text), then the outliers (`str()` of Python floats, the default
/// information 42.7 on the diagonal).
const VERTIGO_2D: &str = "VERTEX_SE2 0 0.000000 0.000000 0.000000
VERTEX_SE2 1 1.000000 0.000000 1.570796
VERTEX_SE2 2 1.000000 1.000000 3.141593
VERTEX_SE2 3 0.000000 1.000000 -1.570796
VERTEX_SE2 4 0.000000 0.000000 0.000000
EDGE_SE2 0 1 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
EDGE_SE2 1 2 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
EDGE_SE2 2 3 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
EDGE_SE2 3 4 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
VERTEX_SWITCH 5 1
EDGE_SWITCH_PRIOR 5 1 1.0
EDGE_SE2_SWITCHABLE 0 4 5 0.000000 0.000000 0.000000 100.000000 0.000000 0.000000 100.000000 0.000000 1000.000000
VERTEX_SWITCH 6 1
EDGE_SWITCH_PRIOR 6 1 1.0
EDGE_SE2_SWITCHABLE 0 3 6 0.2215394367151823 -0.4212343410264394 0.10349811834526604 42.7 0 0 42.7 0 42.7
VERTEX_SWITCH 7 1
EDGE_SWITCH_PRIOR 7 1 1.0
EDGE_SE2_SWITCHABLE 1 3 7 -0.0871208497530633 0.1923482736142879 -0.2113981170917254 42.7 0 0 42.7 0 42.7
";

/// The same input with `--maxmix`: loop closures and outliers as `EDGE_SE2_MAXMIX` with the
/// default weight `10e-8` (`str()` gives `1e-07`).
const VERTIGO_2D_MAXMIX: &str = "VERTEX_SE2 0 0.000000 0.000000 0.000000
VERTEX_SE2 1 1.000000 0.000000 1.570796
VERTEX_SE2 2 1.000000 1.000000 3.141593
VERTEX_SE2 3 0.000000 1.000000 -1.570796
VERTEX_SE2 4 0.000000 0.000000 0.000000
EDGE_SE2 0 1 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
EDGE_SE2 1 2 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
EDGE_SE2 2 3 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
EDGE_SE2 3 4 1.000000 0.000000 1.570796 500.000000 0.000000 0.000000 500.000000 0.000000 5000.000000
EDGE_SE2_MAXMIX 0 4 1e-07 0.000000 0.000000 0.000000 100.000000 0.000000 0.000000 100.000000 0.000000 1000.000000
EDGE_SE2_MAXMIX 0 3 1e-07 0.2215394367151823 -0.4212343410264394 0.10349811834526604 42.7 0 0 42.7 0 42.7
EDGE_SE2_MAXMIX 1 3 1e-07 -0.0871208497530633 0.1923482736142879 -0.2113981170917254 42.7 0 0 42.7 0 42.7
";

/// A 3D file as the generator writes it with `--switchable`: an input loop closure keeps its
/// `x y z qx qy qz qw` tokens; an outlier's rotation is written by the generator as its
/// `euler_to_quat` tuple (w first), which Vertigo's reader — and this one — take as `qx qy qz qw`.
pub(super) const VERTIGO_3D: &str = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1
VERTEX_SE3:QUAT 1 1 0 0 0 0 0 1
VERTEX_SE3:QUAT 2 2 0 0 0 0 0 1
VERTEX_SE3:QUAT 3 3 0 0 0 0 0 1
EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 400 0 0 400 0 400
EDGE_SE3:QUAT 1 2 1 0 0 0 0 0 1 100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 400 0 0 400 0 400
EDGE_SE3:QUAT 2 3 1 0 0 0 0 0 1 100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 400 0 0 400 0 400
VERTEX_SWITCH 4 1
EDGE_SWITCH_PRIOR 4 1 1.0
EDGE_SE3_SWITCHABLE 0 3 4 3 0 0 0 0 0 1 100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 400 0 0 400 0 400
VERTEX_SWITCH 5 1
EDGE_SWITCH_PRIOR 5 1 1.0
EDGE_SE3_SWITCHABLE 0 2 5 0.1849 -0.3172 0.0904 0.9929 0.0651 -0.0813 0.0389 42.7 0 0 0 0 0 42.7 0 0 0 0 42.7 0 0 0 42.7 0 0 42.7 0 42.7
";

#[test]
fn vertigo_2d_switchable_file_reads_as_loop_closures_with_their_switches() {
    let r = read(VERTIGO_2D).unwrap();
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    let g = planar(&r);
    // switch vertices are not poses
    assert_eq!(g.ids, vec![0, 1, 2, 3, 4]);
    assert_eq!(g.edges.len(), 7);
    assert_eq!(g.loop_closures(), vec![4, 5, 6]);
    for (k, s) in [(4, 5), (5, 6), (6, 7)] {
        assert_eq!(
            g.edges[k].origin,
            Origin::Switchable {
                switch: s,
                initial: 1.0,
                prior: Some((1.0, 1.0))
            }
        );
    }
    assert_eq!(g.edges[5].measurement.x, 0.2215394367151823);
    assert_eq!(g.edges[5].information[(2, 2)], 42.7);
    // written back: plain g2o (the switches are not written), which reads as the same poses
    // and edges with plain origins
    let text = write_string(&r.graph, Format::G2o).unwrap();
    assert!(
        !text.contains("SWITCH") && text.matches("EDGE_SE2 ").count() == 7,
        "{text}"
    );
    let back = read(&text).unwrap();
    let b = planar(&back);
    assert_eq!(b.ids, g.ids);
    assert_eq!(b.poses, g.poses);
    for (e, f) in g.edges.iter().zip(&b.edges) {
        assert_eq!(
            (e.from, e.to, e.measurement, e.information, e.role),
            (f.from, f.to, f.measurement, f.information, f.role)
        );
        assert_eq!(f.origin, Origin::Plain);
    }
}

#[test]
fn vertigo_2d_max_mixture_and_3d_switchable_files() {
    let r = read(VERTIGO_2D_MAXMIX).unwrap();
    let g = planar(&r);
    assert_eq!(g.loop_closures(), vec![4, 5, 6]);
    for k in 4..7 {
        assert_eq!(g.edges[k].origin, Origin::MaxMixture { weight: 1e-7 });
    }
    let text = write_string(&r.graph, Format::G2o).unwrap();
    assert!(!text.contains("MAXMIX"));
    let r = read(VERTIGO_3D).unwrap();
    let g = spatial(&r.graph);
    assert_eq!(g.ids, vec![0, 1, 2, 3]);
    assert_eq!(g.loop_closures(), vec![3, 4]);
    assert!(matches!(g.edges[4].origin, Origin::Switchable { switch: 5, .. }));
    // the outlier's w-first tuple taken as qx qy qz qw (normalised), as Vertigo's reader does
    let q = g.edges[4].measurement.rot;
    assert!(
        (q.i.abs() - 0.9929).abs() < 1e-3 && (q.w.abs() - 0.0389).abs() < 1e-3,
        "{q:?}"
    );
    assert!(!write_string(&r.graph, Format::G2o).unwrap().contains("SWITCH"));
}

#[test]
fn io_error_bad_vertigo_lines() {
    let v = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n";
    let sw = "EDGE_SE2_SWITCHABLE 0 2 9 1 0 0 1 0 0 1 0 1";
    assert_has(
        &fails(&format!("{v}{sw}\n")),
        &[
            "t.g2o:4:",
            "switch 9",
            "no VERTEX_SWITCH line",
            "VERTEX_SWITCH 9 1",
        ],
    );
    assert_has(
        &fails(&format!("{v}VERTEX_SWITCH 2 1\n{}\n", sw.replace(" 9 ", " 2 "))),
        &["t.g2o:4:", "switch id 2", "pose vertex"],
    );
    assert_has(
        &fails(&format!("{v}VERTEX_SWITCH 9 1\nVERTEX_SWITCH 9 1\n")),
        &["t.g2o:5:", "duplicate switch id 9", "line 4"],
    );
    assert_has(
        &fails(&format!("{v}VERTEX_SWITCH 9 1\nEDGE_SWITCH_PRIOR 8 1 1\n{sw}\n")),
        &["t.g2o:5:", "EDGE_SWITCH_PRIOR of switch 8"],
    );
    assert_has(
        &fails(&format!("{v}VERTEX_SWITCH 9 1\n{sw}\n{sw}\n")),
        &["t.g2o:6:", "switch 9 already switches the edge on line 5"],
    );
    assert_has(
        &fails(&format!("{v}EDGE_SWITCH_PRIOR 9 1 0\n")),
        &["t.g2o:4:", "information", "positive"],
    );
    assert_has(
        &fails(&format!("{v}EDGE_SE2_MAXMIX 0 2 0 1 0 0 1 0 0 1 0 1\n")),
        &["t.g2o:4:", "weight", "(0, 1]"],
    );
    assert_has(
        &fails(&format!("{v}EDGE_SE2_SWITCHABLE 0 2 9 1 0 0 1 0 0 1 0\n")),
        &["t.g2o:4:", "expected 12 fields for EDGE_SE2_SWITCHABLE, got 11"],
    );
    // a switch without a prior is kept without one; a switch no edge uses is a warning
    let r = read(&format!("{v}VERTEX_SWITCH 9 0.5\nVERTEX_SWITCH 10 1\n{sw}\n")).unwrap();
    assert_eq!(
        planar(&r).edges[0].origin,
        Origin::Switchable {
            switch: 9,
            initial: 0.5,
            prior: None
        }
    );
    assert_eq!(r.warnings.len(), 1);
    assert_has(&r.warnings[0], &["1 switch vertices", "line 5"]);
}
