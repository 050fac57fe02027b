//! The predicted objective-function-change (OFC) test of CPS's stage A and of OFCC.
//!
//! For a loop closure `i` between poses `a` and `b`, at the optimum `x*` of the current system
//! (odometry plus the loop closures accepted so far),
//!
//! `Δf_i = e_iᵀ (J_i Σ_ab J_iᵀ + Ω_i⁻¹)⁻¹ e_i`,
//!
//! with `e_i` the loop closure's error, `J_i = [J_a J_b]` its Jacobian, `Σ_ab` the joint marginal
//! covariance of `(x_a, x_b)` (`H⁻¹` of the current system, `H = JᵀΩJ` with our cost
//! `Σ eᵀΩe`) and `Ω_i` its information. `J_i Σ_ab J_iᵀ` is computed with `d` sparse solves
//! `H y_c = v_c`, `v_c` row `c` of `J_i` placed at the columns of `a` and `b`, so no dense inverse
//! and no covariance recovery beyond those columns.
//!
//! **Reduced systems.** A cluster's test only involves the poses its loop closures touch: the odometry
//! between two consecutive touched poses is composed into one relative measurement with its
//! propagated covariance ([`crate::odometry::Chain::composed`]), poses before the first touched one
//! are fixed at dead reckoning (they carry no other constraint, and the test is invariant to the
//! gauge) and poses after the last touched one only dangle. For a linear-Gaussian chain the reduced
//! system has exactly the marginal of the full one; on poses it agrees to first order in the
//! odometry noise (tests compare the two on small graphs).

use crate::geometry::{Matrix, Pose, Vector};
use crate::graph::{Edge, PoseGraph};
use crate::odometry::Chain;
use crate::solve::linear::HalfSolve;
use crate::solve::{Linearization, Problem};
use crate::stats::chi2_cdf;
use crate::{Error, Result};
use faer::{MatMut, MatRef, Par};
use nalgebra::{Cholesky, DMatrix};

/// A system to test loop closures on: its poses (the first anchored), their initial values, its
/// edges and which edges are always active (odometry).
pub(crate) struct System<P, const D: usize> {
    pub ids: Vec<i64>,
    pub initial: Vec<P>,
    pub edges: Vec<Edge<P, D>>,
    pub always: Vec<bool>,
    /// Edges `0..n−1` are the chain `i → i+1` (a reduced system): the poses after the newest one
    /// an active loop closure touches only dangle.
    pub chain: bool,
}

impl<P: Pose<D>, const D: usize> System<P, D> {
    /// The reduced system of the loop closures `lcs` (edge indices of `graph`): one node per
    /// touched pose (ascending; the first anchored), composed odometry between consecutive nodes
    /// (edges `0..n−1`), then the loop closures (edge `n − 1 + i` is `lcs[i]`). Initial poses are
    /// dead reckoning.
    pub fn reduced(graph: &PoseGraph<P, D>, chain: &Chain<P, D>, lcs: &[usize]) -> Result<Self> {
        let mut nodes: Vec<usize> = lcs
            .iter()
            .flat_map(|&k| [graph.edges[k].from, graph.edges[k].to])
            .collect();
        nodes.sort_unstable();
        nodes.dedup();
        let local = |v: usize| nodes.binary_search(&v).expect("touched pose");
        let mut edges = Vec::with_capacity(nodes.len() + lcs.len());
        for w in nodes.windows(2) {
            let (z, cov) = chain.composed(w[0], w[1]);
            let information = Cholesky::new(cov).map(|c| c.inverse()).ok_or_else(|| {
                Error::Graph(format!(
                    "the composed odometry from vertex {} to vertex {} has a covariance that is not positive \
                     definite",
                    graph.ids[w[0]], graph.ids[w[1]]
                ))
            })?;
            edges.push(Edge::new(
                local(w[0]),
                local(w[1]),
                z,
                0.5 * (information + information.transpose()),
            ));
        }
        let n_odo = edges.len();
        for &k in lcs {
            let e = &graph.edges[k];
            edges.push(Edge {
                role: e.role,
                ..Edge::new(local(e.from), local(e.to), e.measurement, e.information)
            });
        }
        let mut always = vec![false; edges.len()];
        always[..n_odo].iter_mut().for_each(|a| *a = true);
        Ok(System {
            ids: nodes.iter().map(|&v| graph.ids[v]).collect(),
            initial: nodes.iter().map(|&v| chain.x[v]).collect(),
            edges,
            always,
            chain: true,
        })
    }

    /// The whole graph as a system (the plain replay the tests compare with): every pose, dead-reckoned; odometry always active, loop
    /// closures switched by the caller (edge indices are the graph's).
    #[cfg(test)]
    pub fn full(graph: &PoseGraph<P, D>, chain: &Chain<P, D>) -> Self {
        System {
            ids: graph.ids.clone(),
            initial: chain.x.clone(),
            edges: graph.edges.clone(),
            always: graph.edges.iter().map(|e| !e.is_loop_closure()).collect(),
            chain: false,
        }
    }
}

/// The outcome of one loop closure's test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// Δf (χ²).
    pub ofc: f64,
    /// χ² CDF of |Δf| with d degrees of freedom.
    pub score: f64,
    pub passed: bool,
}

/// Settings of the test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TestSettings {
    /// χ² threshold on |Δf|.
    pub threshold: f64,
    /// Most Gauss–Newton steps before each test.
    pub max_iterations: usize,
    /// Gauss–Newton stops when the step's Euclidean norm is below this.
    pub tolerance: f64,
    /// Most loop closures folded into a kept factorisation by low-rank updates before the system
    /// is re-linearised and re-optimised (0: re-optimise after every acceptance, the paper's
    /// procedure). See [`Tester`].
    pub updates: usize,
    /// A test on folded updates whose |Δf| lies within this factor of the threshold (from
    /// `threshold / (1 + recheck)` to `threshold · (1 + recheck)`) is taken again on the
    /// re-linearised, re-optimised system, as without updates (0: never; see [`Tester::test`]).
    pub recheck: f64,
}

