//! The sparse nonlinear least-squares solver: a [`Problem`] over poses and scalar
//! variables, assembled into sparse normal equations ([`linear`]) and minimised by
//! Gauss–Newton or Levenberg–Marquardt ([`optimize`], [`Solver`]).
//!
//! Inside: `options` (settings, reports, observers), `assembly` (the normal equations of a
//! problem), `iterate` (the GN / LM loop), `linearization` (a factorised linearisation for
//! callers that iterate themselves).

mod assembly;
#[cfg(test)]
pub(crate) use assembly::KEPT_TAKEN;
mod iterate;
pub mod linear;
mod linearization;
mod options;
mod ordering;
pub mod problem;
mod supernodal;
#[cfg(test)]
pub(crate) mod testutil;

pub(crate) use iterate::alignment;
pub use iterate::{optimize, optimize_keeping, Solver};
pub use linearization::Linearization;
pub use options::{Algorithm, Callback, IterationInfo, Observer, Options, Prune, Report, Silent, Timings};
pub(crate) use ordering::estimated_flops;
pub use problem::{Problem, ScalarFactor, SwitchFunction};

/// The solver's items under their former path (`solve::optimizer::…`); the same as at
/// [`crate::solve`].
pub mod optimizer {
    pub use super::{
        optimize, Algorithm, Callback, IterationInfo, Linearization, Observer, Options, Report, Silent,
        Solver, Timings,
    };
}
