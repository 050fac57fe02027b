//! loopsieve: robust pose-graph optimization.
//!
//! Data flows one way: a file is read into a [`graph::PoseGraph`] ([`io`]), initialised
//! ([`init`]), optimised ([`solve`]).

pub mod cps;
pub mod error;
pub mod geometry;
pub mod graph;
pub mod init;
pub mod io;
pub mod methods;
pub mod odometry;
pub mod pcm;
pub mod solve;
pub mod stats;

pub use error::{Error, Result};
pub use graph::{AnyGraph, Edge, Graph2, Graph3, PoseGraph};