/// Memory the low-rank updates may hold (bytes); fewer updates are folded on huge systems.
const UPDATE_MEMORY: usize = 256 << 20;

/// A loop closure folded into the kept factorisation `L Lᵀ = P H₀ Pᵀ`: `y = L⁻¹ P J_kᵀ` on its
/// support (one column per row of its error; `H₀⁻¹ J_kᵀ = Pᵀ L⁻ᵀ y`).
struct Update<const D: usize> {
    /// The system edge it was computed for (set by [`Tester::test`]).
    edge: Option<usize>,
    y: HalfSolve,
    /// Its Jacobian blocks at their columns (the tests' dense covariance).
    #[cfg(test)]
    blocks: [(Option<usize>, Matrix<D>); 2],
}

/// What the last [`Tester::propagated`] computed about its edge, kept so that accepting the edge
/// right after its test costs no further solve.
struct Probe<const D: usize> {
    update: Update<D>,
    /// `J_c H₀⁻¹ J_cᵀ` (without the updates' correction).
    base: Matrix<D>,
    /// `B = L_C⁻¹ W` with `W = J_K H₀⁻¹ J_cᵀ` over the folded updates (`r × D`, `r` = D per fold)
    /// and `L_C` the kept factor of `C`: the correction is `Wᵀ C⁻¹ W = Bᵀ B`, and a fold needs `B`
    /// itself (its block row of the grown factor) and `C⁻¹ W s = L_C⁻ᵀ (B s)`.
    b: DMatrix<f64>,
    error: Vector<D>,
    /// `Ω_c⁻¹`, `J_c Σ J_cᵀ + Ω_c⁻¹` with `Σ` the current covariance, and Δf.
    cov: Matrix<D>,
    s: Matrix<D>,
    ofc: f64,
}

/// Runs OFC tests on a [`System`]: keeps the current state and its factorisation, so a rejected
/// loop closure costs only the `d` solves of its own test.
///
/// **Accepting without re-factorising** (`updates > 0`). Adding a loop closure `k` to a system at
/// its optimum `x` with covariance `Σ` moves the optimum of the linearised system by
/// `δ = −Σ J_kᵀ S⁻¹ e_k`, `S = J_k Σ J_kᵀ + Ω_k⁻¹` (the information-form update), and the
/// covariance becomes `(H₀ + J_Kᵀ Ω_K J_K)⁻¹ = H₀⁻¹ − U C⁻¹ Uᵀ` (Woodbury) with `H₀` the kept
/// factorisation, `U = H₀⁻¹ J_Kᵀ` over the loop closures folded since and
/// `C = Ω_K⁻¹ + J_K H₀⁻¹ J_Kᵀ`. The test of a loop closure already solves for `H₀⁻¹ J_kᵀ` and its
/// `S`, so accepting it costs one small dense update instead of Gauss–Newton on the whole system.
/// After `updates` folded loop closures (fewer when `U` would exceed 256 MB), or when a loop closure
/// that failed its test is forced in (a large, non-linear correction), the system is re-linearised
/// and re-optimised by Gauss–Newton from the predicted state, as without updates. The tests then see
/// the first-order (linearised) optimum between re-linearisations instead of the converged one;
/// `updates = 0` is the plain procedure.
///
/// The factor's structure holds only the active edges (re-analysed when an edge outside it is
/// active at a re-linearisation): switched-off loop closures add no fill.
pub(crate) struct Tester<'s, P: Pose<D>, const D: usize> {
    sys: &'s System<P, D>,
    problem: Problem<'s, P, D>,
    lin: Linearization,
    /// The factorisation (with the folded updates) matches the current state, which is the
    /// optimisation's result.
    ready: bool,
    /// The last re-optimisation ended on a step shorter than the tolerance (not at the most
    /// steps): only then does a borderline test on folds have a converged system to be taken on.
    converged: bool,
    settings: TestSettings,
    /// Per edge: in the factor's structure.
    structure: Vec<bool>,
    /// The loop closures folded into the factorisation since it was computed, and the lower
    /// Cholesky factor of their `C` (grown by one block row per fold; `C` itself is not kept): the
    /// leading `r × r` block (`r` = D per fold) of a column-major `c_cap × c_cap` buffer, kept
    /// across re-linearisations so that a fold writes one block row instead of copying the factor.
    folded: Vec<Update<D>>,
    c_factor: Vec<f64>,
    c_cap: usize,
    /// The folds' move of the state, in the tangent of the factorisation's state `x₀`
    /// (`problem.poses` while folds are pending): `δ = Pᵀ L⁻ᵀ z + offset`, `z = Σ_k z_k` over the
    /// folds (permuted, as [`HalfSolve`]'s rows) and `offset` (caller columns) what snapped the
    /// poses the front passed to the chain ([`Tester::advance`]); both empty without folds. A
    /// test reads its poses on their elimination-tree paths alone; the whole state is written
    /// to `problem.poses` only when needed ([`Tester::sync`]).
    pending: Vec<f64>,
    offset: Vec<f64>,
    probe: Option<Probe<D>>,
    /// Most loop closures to fold before re-linearising: none in a system of at most `updates`
    /// loop closures (small clusters are tested exactly as without updates), and no more than
    /// fit in [`UPDATE_MEMORY`].
    fold_budget: usize,
    /// Newest pose an active loop closure touches (a [`System::chain`]: the poses after it dangle).
    front: usize,
    /// Gauss–Newton steps, factorisations, folded loop closures and borderline tests taken
    /// again ([`TestSettings::recheck`]) so far (diagnostics).
    pub steps: usize,
    pub factorizations: usize,
    pub folds: usize,
    pub rechecks: usize,
}

