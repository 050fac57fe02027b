//! The sparse nonlinear least-squares solver.
