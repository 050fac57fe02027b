//! loopsieve: robust pose-graph optimization.
//!
//! Data flows one way: a file is read into a [`graph::PoseGraph`] whose edges carry their
//! [`Role`] ([`io`]), initialised ([`init`]), and run through a method's pipeline
//! ([`pipeline`]: an optional selector from [`select`] → a back-end from [`backend`] → an
//! optional final least-squares solve on [`solve`]). `docs/architecture.md` draws it.
//!
//! ```
//! use loopsieve::geometry::{Matrix, SE2};
//! use loopsieve::{optimize, Edge, Graph2, Role};
//!
//! // a square loop driven twice, closed by a correct and by a false loop closure
//! let mut g = Graph2::new();
//! let step = SE2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2);
//! for k in 0..9 {
//!     g.ids.push(100 + 2 * k); // any ids: odometry is "the next vertex", not id + 1
//!     g.poses.push(SE2::new(0.0, 0.0, 0.0));
//! }
//! for k in 0..8 {
//!     g.edges.push(Edge::new(k, k + 1, step, Matrix::<3>::identity() * 100.0));
//! }
//! g.edges.push(Edge::new(0, 8, SE2::new(0.0, 0.0, 0.0), Matrix::<3>::identity()));
//! g.edges.push(Edge::new(2, 8, SE2::new(5.0, 5.0, 1.0), Matrix::<3>::identity()));
//! assert_eq!(g.edges[0].role, Role::Odometry);
//! assert_eq!(g.loop_closures(), vec![8, 9]);
//! loopsieve::init::spanning_tree(&mut g).unwrap();
//!
//! let g = g.into();
//! let out = optimize(&g, "dcs", &[("phi", "1")]).unwrap();
//! assert!(out.accepted[8] && !out.accepted[9]);
//!
//! // the same with typed parameters
//! use loopsieve::methods::{run_method, DcsParams, Method, SolverParams};
//! let typed = run_method(&g, &Method::Dcs(DcsParams { phi: 1.0 }), &SolverParams::default(), &mut |_| true);
//! assert_eq!(typed.unwrap().graph, out.graph);
//! ```

pub mod backend;
pub mod error;
pub mod generate;
pub mod geometry;
pub mod graph;
pub mod init;
pub mod io;
mod kept;
pub mod odometry;
pub mod online;
pub mod params;
pub mod pipeline;
pub mod select;
pub mod solve;
pub mod stats;

/// Every method's typed parameters, for Rust callers ([`pipeline::run_method`]).
pub mod methods {
    pub use crate::backend::dcs::DcsParams;
    pub use crate::backend::gnc::{GncLoss, GncParams};
    pub use crate::backend::maxmix::MaxMixParams;
    pub use crate::backend::mestimator::{Kernel, MEstimatorParams};
    pub use crate::backend::switchable::SwitchableParams;
    pub use crate::params::SolverParams;
    pub use crate::pipeline::{
        run_method, run_method_calibrated, CalibrationParams, CpsParams, CpsPlusParams, Method, OfccParams,
    };
    pub use crate::select::pcm::PcmParams;
    pub use crate::solve::{Algorithm, SwitchFunction};
}

pub use error::{Error, Result};
pub use graph::{AnyGraph, Edge, Graph2, Graph3, Origin, PoseGraph, Role};
pub use pipeline::{Diagnostics, Outcome};

/// Reads a g2o or TORO file (format from its content) with the default [`io::ReadOptions`].
pub fn read(path: impl AsRef<std::path::Path>) -> Result<AnyGraph> {
    Ok(io::read_file(path.as_ref(), None, &io::ReadOptions::default())?.graph)
}

/// Runs the registered method `method` (see [`pipeline::registry`]) on `graph` from its current
/// poses, with parameters given as text (`("phi", "1")`), parsed and checked against the
/// method's documentation; the rest keep their documented defaults.
pub fn optimize(graph: &AnyGraph, method: &str, params: &[(&str, &str)]) -> Result<Outcome> {
    let given: Vec<(String, params::Value)> = params
        .iter()
        .map(|(n, v)| (n.to_string(), params::Value::Str(v.to_string())))
        .collect();
    pipeline::run(graph, method, &given, &mut |_| true)
}