impl<'s, P: Pose<D>, const D: usize> Tester<'s, P, D> {
    pub fn new(sys: &'s System<P, D>, settings: TestSettings) -> Result<Self> {
        let mut problem = Problem::new(&sys.ids, sys.initial.clone(), &sys.edges, &[0]);
        problem.weights = sys.always.iter().map(|&a| if a { 1.0 } else { 0.0 }).collect();
        let out: Vec<bool> = sys.always.iter().map(|a| !a).collect();
        let lin = Linearization::new_without(&problem, Some(&out))?;
        let lcs = out.iter().filter(|o| **o).count();
        let fold_budget = if lcs <= settings.updates {
            0
        } else {
            settings.updates.min(UPDATE_MEMORY / (8 * D * lin.dim().max(1)))
        };
        Ok(Tester {
            sys,
            problem,
            lin,
            ready: false,
            converged: false,
            settings,
            structure: sys.always.clone(),
            folded: Vec::new(),
            c_factor: Vec::new(),
            c_cap: 0,
            pending: Vec::new(),
            offset: Vec::new(),
            probe: None,
            fold_budget,
            front: 0,
            steps: 0,
            factorizations: 0,
            folds: 0,
            rechecks: 0,
        })
    }

    /// Back to the initial state with only the always-active edges.
    pub fn reset(&mut self) {
        self.problem.poses.clone_from(&self.sys.initial);
        for (w, &a) in self.problem.weights.iter_mut().zip(&self.sys.always) {
            *w = if a { 1.0 } else { 0.0 };
        }
        self.pending.clear();
        self.offset.clear();
        self.unfold();
        self.front = 0;
        self.ready = false;
    }

    fn unfold(&mut self) {
        debug_assert!(self.pending.is_empty(), "folds not applied to the state");
        self.folded.clear();
        self.probe = None;
    }

    /// Applies the folds' pending move to every pose (see [`Tester::pending`]); the poses after
    /// the front (a chain's dangling ones) at their exact optimum, composed from it.
    /// On failure (a non-finite move) the folds are dropped and the next test re-optimises from
    /// the factorisation's state.
    fn sync(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        match self.state() {
            Ok(poses) => {
                self.problem.poses = poses;
                self.pending.clear();
                self.offset.clear();
                Ok(())
            }
            Err(e) => {
                self.drop_folds();
                Err(e)
            }
        }
    }

    /// Forgets the folds and their move: the next test re-optimises from the factorisation's state.
    fn drop_folds(&mut self) {
        self.pending.clear();
        self.offset.clear();
        self.unfold();
        self.ready = false;
    }

    /// The whole current state, with the pending folds (see [`Tester::sync`]).
    fn state(&mut self) -> Result<Vec<P>> {
        let mut z = self.pending.clone();
        let mut delta = vec![0.0; z.len()];
        self.lin.backward(&mut z, &mut delta)?;
        for (d, o) in delta.iter_mut().zip(&self.offset) {
            *d += o;
        }
        if !delta.iter().all(|d| d.is_finite()) {
            return Err(Error::Singular("non-finite update".into()));
        }
        let mut poses = self.problem.poses.clone();
        for (v, x) in poses.iter_mut().enumerate() {
            if let Some(c) = self.lin.pose_column(v) {
                *x = x.retract(&Vector::<D>::from_column_slice(&delta[c..c + D]));
            }
        }
        if self.sys.chain {
            for v in self.front..poses.len() - 1 {
                poses[v + 1] = poses[v].compose(&self.sys.edges[v].measurement);
            }
        }
        Ok(poses)
    }

    /// The moves `δ_v` (in `x₀`'s tangent; zero for an anchored pose) of poses `vs` (none after
    /// a chain's front), solving only their paths.
    fn moves(&mut self, vs: &[usize]) -> Result<Vec<Vector<D>>> {
        let mut cols = Vec::with_capacity(vs.len() * D);
        for &v in vs {
            if let Some(c) = self.lin.pose_column(v) {
                cols.extend(c..c + D);
            }
        }
        let mut vals = vec![0.0; cols.len()];
        self.lin.backward_at(&self.pending, &cols, &mut vals)?;
        let mut out = Vec::with_capacity(vs.len());
        let mut at = 0;
        for &v in vs {
            let mut d = Vector::<D>::zeros();
            if let Some(c) = self.lin.pose_column(v) {
                for r in 0..D {
                    d[r] = vals[at + r] + self.offset[c + r];
                }
                at += D;
            }
            if !d.iter().all(|x| x.is_finite()) {
                return Err(Error::Singular("non-finite update".into()));
            }
            out.push(d);
        }
        Ok(out)
    }

    /// Poses `vs` of the current state (with the pending folds) and their moves from `x₀` (in its
    /// tangent: a Jacobian at such a pose times [`Pose::retract_jacobian`] of its move is one in
    /// the factorisation's variables). A chain's poses after the front are composed from it.
    fn current<const K: usize>(&mut self, vs: [usize; K]) -> Result<[(P, Vector<D>); K]> {
        let x0 = &self.problem.poses;
        if self.pending.is_empty() {
            return Ok(vs.map(|v| (x0[v], Vector::<D>::zeros())));
        }
        let (chain, front) = (self.sys.chain, self.front);
        let dangles = |v: usize| chain && v > front;
        let mut wanted: Vec<usize> = vs.iter().copied().filter(|&v| !dangles(v)).collect();
        if vs.iter().any(|&v| dangles(v)) {
            wanted.push(front);
        }
        wanted.sort_unstable();
        wanted.dedup();
        let moves = self.moves(&wanted)?;
        let x0 = &self.problem.poses;
        let get = |v: usize| {
            let i = wanted.binary_search(&v).expect("wanted pose");
            (x0[v].retract(&moves[i]), moves[i])
        };
        Ok(vs.map(|v| {
            if dangles(v) {
                let mut x = get(front).0;
                for u in front..v {
                    x = x.compose(&self.sys.edges[u].measurement);
                }
                (x, x0[v].local(&x))
            } else {
                get(v)
            }
        }))
    }

