//! The sparse nonlinear least-squares solver: a [`Problem`] over poses and scalar
//! variables, assembled into sparse normal equations ([`linear`]) and minimised by
//! Gauss–Newton or Levenberg–Marquardt ([`optimizer`]).

pub mod linear;
pub mod optimizer;
pub mod problem;

pub use optimizer::{
    optimize, Algorithm, Callback, IterationInfo, Linearization, Observer, Options, Report, Silent, Solver,
    Timings,
};
pub use problem::{Problem, ScalarFactor, SwitchFunction};
