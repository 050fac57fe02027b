//! [`Linearization`]: the normal equations of one problem's structure, assembled and
//! factorised on demand, for callers that run their own Gauss–Newton loops.

use super::assembly::Assembly;
use super::iterate::{apply_step, check_connected};
use super::linear::{FactorError, HalfSolve};
use super::problem::{Layout, Problem};
use crate::geometry::{Matrix, Pose};
use crate::{Error, Result};

/// A reusable linearisation of one problem's structure, for callers that run their own small
/// Gauss–Newton loops and need marginal covariances (CPS's and OFCC's consistency tests): the
/// symbolic factorisation is computed once, every [`Linearization::factorize`] assembles and
/// factorises `H = JᵀΩJ` at the problem's current state. Edges of weight 0 are skipped, so
/// switching an edge in or out does not change the structure.
pub struct Linearization {
    layout: Layout,
    asm: Assembly,
    factorized: bool,
}

impl Linearization {
    /// Checks the problem (finite values, every pose connected to an anchor) and prepares the
    /// structure of its normal equations.
    pub fn new<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>) -> Result<Linearization> {
        Self::new_without(p, None)
    }

    /// [`Linearization::new`] with the edges marked in `out` left out of the structure (see
    /// [`Linearization::restructure`]).
    pub fn new_without<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        out: Option<&[bool]>,
    ) -> Result<Linearization> {
        p.check()?;
        check_connected(p)?;
        let layout = Layout::new(p);
        let asm = Assembly::new(p, &layout, out)?;
        Ok(Linearization {
            layout,
            asm,
            factorized: false,
        })
    }

    /// Prepares the structure anew with the edges marked in `out` left out of it (a smaller
    /// factor: the fill of edges that are switched off costs nothing). An edge out of the
    /// structure must have weight 0 whenever [`Linearization::factorize`] runs (it fails otherwise).
    pub fn restructure<P: Pose<D>, const D: usize>(
        &mut self,
        p: &Problem<'_, P, D>,
        out: &[bool],
    ) -> Result<()> {
        self.asm = Assembly::new(p, &self.layout, Some(out))?;
        self.factorized = false;
        Ok(())
    }

    /// The assembled normal equations (after [`Linearization::factorize`]: `H` at the state it
    /// was called with, and its factor), e.g. to factorise them again with another numeric
    /// kernel ([`super::linear::SparseSystem::set_numeric`]).
    pub fn system_mut(&mut self) -> &mut super::linear::SparseSystem {
        &mut self.asm.system
    }

    /// A hash of the analysed structure: the ordering, the stored pattern, the factor's size and
    /// supernodes, and every edge's and scalar factor's slots (`examples/analysis.rs`: a change
    /// meant to leave the analysis as it is must not move it).
    pub fn structure_checksum(&self) -> u64 {
        self.asm.checksum()
    }

    /// Moves `p`'s state by the tangent vector `delta` (the system's columns); anchored poses stay.
    pub fn retract<P: Pose<D>, const D: usize>(&self, p: &mut Problem<'_, P, D>, delta: &[f64]) {
        let mut poses = p.poses.clone();
        let mut scalars = p.scalars.clone();
        apply_step(p, &self.layout, delta, &mut poses, &mut scalars);
        p.poses = poses;
        p.scalars = scalars;
    }

    /// Number of variables.
    pub fn dim(&self) -> usize {
        self.layout.dim
    }

    /// First column of pose `k` (`None` when it is anchored).
    pub fn pose_column(&self, k: usize) -> Option<usize> {
        self.layout.pose_offset[k]
    }

    /// Assembles and factorises the normal equations at the current state (undamped); returns
    /// the cost there.
    pub fn factorize<P: Pose<D>, const D: usize>(&mut self, p: &Problem<'_, P, D>) -> Result<f64> {
        self.factorized = false;
        let cost = self.asm.assemble(p);
        if !self.asm.coupling.is_empty() {
            return Err(Error::Graph(
                "internal error: an edge of non-zero weight is outside the linearisation's structure \
                 (please report it)"
                    .into(),
            ));
        }
        if !cost.is_finite() || !self.asm.is_finite() {
            return Err(Error::Singular(format!(
                "the cost or the normal equations are not finite (cost {cost})"
            )));
        }
        if self.layout.dim == 0 {
            self.factorized = true;
            return Ok(cost);
        }
        match self.asm.system.factorize(0.0, 0.0) {
            Ok(()) => {}
            Err(FactorError::NotPositiveDefinite { column }) => {
                return Err(Error::Singular(format!(
                    "the normal equations are not positive definite at {}",
                    self.layout.describe(p, column)
                )))
            }
            Err(FactorError::OutOfMemory) => {
                return Err(Error::Singular("out of memory in the factorisation".into()))
            }
        }
        self.factorized = true;
        Ok(cost)
    }

    /// Solves `H x = rhs` in place with the last factorisation.
    pub fn solve(&mut self, rhs: &mut [f64]) -> Result<()> {
        if !self.factorized {
            return Err(Error::Singular("solve before a successful factorisation".into()));
        }
        if self.layout.dim > 0 {
            self.asm.system.solve_in_place(rhs);
        }
        Ok(())
    }

    /// `Y = L⁻¹ P V` on its support for a `V` (`dim × k`) given by its non-zero rows, with the
    /// last factorisation `L Lᵀ = P H Pᵀ` ([`super::linear::SparseSystem::forward_sparse`]): `Vᵀ H⁻¹ V = Yᵀ Y`
    /// at the cost of the elimination-tree paths from those rows.
    pub fn forward_sparse(&mut self, rows: &[(usize, &[f64])], k: usize) -> Result<HalfSolve> {
        if !self.factorized {
            return Err(Error::Singular("solve before a successful factorisation".into()));
        }
        if self.layout.dim == 0 {
            return Ok(HalfSolve::empty(k));
        }
        self.asm
            .system
            .forward_sparse(rows, k)
            .ok_or_else(|| Error::Singular("internal error: the factorisation is not supernodal".into()))
    }

    /// [`Linearization::forward_sparse`] of `V = Jᵀ` for an edge between poses `from` and `to` with
    /// Jacobian blocks `j_from`, `j_to` (D×D, with respect to this factorisation's variables): its
    /// rows at the two poses' columns (none for an anchored pose), so that `J H⁻¹ Jᵀ = Yᵀ Y` — the
    /// edge's relative pose's marginal covariance at the cost of the elimination-tree paths from
    /// its two poses.
    pub fn forward_edge<const D: usize>(
        &mut self,
        (from, j_from): (usize, &Matrix<D>),
        (to, j_to): (usize, &Matrix<D>),
    ) -> Result<HalfSolve> {
        let mut rows: Vec<(usize, [f64; D])> = Vec::with_capacity(2 * D);
        for (pose, j) in [(from, j_from), (to, j_to)] {
            if let Some(col) = self.pose_column(pose) {
                rows.extend((0..D).map(|r| (col + r, std::array::from_fn(|c| j[(c, r)]))));
            }
        }
        let refs: Vec<(usize, &[f64])> = rows.iter().map(|(c, v)| (*c, &v[..])).collect();
        self.forward_sparse(&refs, D)
    }

    /// `x = P⁻¹ L⁻ᵀ z` for a permuted `z` (a combination of [`HalfSolve`] rows: with `z = Y f`,
    /// `x = H⁻¹ V f`); `z` is overwritten.
    pub fn backward(&mut self, z: &mut [f64], x: &mut [f64]) -> Result<()> {
        if !self.factorized {
            return Err(Error::Singular("solve before a successful factorisation".into()));
        }
        if self.layout.dim > 0 && !self.asm.system.backward(z, x) {
            return Err(Error::Singular(
                "internal error: the factorisation is not supernodal".into(),
            ));
        }
        Ok(())
    }

    /// Entries `cols` of [`Linearization::backward`]'s `x` (`z` not modified), solving only the
    /// elimination-tree paths from those columns ([`super::linear::SparseSystem::backward_sparse`]).
    pub fn backward_at(&mut self, z: &[f64], cols: &[usize], out: &mut [f64]) -> Result<()> {
        if !self.factorized {
            return Err(Error::Singular("solve before a successful factorisation".into()));
        }
        if self.layout.dim > 0 && !self.asm.system.backward_sparse(z, cols, out) {
            return Err(Error::Singular(
                "internal error: the factorisation is not supernodal".into(),
            ));
        }
        Ok(())
    }

    /// The Gauss–Newton step `−H⁻¹ g` of the last factorisation, applied to `p`; returns the
    /// step's Euclidean norm. [`Linearization::solve`] keeps using that factorisation until the
    /// next [`Linearization::factorize`].
    pub fn step<P: Pose<D>, const D: usize>(&mut self, p: &mut Problem<'_, P, D>) -> Result<f64> {
        let mut delta: Vec<f64> = self.asm.gradient.iter().map(|g| -g).collect();
        self.solve(&mut delta)?;
        let norm = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
        if !norm.is_finite() {
            return Err(Error::Singular(
                "the linear solve produced a non-finite step".into(),
            ));
        }
        self.retract(p, &delta);
        // (the factorisation stays usable: it is H at the state before the step)
        Ok(norm)
    }

    /// Entry `(r, c)` of the last assembled `H` (0 outside its pattern); for tests and diagnostics.
    pub fn hessian_entry(&self, r: usize, c: usize) -> f64 {
        self.asm
            .system
            .slot(r, c)
            .map_or(0.0, |k| self.asm.system.values[k])
    }
}
