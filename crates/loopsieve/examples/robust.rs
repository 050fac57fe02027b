//! Robust optimisation of a bundled graph with false loop closures:
//! `cargo run --release --example robust [-- FILE [METHOD]]`.
//!
//! Reads `data/manhattan.g2o` (or FILE), appends false loop closures between random pose pairs
//! (every 7th pose to one 500 poses on, with a made-up measurement), and compares least squares
//! with a robust method (default `dcs`): how many false loop closures each accepts and how far its
//! trajectory ends up from the clean graph's optimum.

use loopsieve::geometry::{Pose, SE2};
use loopsieve::{optimize, AnyGraph, Edge};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let default = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/manhattan.g2o");
    let path = args.next().unwrap_or_else(|| default.to_string());
    let method = args.next().unwrap_or_else(|| "dcs".to_string());
    let clean = loopsieve::read(&path)?;
    let reference = optimize(&clean, "l2", &[])?;

    let AnyGraph::Planar(mut g) = clean.clone() else {
        return Err("this example injects 2D outliers; give a 2D graph".into());
    };
    let n_true = g.loop_closures().len();
    let info = g.edges[g.loop_closures()[0]].information;
    let first_false = g.edges.len();
    for a in (1..g.poses.len().saturating_sub(500)).step_by(7) {
        g.edges
            .push(Edge::new(a, a + 500, SE2::new(1.0, -2.0, 0.5), info));
    }
    let n_false = g.edges.len() - first_false;
    let bad = AnyGraph::from(g);
    println!("{path}: {n_true} loop closures, {n_false} false ones added");

    for m in ["l2", method.as_str()] {
        let out = optimize(&bad, m, &[])?;
        let accepted_false = out.accepted[first_false..].iter().filter(|&&a| a).count();
        let off = max_offset(&out.graph, &reference.graph);
        println!(
            "{m:>8}: {accepted_false:>4} of {n_false} false loop closures accepted, {:>4} iterations, \
             largest distance to the clean optimum {off:.3} m",
            out.report.iterations
        );
    }
    Ok(())
}

/// The largest distance between corresponding positions of two graphs of one dimension.
fn max_offset(a: &AnyGraph, b: &AnyGraph) -> f64 {
    fn off<P: Pose<D>, const D: usize>(a: &[P], b: &[P]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(p, q)| {
                let (x, y) = (p.position(), q.position());
                (0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max)
    }
    match (a, b) {
        (AnyGraph::Planar(a), AnyGraph::Planar(b)) => off(&a.poses, &b.poses),
        (AnyGraph::Spatial(a), AnyGraph::Spatial(b)) => off(&a.poses, &b.poses),
        _ => f64::INFINITY,
    }
}
