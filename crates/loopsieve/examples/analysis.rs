//! Time of one symbolic analysis of the normal equations (the structure, its fill-reducing
//! ordering, the symbolic factorisation and the slots the assembly writes to):
//! `cargo run --release --example analysis -- FILE [ROUNDS]`.
//!
//! Reads FILE (g2o / TORO) and analyses two structures ROUNDS times each (default 50),
//! alternating: least squares' (every edge, poses only) and switchable constraints' (a switch
//! variable per loop closure, as in sc and CPS's stage B). Prints per structure the median
//! milliseconds of an analysis and a checksum of the result (the ordering, the factor's size and
//! the slots of every edge), which a change that is meant to leave the analysis as it is must not
//! move.

use loopsieve::on_graph;
use loopsieve::solve::{Linearization, Problem};
use std::time::Instant;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().ok_or("usage: analysis FILE [ROUNDS]")?;
    let rounds: usize = args.next().map_or(Ok(50), |r| r.parse())?;
    let graph = loopsieve::read(&path)?;
    on_graph!(&graph, g => {
        let plain = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        let mut switched = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        for k in g.loop_closures() {
            switched.add_switch(k, 1.0);
        }
        let (mut times, mut sums) = ([Vec::new(), Vec::new()], [0u64, 0u64]);
        for _ in 0..rounds {
            for (i, p) in [&plain, &switched].into_iter().enumerate() {
                let t = Instant::now();
                let lin = Linearization::new(p)?;
                times[i].push(t.elapsed().as_secs_f64() * 1e3);
                sums[i] = lin.structure_checksum();
            }
        }
        for (i, name) in ["least squares", "switches"].into_iter().enumerate() {
            println!(
                "{path}: {name}: {:.3} ms per analysis (median of {rounds}), checksum {:016x}",
                median(&mut times[i]),
                sums[i]
            );
        }
    });
    Ok(())
}