    /// Moves a chain's front to `to`: the poses it passes stop dangling, and are snapped to
    /// their chain from the old front (where [`Tester::current`] saw them), as the state they
    /// continue from.
    fn advance(&mut self, to: usize) -> Result<()> {
        let from = self.front;
        if !self.sys.chain || to <= from || self.pending.is_empty() {
            self.front = self.front.max(to);
            return Ok(());
        }
        let passed: Vec<usize> = (from..=to).collect();
        // (the offsets of the poses passed are still zero: their moves are the folds' alone)
        let moves = self.moves(&passed)?;
        let mut x = self.problem.poses[from].retract(&moves[0]);
        for (i, v) in (from + 1..=to).enumerate() {
            x = x.compose(&self.sys.edges[v - 1].measurement);
            if let Some(c) = self.lin.pose_column(v) {
                let want = self.problem.poses[v].local(&x);
                for r in 0..D {
                    self.offset[c + r] = want[r] - moves[i + 1][r];
                }
            }
        }
        self.front = to;
        Ok(())
    }

    /// Adds edge `k` to the system: folded into the factorisation when it was tested just before
    /// and passed (see [`Tester`]), otherwise the next test re-optimises.
    pub fn activate(&mut self, k: usize) {
        self.problem.weights[k] = 1.0;
        let e = &self.sys.edges[k];
        let probe = self.probe.take();
        if self.advance(e.from.max(e.to)).is_err() {
            // a non-finite move: re-optimise from the factorisation's state
            self.drop_folds();
            return;
        }
        if let Some(probe) = probe.filter(|p| {
            self.ready
                && p.update.edge == Some(k)
                && p.ofc.abs() < self.settings.threshold
                && self.folded.len() < self.fold_budget
        }) {
            if self.fold(probe).is_ok() {
                return;
            }
        }
        self.ready = false;
    }

