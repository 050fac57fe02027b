//! Our numeric supernodal factorisation against faer's, on the same matrix, back to back:
//! `cargo run --release --example factorization -- FILE [ROUNDS [THREADS]]`.
//!
//! Reads FILE (g2o / TORO), solves it by least squares, assembles `H = JᵀΩJ` at the optimum and
//! factorises it ROUNDS times (default 30) with each kernel, alternating (ours, faer's, ours, …) so
//! that a slow spell of a shared machine falls on both. Prints one line: the median milliseconds
//! per factorisation of each, their ratio, the estimated operations, and the largest difference
//! between the two factors' solutions of one right-hand side (relative to its largest entry).
//! With THREADS (> 1), a second line: faer's kernel on 1 and on THREADS threads, alternating, the
//! same number of rounds, and whether the two factors are the same bit for bit (how
//! `solve::linear::PARALLEL_FLOPS` was chosen).

use loopsieve::solve::linear::Numeric;
use loopsieve::solve::{Linearization, Problem};
use loopsieve::{on_graph, optimize};
use std::time::Instant;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: factorization FILE [ROUNDS [THREADS]]")?;
    let rounds: usize = args.next().map_or(Ok(30), |r| r.parse())?;
    let threads: usize = args.next().map_or(Ok(1), |r| r.parse())?;
    let graph = loopsieve::read(&path)?;
    let optimum = optimize(&graph, "l2", &[])?.graph;
    let (ours, faer, flops, gap) = on_graph!(&optimum, g => {
        let p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        let mut lin = Linearization::new(&p)?;
        lin.factorize(&p)?;
        let sys = lin.system_mut();
        let (mut ours, mut faer) = (Vec::new(), Vec::new());
        for _ in 0..rounds {
            for (kind, times) in [(Numeric::Ours, &mut ours), (Numeric::Faer, &mut faer)] {
                sys.set_numeric(kind);
                let t = Instant::now();
                sys.factorize(0.0, 0.0).map_err(|e| format!("{e:?}"))?;
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        let rhs: Vec<f64> = (0..sys.dim()).map(|k| (k % 13) as f64 - 6.0).collect();
        let mut x = [rhs.clone(), rhs];
        for (kind, x) in [Numeric::Ours, Numeric::Faer].into_iter().zip(x.iter_mut()) {
            sys.set_numeric(kind);
            sys.factorize(0.0, 0.0).map_err(|e| format!("{e:?}"))?;
            sys.solve_in_place(x);
        }
        if threads > 1 {
            sys.set_numeric(Numeric::Faer);
            let (mut one, mut many, mut solutions) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..rounds {
                for (t, times) in [(1, &mut one), (threads, &mut many)] {
                    sys.set_factor_threads(t).map_err(|e| format!("{e:?}"))?;
                    let start = Instant::now();
                    sys.factorize(0.0, 0.0).map_err(|e| format!("{e:?}"))?;
                    times.push(start.elapsed().as_secs_f64() * 1e3);
                    if solutions.len() < 2 {
                        let mut y: Vec<f64> = (0..sys.dim()).map(|k| (k % 13) as f64 - 6.0).collect();
                        sys.solve_in_place(&mut y);
                        solutions.push(y);
                    }
                }
            }
            sys.set_factor_threads(1).map_err(|e| format!("{e:?}"))?;
            println!(
                "{path}: faer on 1 / {threads} threads {:.3} / {:.3} ms per factorisation, the same bit for bit: {}",
                median(&mut one),
                median(&mut many),
                solutions[0] == solutions[1]
            );
        }
        let scale = x[1].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let gap = x[0].iter().zip(&x[1]).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale;
        (median(&mut ours), median(&mut faer), sys.flops(), gap)
    });
    println!(
        "{path}: ours {ours:.3} ms, faer {faer:.3} ms per factorisation, ratio {:.3}, {flops:.3e} \
         operations, solutions differ by {gap:.1e} of their largest entry",
        ours / faer
    );
    Ok(())
}
