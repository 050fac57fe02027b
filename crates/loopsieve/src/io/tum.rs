//! TUM trajectories: one `t x y z qx qy qz qw` line per pose (w last; fields separated by white
//! space or commas, as in the CSV exports of evo and the TUM tools), `#` comments.

use super::{push_values, strip_comment, yaw_quaternion, Ctx, Fields};
use crate::geometry::SE3;
use crate::graph::AnyGraph;
use crate::{Error, Result};
use nalgebra::Vector3;
use std::fmt::Write;

const LAYOUT: [&str; 8] = ["t", "x", "y", "z", "qx", "qy", "qz", "qw"];

/// See [`super::tum_string`].
pub(crate) fn tum_string(graph: &AnyGraph, timestamps: Option<&[f64]>) -> Result<String> {
    let (ids, n) = match graph {
        AnyGraph::Planar(g) => (&g.ids, g.poses.len()),
        AnyGraph::Spatial(g) => (&g.ids, g.poses.len()),
    };
    if let Some(ts) = timestamps {
        if ts.len() != n {
            return Err(Error::Parameter(format!(
                "{} timestamps for {n} poses; expected one timestamp per pose",
                ts.len()
            )));
        }
        if let Some(k) = ts.iter().position(|t| !t.is_finite()) {
            return Err(Error::Parameter(format!(
                "timestamp {k} is {}; expected finite timestamps",
                ts[k]
            )));
        }
    }
    let mut out = String::with_capacity(n * 120);
    for k in 0..n {
        let _ = match timestamps {
            Some(ts) => write!(out, "{}", ts[k]),
            None => write!(out, "{}", ids[k]),
        };
        match graph {
            AnyGraph::Planar(g) => {
                let p = &g.poses[k];
                let q = yaw_quaternion(p.theta);
                push_values(&mut out, &[p.x, p.y, 0.0, q.i, q.j, q.k, q.w]);
            }
            AnyGraph::Spatial(g) => push_values(&mut out, &g.poses[k].to_xyz_quat()),
        }
        out.push('\n');
    }
    Ok(out)
}

/// See [`super::read_tum`].
pub(crate) fn read_tum(text: &str, label: &str) -> Result<Vec<(f64, SE3)>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut out = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let ctx = Ctx {
            path: label,
            line: k + 1,
        };
        let mut buf = [""; 9];
        let mut n = 0;
        let fields = strip_comment(raw)
            .split(|c: char| c.is_ascii_whitespace() || c == ',')
            .filter(|t| !t.is_empty());
        for t in fields {
            if n < buf.len() {
                buf[n] = t;
            }
            n += 1;
        }
        if n == 0 {
            continue;
        }
        let f = Fields {
            ctx,
            tag: "",
            toks: &buf[..n.min(buf.len())],
            count: n,
        };
        if n != LAYOUT.len() {
            return Err(ctx.err(format!(
                "expected 8 fields for a TUM pose, got {n} (t x y z qx qy qz qw)"
            )));
        }
        let [t, x, y, z] = f.nums(0, &["t", "x", "y", "z"])?;
        let rot = f.quaternion(4, &["qx", "qy", "qz", "qw"])?;
        out.push((t, SE3::new(Vector3::new(x, y, z), rot)));
    }
    if out.is_empty() {
        return Err(Ctx { path: label, line: 0 }
            .err("no poses; expected a TUM trajectory with `t x y z qx qy qz qw` lines"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{random_graph2, random_graph3};
    use super::super::{read_tum, tum_string};
    use crate::geometry::testutil::Rng;
    use crate::graph::AnyGraph;
    use crate::Error;

    #[test]
    fn tum_2d_export() {
        let mut rng = Rng(41);
        let g = random_graph2(&mut rng, 30, 0);
        let text = tum_string(&AnyGraph::Planar(g.clone()), None).unwrap();
        let first = text.lines().next().unwrap();
        assert_eq!(first.split(' ').next().unwrap(), g.ids[0].to_string());
        assert_eq!(first.split(' ').nth(3).unwrap(), "0");
        let back = read_tum(&text, "t.txt").unwrap();
        assert_eq!(back.len(), g.poses.len());
        for ((t, p), (id, q)) in back.iter().zip(g.ids.iter().zip(&g.poses)) {
            assert_eq!(*t, *id as f64);
            assert_eq!([p.t[0], p.t[1], p.t[2]], [q.x, q.y, 0.0]);
            let (axis, angle) = p
                .rot
                .axis_angle()
                .map(|(a, th)| (a.into_inner(), th))
                .unwrap_or_default();
            let yaw = axis[2].signum() * angle;
            assert!(
                crate::geometry::wrap_angle(yaw - q.theta).abs() < 1e-12,
                "{yaw} vs {}",
                q.theta
            );
            assert!(p.rot.w >= 0.0);
        }
    }

    #[test]
    fn tum_fields_may_be_separated_by_commas() {
        let a = read_tum("0 1 2 3 0 0 0 1\n", "a").unwrap();
        let b = read_tum("# t,x,y,z,qx,qy,qz,qw\n0, 1,2 ,3,0,0,0,1\n", "b").unwrap();
        assert_eq!(a, b);
        assert!(read_tum("0,1,2,3,0,0,0\n", "c")
            .unwrap_err()
            .to_string()
            .contains("expected 8 fields"));
    }

    #[test]
    fn tum_3d_round_trip_and_timestamps() {
        let mut rng = Rng(42);
        let g = random_graph3(&mut rng, 25, 3);
        let ts: Vec<f64> = (0..25).map(|k| 1.3e9 + 0.1 * k as f64).collect();
        let text = tum_string(&AnyGraph::Spatial(g.clone()), Some(&ts)).unwrap();
        let back = read_tum(&text, "t.txt").unwrap();
        for ((t, p), (t0, q)) in back.iter().zip(ts.iter().zip(&g.poses)) {
            assert_eq!(t, t0);
            assert_eq!(p, q); // exact (up to the quaternion's sign)
        }
        let e = tum_string(&AnyGraph::Spatial(g.clone()), Some(&ts[..3])).unwrap_err();
        assert!(
            matches!(&e, Error::Parameter(m) if m.contains("3 timestamps for 25 poses")),
            "{e}"
        );
        let mut bad = ts.clone();
        bad[4] = f64::NAN;
        assert!(tum_string(&AnyGraph::Spatial(g), Some(&bad)).is_err());
    }

    #[test]
    fn tum_read_errors() {
        let e = read_tum("# c\n0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n", "t.txt")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.txt:3:") && e.contains("expected 8 fields for a TUM pose, got 7"),
            "{e}"
        );
        let e = read_tum("0 0 x 0 0 0 0 1\n", "t.txt").unwrap_err().to_string();
        assert!(
            e.contains("t.txt:1:") && e.contains("`x`") && e.contains("(y)"),
            "{e}"
        );
        let e = read_tum("0 0 0 0 0 0 0 0\n", "t.txt").unwrap_err().to_string();
        assert!(e.contains("t.txt:1:") && e.contains("(nearly) zero"), "{e}");
        let e = read_tum("# nothing\n", "t.txt").unwrap_err().to_string();
        assert!(e.contains("no poses"), "{e}");
        let ok = read_tum("1.5 1 2 3 0 0 0 2 # unnormalised\r\n", "t.txt").unwrap();
        assert_eq!(ok[0].0, 1.5);
        assert!(ok[0].1.rot.angle() == 0.0);
    }
}