    /// Folds a tested loop closure in: adds its move of the linearised optimum to the pending
    /// one and extends `C` (and its factor). Fails (the caller re-optimises) when `C` is not
    /// positive definite; nothing is changed then.
    fn fold(&mut self, p: Probe<D>) -> Result<()> {
        let r = self.folded.len() * D;
        let n = self.lin.dim();
        // δ = −Σ J_kᵀ S⁻¹ e with Σ J_kᵀ = H₀⁻¹ J_kᵀ − U C⁻¹ (J_K H₀⁻¹ J_kᵀ), U = H₀⁻¹ J_Kᵀ:
        // δ = Pᵀ L⁻ᵀ (−y_k s + Σ_j y_j t_j), s = S⁻¹ e, t = C⁻¹ (W s)
        let s_inv_e = Cholesky::new(0.5 * (p.s + p.s.transpose()))
            .map(|c| c.solve(&p.error))
            .ok_or_else(|| Error::Singular("S is not positive definite".into()))?;
        let t = if r > 0 {
            let mut bs = &p.b * DMatrix::from_column_slice(D, 1, s_inv_e.as_slice());
            let l = self.c_lower();
            let x = MatMut::from_column_major_slice_mut(bs.as_mut_slice(), r, 1);
            faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.transpose(), x, Par::Seq);
            Some(bs)
        } else {
            None
        };
        if !s_inv_e
            .iter()
            .chain(t.iter().flat_map(|t| t.iter()))
            .chain(p.b.iter())
            .all(|v| v.is_finite())
        {
            return Err(Error::Singular("non-finite update".into()));
        }
        // C' = [[C, W], [Wᵀ, J_k H₀⁻¹ J_kᵀ + Ω_k⁻¹]], L' = [[L, 0], [Bᵀ, L₂₂]] with B = L⁻¹ W and
        // L₂₂ L₂₂ᵀ = C_kk − Bᵀ B
        let mut ckk = DMatrix::<f64>::zeros(D, D);
        for a in 0..D {
            for b in 0..D {
                ckk[(a, b)] = 0.5 * (p.base[(a, b)] + p.cov[(a, b)] + p.base[(b, a)] + p.cov[(b, a)]);
            }
        }
        let b = &p.b;
        let l22 = Cholesky::new(&ckk - b.transpose() * b)
            .ok_or_else(|| Error::Singular("C is not positive definite".into()))?
            .unpack();
        let z = self.pending_mut(n);
        let minus: Vec<f64> = s_inv_e.iter().map(|v| -v).collect();
        p.update.y.add_to(&minus, z);
        if let Some(t) = t {
            for (j, upd) in self.folded.iter().enumerate() {
                upd.y.add_to(&t.as_slice()[j * D..(j + 1) * D], &mut self.pending);
            }
        }
        if r + D > self.c_cap {
            // room for the whole fold budget at once (reallocated only if a budget was exceeded)
            let cap = (self.fold_budget * D).max(r + D).max(2 * self.c_cap);
            let mut grown = vec![0.0; cap * cap];
            for c in 0..r {
                grown[c * cap..c * cap + r]
                    .copy_from_slice(&self.c_factor[c * self.c_cap..c * self.c_cap + r]);
            }
            self.c_factor = grown;
            self.c_cap = cap;
        }
        // the new block row [Bᵀ L₂₂] (the block above L₂₂ is never written: zero, and not read)
        let cap = self.c_cap;
        for c in 0..r {
            for q in 0..D {
                self.c_factor[c * cap + r + q] = b[(c, q)];
            }
        }
        for c in 0..D {
            for q in 0..D {
                self.c_factor[(r + c) * cap + r + q] = l22[(q, c)];
            }
        }
        self.folded.push(p.update);
        self.folds += 1;
        Ok(())
    }

    /// The pending move's buffer (`n` zeros when there is none yet).
    fn pending_mut(&mut self, n: usize) -> &mut Vec<f64> {
        if self.pending.is_empty() {
            self.pending.resize(n, 0.0);
            self.offset.resize(n, 0.0);
        }
        &mut self.pending
    }

    /// The kept lower factor `L_C` of `C` (`r × r`, `r` = D per fold; at least one fold).
    fn c_lower(&self) -> MatRef<'_, f64> {
        let r = self.folded.len() * D;
        MatRef::from_column_major_slice_with_stride(&self.c_factor[..], r, r, self.c_cap)
    }

    /// `J_c Σ J_cᵀ` of a probe (with the folded updates' correction `Bᵀ B`), as in its `s`.
    fn corrected_part(&self, p: &Probe<D>) -> Matrix<D> {
        let mut m = p.base;
        if !self.folded.is_empty() {
            let corr = p.b.transpose() * &p.b;
            for a in 0..D {
                for b in 0..D {
                    m[(a, b)] -= corr[(a, b)];
                }
            }
        }
        m
    }

    /// The current state (the pending folds applied).
    pub fn poses(&mut self) -> Result<&[P]> {
        self.sync()?;
        Ok(&self.problem.poses)
    }

    /// Gauss–Newton on the current system: at most `max_iterations` steps, stopping after a step
    /// shorter than `tolerance`. The factorisation kept for the test is the last linearisation's:
    /// at the final state, or one converged step (shorter than `tolerance`) before it.
    pub fn optimize(&mut self) -> Result<()> {
        if self.ready {
            return Ok(());
        }
        self.sync()?;
        self.unfold();
        let mut stale = false;
        for (s, &w) in self.structure.iter_mut().zip(&self.problem.weights) {
            stale |= *s != (w != 0.0);
            *s = w != 0.0;
        }
        if stale {
            let out: Vec<bool> = self.structure.iter().map(|s| !s).collect();
            self.lin.restructure(&self.problem, &out)?;
        }
        let mut it = 0;
        self.converged = false;
        loop {
            self.lin.factorize(&self.problem)?;
            self.factorizations += 1;
            if it == self.settings.max_iterations {
                break;
            }
            let norm = self.lin.step(&mut self.problem)?;
            self.steps += 1;
            it += 1;
            if norm < self.settings.tolerance {
                self.converged = true;
                break;
            }
        }
        self.ready = true;
        Ok(())
    }

    /// `J Σ_ab Jᵀ` of edge `e` (between poses of the system; it need not be one of its edges) at
    /// the current state (after [`Tester::optimize`]), and its error. `Σ` includes the folded
    /// loop closures.
    pub fn propagated(&mut self, e: &Edge<P, D>) -> Result<(Vector<D>, Matrix<D>)> {
        let [(from, d_from), (to, d_to)] = self.current([e.from, e.to])?;
        let mut lin = P::linearize_edge(&from, &to, &e.measurement);
        if !self.pending.is_empty() {
            // with respect to the factorisation's variables (its state's tangent)
            lin.j_from *= P::retract_jacobian(&d_from);
            lin.j_to *= P::retract_jacobian(&d_to);
        }
        #[cfg(test)]
        let blocks = [
            (self.lin.pose_column(e.from), lin.j_from),
            (self.lin.pose_column(e.to), lin.j_to),
        ];
        let y = (self.lin).forward_edge((e.from, &lin.j_from), (e.to, &lin.j_to))?;
        // J H₀⁻¹ Jᵀ = yᵀ y, and J_K H₀⁻¹ Jᵀ = y_Kᵀ y over the folded updates
        let mut buf = vec![0.0; D * D];
        y.cross(&y, &mut buf);
        let base = Matrix::<D>::from_row_slice(&buf);
        let base = 0.5 * (base + base.transpose());
        let rows = self.folded.len() * D;
        let mut w = DMatrix::<f64>::zeros(rows, D);
        for (j, upd) in self.folded.iter().enumerate() {
            upd.y.cross(&y, &mut buf);
            for q in 0..D {
                for c in 0..D {
                    w[(j * D + q, c)] = buf[q * D + c];
                }
            }
        }
        // B = L_C⁻¹ W, once per test (the correction and a fold both use it)
        if rows > 0 {
            let l = self.c_lower();
            let x = MatMut::from_column_major_slice_mut(w.as_mut_slice(), rows, D);
            faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, x, Par::Seq);
        }
        let probe = Probe {
            update: Update {
                edge: None,
                y,
                #[cfg(test)]
                blocks,
            },
            base,
            b: w,
            error: lin.error,
            cov: Matrix::<D>::zeros(),
            s: Matrix::<D>::zeros(),
            ofc: f64::NAN,
        };
        let m = self.corrected_part(&probe);
        let m = 0.5 * (m + m.transpose());
        self.probe = Some(probe);
        Ok((lin.error, m))
    }

    /// Optimises, then the predicted objective change of adding edge `e`.
    pub fn predicted_change(&mut self, e: &Edge<P, D>) -> Result<f64> {
        self.optimize()?;
        let (err, jsj) = self.propagated(e)?;
        let cov = Cholesky::new(e.information)
            .map(|c| c.inverse())
            .ok_or_else(|| Error::Graph("loop closure information is not positive definite".into()))?;
        let s = jsj + cov;
        let ofc = match Cholesky::new(0.5 * (s + s.transpose())) {
            Some(c) => err.dot(&c.solve(&err)),
            None => f64::INFINITY,
        };
        let ofc = if ofc.is_nan() { f64::INFINITY } else { ofc };
        if let Some(p) = &mut self.probe {
            p.cov = cov;
            p.s = s;
            p.ofc = ofc;
        }
        Ok(ofc)
    }

    /// [`Tester::decide`], a system Gauss–Newton cannot solve failing the test (see
    /// [`Tester::test`]).
    fn decide_or_fail(&mut self, e: &Edge<P, D>) -> Result<Decision> {
        match self.decide(e) {
            Err(Error::Singular(_)) => Ok(Decision {
                ofc: f64::INFINITY,
                score: 1.0,
                passed: false,
            }),
            d => d,
        }
    }

    /// Tests `e` without adding it.
    pub fn decide(&mut self, e: &Edge<P, D>) -> Result<Decision> {
        let ofc = self.predicted_change(e)?;
        Ok(Decision {
            ofc,
            score: chi2_cdf(ofc.abs(), D as f64),
            passed: ofc.abs() < self.settings.threshold,
        })
    }

    /// Tests edge `k` of the system and activates it when it passes (or when `force`).
    /// A system that Gauss–Newton cannot solve (numerically singular: e.g. a loop closure whose
    /// information is 10⁴× the composed odometry's pulled the poses too far) passes nothing: the
    /// loop closure fails its test (Δf = ∞) instead of the run failing.
    ///
    /// With folded updates the test sees the linearised optimum at the factorisation's state; a
    /// borderline one ([`TestSettings::recheck`]) is decided on the re-optimised system instead,
    /// where the procedure without updates would decide it — when the last re-optimisation
    /// converged (on a system Gauss–Newton does not settle within its steps, that decision depends
    /// on where the steps stop, and a recheck would cost them all again).
    pub fn test(&mut self, k: usize, force: bool) -> Result<Decision> {
        let sys = self.sys;
        self.probe = None;
        let mut d = self.decide_or_fail(&sys.edges[k])?;
        let m = self.settings.recheck;
        let (t, ofc) = (self.settings.threshold, d.ofc.abs());
        let near = ofc > t / (1.0 + m) && ofc < t * (1.0 + m);
        if m > 0.0 && near && !self.folded.is_empty() && self.converged {
            // (a move that is not finite drops the folds: the state is the factorisation's)
            if self.sync().is_ok() {
                self.unfold();
            }
            self.ready = false;
            self.probe = None;
            self.rechecks += 1;
            d = self.decide_or_fail(&sys.edges[k])?;
        }
        if let Some(p) = &mut self.probe {
            p.update.edge = Some(k);
        }
        d.passed |= force;
        if d.passed {
            self.activate(k);
        }
        Ok(d)
    }
}

