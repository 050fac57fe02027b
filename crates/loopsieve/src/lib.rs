//! loopsieve: robust pose-graph optimization.
//!
//! Data flows one way: a file is read into a [`graph::PoseGraph`] ([`io`]), initialised
//! ([`init`]), optimised ([`solve`]).

pub mod backend;
pub mod error;
pub mod geometry;
pub mod graph;
pub mod init;
pub mod io;
pub mod odometry;
pub mod params;
pub mod pipeline;
pub mod select;
pub mod solve;
pub mod stats;

pub use error::{Error, Result};
pub use graph::{AnyGraph, Edge, Graph2, Graph3, PoseGraph, Role};