/// Sorts edge indices into replay order: by `max(from, to)` ascending, ties by `min(from, to)`
/// descending (then by index).
pub fn replay_order<P, const D: usize>(edges: &[Edge<P, D>], ks: &mut [usize]) {
    ks.sort_by_key(|&k| {
        let e = &edges[k];
        (e.from.max(e.to), std::cmp::Reverse(e.from.min(e.to)), k)
    });
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::testutil::Rng;
    use crate::geometry::{SE2, SE3};
    use nalgebra::DMatrix;

    /// A noisy chain of `n` poses on laps of a ≈ 7 m radius circle, with loop closures `lcs` (from, to), measurements from the truth
    /// plus noise (≈ 0.01 per component; odometry information ≈ 1e4, varying per edge, with a
    /// cross term; loop closures 100, pessimistic as in many datasets).
    pub(crate) fn chain_graph<P: Pose<D>, const D: usize>(
        n: usize,
        lcs: &[(usize, usize)],
        seed: u64,
    ) -> PoseGraph<P, D> {
        let mut rng = Rng(seed);
        let mut truth = vec![P::identity()];
        for k in 1..n {
            let mut step = Vector::<D>::zeros();
            step[0] = 1.0;
            // laps of 45 poses: vertices 45 apart are close (revisits)
            step[D - 1] = std::f64::consts::TAU / 45.0 + 0.05 * (k as f64 * 0.7).sin();
            truth.push(truth[k - 1].compose(&P::exp(&step)));
        }
        let mut g = PoseGraph::<P, D>::new();
        g.ids = (0..n as i64).collect();
        for k in 1..n {
            let mut info = Matrix::<D>::identity() * (1e4 + 2e3 * (k % 3) as f64);
            info[(0, 1)] = 500.0;
            info[(1, 0)] = 500.0;
            g.edges.push(Edge::new(
                k - 1,
                k,
                truth[k - 1].between(&truth[k]).compose(&rng.pose_noise(0.01)),
                info,
            ));
        }
        for &(a, b) in lcs {
            g.edges.push(Edge::new(
                a,
                b,
                truth[a].between(&truth[b]).compose(&rng.pose_noise(0.01)),
                Matrix::<D>::identity() * 100.0,
            ));
        }
        g.poses = truth;
        g
    }

    fn settings() -> TestSettings {
        TestSettings {
            threshold: 7.815,
            max_iterations: 5,
            tolerance: 0.01,
            updates: 0,
            recheck: 0.0,
        }
    }

    fn propagated_matches_dense_inverse<P: Pose<D>, const D: usize>() {
        let g = chain_graph::<P, D>(12, &[(9, 2), (11, 4), (7, 0)], 3);
        let chain = Chain::new(&g, "test").unwrap();
        let sys = System::full(&g, &chain);
        let mut t = Tester::new(&sys, settings()).unwrap();
        let lcs: Vec<usize> = (11..g.edges.len()).collect();
        t.activate(lcs[0]);
        t.activate(lcs[2]);
        t.optimize().unwrap();
        let n = t.lin.dim();
        let h = DMatrix::from_fn(n, n, |r, c| t.lin.hessian_entry(r, c));
        let sigma = h.clone().try_inverse().unwrap();
        for &k in &lcs {
            assert_propagated_is(&mut t, &sys.edges[k], &sigma, 1e-9);
        }
    }

    /// `J Σ Jᵀ` of `e` from the tester equals the one from the dense covariance `sigma` (to `tol`
    /// relative to its largest entry).
    fn assert_propagated_is<P: Pose<D>, const D: usize>(
        t: &mut Tester<'_, P, D>,
        e: &Edge<P, D>,
        sigma: &DMatrix<f64>,
        tol: f64,
    ) {
        let n = t.lin.dim();
        let (_, jsj) = t.propagated(e).unwrap();
        // the Jacobian in the factorisation's variables: at the current poses, through their
        // moves from its state
        let [(from, d_from), (to, d_to)] = t.current([e.from, e.to]).unwrap();
        let mut lin = P::linearize_edge(&from, &to, &e.measurement);
        lin.j_from *= P::retract_jacobian(&d_from);
        lin.j_to *= P::retract_jacobian(&d_to);
        let mut j = DMatrix::<f64>::zeros(D, n);
        for (v, jv) in [(e.from, lin.j_from), (e.to, lin.j_to)] {
            if let Some(c) = t.lin.pose_column(v) {
                let mut b = j.view_mut((0, c), (D, D));
                b += jv;
            }
        }
        let dense = &j * sigma * j.transpose();
        let scale = dense.amax();
        for r in 0..D {
            for c in 0..D {
                assert!(
                    (dense[(r, c)] - jsj[(r, c)]).abs() <= tol * scale,
                    "{}: ({r}, {c}): {} vs {}",
                    P::NAME,
                    jsj[(r, c)],
                    dense[(r, c)]
                );
            }
        }
    }

    #[test]
    fn propagated_covariance_matches_dense_inverse_2d_3d() {
        propagated_matches_dense_inverse::<SE2, 3>();
        propagated_matches_dense_inverse::<SE3, 6>();
    }

    /// [`chain_graph`] of `n` poses whose `back`-th last loop closure is false (1.5 m off), its index
    /// and the loop closures in replay order.
    fn with_a_false_one<P: Pose<D>, const D: usize>(
        n: usize,
        lcs: &[(usize, usize)],
        seed: u64,
        back: usize,
    ) -> (PoseGraph<P, D>, usize, Vec<usize>) {
        let mut g = chain_graph::<P, D>(n, lcs, seed);
        let wrong = g.edges.len() - back;
        let mut off = Vector::<D>::zeros();
        off[0] = 1.5;
        g.edges[wrong].measurement = g.edges[wrong].measurement.compose(&P::exp(&off));
        let mut ks: Vec<usize> = (n - 1..g.edges.len()).collect();
        replay_order(&g.edges, &mut ks);
        (g, wrong, ks)
    }

    /// The reduced system's Δf agrees with the plain replay on the full graph.
    fn reduced_matches_full<P: Pose<D>, const D: usize>() {
        let lcs = [(30, 3), (31, 4), (33, 5), (34, 7), (36, 9)];
        let (g, wrong, ks) = with_a_false_one::<P, D>(45, &lcs, 11, 3);
        let chain = Chain::new(&g, "test").unwrap();
        let full = System::full(&g, &chain);
        let reduced = System::reduced(&g, &chain, &ks).unwrap();
        let n_odo = reduced.edges.len() - ks.len();
        // the reduced system holds the loop closures in the order given
        let pos = |k: usize| n_odo + ks.iter().position(|&x| x == k).unwrap();
        let mut tf = Tester::new(&full, settings()).unwrap();
        let mut tr = Tester::new(&reduced, settings()).unwrap();
        for &k in &ks {
            let a = tf.test(k, false).unwrap();
            let b = tr.test(pos(k), false).unwrap();
            assert_eq!(a.passed, b.passed, "{}: edge {k}: {a:?} vs {b:?}", P::NAME);
            assert_eq!(a.passed, k != wrong, "{}: edge {k}: {a:?}", P::NAME);
            let rel = (a.ofc - b.ofc).abs() / a.ofc.abs().max(1.0);
            assert!(
                rel < 0.02,
                "{}: edge {k}: Δf {} (full) vs {} (reduced)",
                P::NAME,
                a.ofc,
                b.ofc
            );
        }
    }

    #[test]
    fn reduced_system_matches_the_plain_replay_2d_3d() {
        reduced_matches_full::<SE2, 3>();
        reduced_matches_full::<SE3, 6>();
    }

    /// The reduced system of an 80-pose chain revisiting its start eight times (one loop closure
    /// false, [`with_a_false_one`]), the false one's index and the loop closures in replay order.
    fn eight_revisits<P: Pose<D>, const D: usize>() -> (System<P, D>, usize, Vec<usize>) {
        let lcs = [
            (47, 2),
            (49, 4),
            (52, 6),
            (55, 9),
            (58, 12),
            (62, 16),
            (66, 20),
            (70, 25),
        ];
        let (g, wrong, ks) = with_a_false_one::<P, D>(80, &lcs, 5, 4);
        let chain = Chain::new(&g, "test").unwrap();
        (System::reduced(&g, &chain, &ks).unwrap(), wrong, ks)
    }

    /// With `updates`, the accepted loop closures are folded in: the covariance the next test
    /// uses is exactly `(H₀ + Σ J_kᵀ Ω_k J_k)⁻¹` (dense inverse), and the decisions and Δf agree with
    /// the plain procedure (re-optimised after every acceptance).
    fn folded_matches_plain<P: Pose<D>, const D: usize>() {
        let (sys, wrong, ks) = eight_revisits::<P, D>();
        let n_odo = sys.edges.len() - ks.len();
        let fast_settings = TestSettings {
            updates: 3,
            ..settings()
        };
        let mut plain = Tester::new(&sys, settings()).unwrap();
        let mut fast = Tester::new(&sys, fast_settings).unwrap();
        for k in n_odo..sys.edges.len() {
            let a = plain.test(k, false).unwrap();
            if !fast.folded.is_empty() {
                // the Woodbury covariance against the dense inverse of the folded system
                let n = fast.lin.dim();
                let mut h = DMatrix::from_fn(n, n, |r, c| fast.lin.hessian_entry(r, c));
                for u in &fast.folded {
                    let mut j = DMatrix::<f64>::zeros(D, n);
                    for (col, jb) in &u.blocks {
                        if let Some(col) = col {
                            j.view_mut((0, *col), (D, D)).copy_from(jb);
                        }
                    }
                    let e = sys.edges[u.edge.unwrap()].information;
                    let omega = DMatrix::from_fn(D, D, |r, c| e[(r, c)]);
                    h += j.transpose() * omega * &j;
                }
                let sigma = h.try_inverse().unwrap();
                assert_propagated_is(&mut fast, &sys.edges[k], &sigma, 1e-8);
            }
            let b = fast.test(k, false).unwrap();
            assert_eq!(a.passed, b.passed, "{}: edge {k}: {a:?} vs {b:?}", P::NAME);
            assert_eq!(b.passed, ks[k - n_odo] != wrong, "{}: edge {k}: {b:?}", P::NAME);
            let rel = (a.ofc - b.ofc).abs() / a.ofc.abs().max(1.0);
            // first-order agreement: the tests see the linearised optimum between re-linearisations
            assert!(
                rel < 0.05,
                "{}: edge {k}: Δf {} (plain) vs {} (folded)",
                P::NAME,
                a.ofc,
                b.ofc
            );
        }
        assert!(fast.folds >= 3, "{}: {} folds", P::NAME, fast.folds);
        assert!(fast.factorizations < plain.factorizations, "{}", P::NAME);
    }

    /// The largest relative gap of Δf between the plain procedure and folded updates with
    /// `recheck`, over a walk of `eight_revisits`, and the folded tester's rechecks.
    fn folded_gap<P: Pose<D>, const D: usize>(recheck: f64) -> (f64, usize, usize) {
        let (sys, _, ks) = eight_revisits::<P, D>();
        let n_odo = sys.edges.len() - ks.len();
        let fast_settings = TestSettings {
            updates: 3,
            recheck,
            ..settings()
        };
        let mut plain = Tester::new(&sys, settings()).unwrap();
        let mut fast = Tester::new(&sys, fast_settings).unwrap();
        let mut gap = 0.0f64;
        for k in n_odo..sys.edges.len() {
            let (a, b) = (plain.test(k, false).unwrap(), fast.test(k, false).unwrap());
            assert_eq!(a.passed, b.passed, "{}: edge {k}", P::NAME);
            gap = gap.max((a.ofc - b.ofc).abs() / a.ofc.abs().max(1.0));
        }
        (gap, fast.rechecks, fast.folds)
    }

    /// A test on folded updates near the threshold is taken on the re-optimised system: with a
    /// band wide enough for every test here, each test with folds pending is taken again, and Δf
    /// is the plain procedure's to a hundredth of the folded gap (the states then differ only by
    /// the Gauss–Newton tolerance).
    fn borderline_tests_are_taken_on_the_reoptimised_system<P: Pose<D>, const D: usize>() {
        let (gap0, rechecks0, folds0) = folded_gap::<P, D>(0.0);
        let (gap, rechecks, folds) = folded_gap::<P, D>(1e12);
        assert!(rechecks0 == 0 && folds0 >= 3, "{}: {rechecks0} {folds0}", P::NAME);
        assert!(
            rechecks >= 1 && folds >= 1,
            "{}: {rechecks} rechecks, {folds} folds",
            P::NAME
        );
        assert!(
            gap0 > 0.0 && gap < 0.01 * gap0,
            "{}: {gap} against {gap0}",
            P::NAME
        );
    }

    /// With folds pending, the poses a test reads on their paths ([`Tester::current`]) are the
    /// ones the whole state gets when it is written out ([`Tester::sync`]): the folds' move
    /// from the factorisation's state, and the chain from the front after it.
    fn pending_poses_are_the_written_ones<P: Pose<D>, const D: usize>() {
        let (sys, _, ks) = eight_revisits::<P, D>();
        let n_odo = sys.edges.len() - ks.len();
        let settings = TestSettings {
            updates: 6,
            ..settings()
        };
        let mut t = Tester::new(&sys, settings).unwrap();
        let mut checked = 0;
        for k in n_odo..sys.edges.len() {
            t.test(k, false).unwrap();
            if t.pending.is_empty() {
                continue;
            }
            let read: Vec<P> = (0..sys.initial.len())
                .map(|v| t.current([v]).unwrap()[0].0)
                .collect();
            let written = t.state().unwrap();
            for (v, (a, b)) in read.iter().zip(&written).enumerate() {
                let d = a.local(b);
                assert!(d.abs().max() < 1e-12, "{}: edge {k}: pose {v}: {d}", P::NAME);
            }
            checked += 1;
        }
        assert!(checked >= 2, "{}: {checked} states with folds pending", P::NAME);
    }

    #[test]
    fn pending_poses_are_the_written_ones_2d_3d() {
        pending_poses_are_the_written_ones::<SE2, 3>();
        pending_poses_are_the_written_ones::<SE3, 6>();
    }

    #[test]
    fn folded_updates_match_the_dense_covariance_and_the_plain_tests_2d_3d() {
        folded_matches_plain::<SE2, 3>();
        folded_matches_plain::<SE3, 6>();
        borderline_tests_are_taken_on_the_reoptimised_system::<SE2, 3>();
        borderline_tests_are_taken_on_the_reoptimised_system::<SE3, 6>();
    }

    /// A system of at most `updates` loop closures is tested exactly as without updates.
    #[test]
    fn small_systems_are_not_folded() {
        let lcs = [(47, 2), (49, 4), (52, 6)];
        let g = chain_graph::<SE2, 3>(60, &lcs, 2);
        let chain = Chain::new(&g, "test").unwrap();
        let mut ks: Vec<usize> = (59..g.edges.len()).collect();
        replay_order(&g.edges, &mut ks);
        let sys = System::reduced(&g, &chain, &ks).unwrap();
        let n_odo = sys.edges.len() - ks.len();
        let mut plain = Tester::new(&sys, settings()).unwrap();
        let mut fast = Tester::new(
            &sys,
            TestSettings {
                updates: 3,
                ..settings()
            },
        )
        .unwrap();
        for k in n_odo..sys.edges.len() {
            assert_eq!(plain.test(k, false).unwrap(), fast.test(k, false).unwrap());
        }
        assert_eq!(fast.folds, 0);
    }

    #[test]
    fn replay_order_puts_the_newest_pose_first_then_the_oldest_partner_last() {
        let g = chain_graph::<SE2, 3>(10, &[(8, 1), (3, 8), (7, 0), (8, 5)], 1);
        let mut ks: Vec<usize> = (9..13).collect();
        replay_order(&g.edges, &mut ks);
        // (7,0) has max 7; of the max-8 ones min descending: (8,5), (3,8), (8,1)
        assert_eq!(ks, vec![11, 12, 10, 9]);
    }
}
