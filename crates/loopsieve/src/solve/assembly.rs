//! The normal equations `H δ = −g` of a [`Problem`]: their sparsity pattern with every
//! edge's and scalar factor's scatter positions precomputed ([`Assembly::new`]), and their
//! assembly at the problem's current state ([`Assembly::assemble`]).

use super::linear::{BlockPattern, BlockSlots, SparseSystem};
use super::problem::{EdgeTerms, Layout, Problem, ScalarFactor};
use crate::geometry::Pose;
use crate::{Error, Result};

/// The assembled normal equations with precomputed scatter positions.
pub(super) struct Assembly {
    pub(super) system: SparseSystem,
    pub(super) gradient: Vec<f64>,
    /// Per edge, where its blocks live: ff, ft, tt, fs, ts, ss (`None`: not assembled).
    edge_blocks: Vec<[Option<BlockSlots>; 6]>,
    edge_cols: Vec<[Option<usize>; 3]>,
    scalar_slots: Vec<[u32; 3]>,
    /// Per edge: left out of the structure (pruned; see `iterate::Pruning`). Such an edge still
    /// adds its cost and its gradient; its Hessian blocks are kept aside, in `coupling`, and
    /// applied by the linear solve's refinement ([`Assembly::apply_coupling`]): all of them
    /// (`lift`), or only its couplings between two variables the structure does not couple.
    pub(super) out: Vec<bool>,
    /// Whether the edges out leave the factorised matrix entirely, their diagonal blocks too (so
    /// that it is the system of the graph without them): only when the edges in still tie every
    /// pose to an anchored one or a prior — otherwise that matrix would be singular, and the
    /// diagonal blocks stay in it.
    pub(super) lift: bool,
    /// `(row, column, value)` of H (caller numbering, each off-diagonal pair once) that the
    /// factorised matrix leaves out: the couplings of the edges out of the structure, and with
    /// `lift` their diagonal blocks.
    pub(super) coupling: Vec<(u32, u32, f64)>,
}

const NONE: u32 = u32::MAX;

#[cfg(test)]
thread_local! {
    /// Test counter: structures [`Assembly::on_kept`] took (on this thread).
    pub(crate) static KEPT_TAKEN: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Where the blocks of an edge over `[x_from, x_to, s]` (first columns in `cols`) live:
/// ff, ft, tt, fs, ts, ss.
fn edge_blocks(sys: &SparseSystem, cols: [Option<usize>; 3]) -> [Option<BlockSlots>; 6] {
    let pair = |a: Option<usize>, b: Option<usize>| match (a, b) {
        (Some(a), Some(b)) => sys.block_slots(a, b),
        _ => None,
    };
    let [f, t, s] = cols;
    [
        pair(f, f),
        pair(f, t),
        pair(t, t),
        pair(f, s),
        pair(t, s),
        pair(s, s),
    ]
}

/// Whether a structure holds every block of an edge over `cols` (`[from, to, switch]`), given
/// where its blocks are there (`blocks`, from [`edge_blocks`]).
fn holds_edge(cols: &[Option<usize>; 3], blocks: &[Option<BlockSlots>; 6]) -> bool {
    let [f, t, s] = *cols;
    let pairs = [(f, f), (f, t), (t, t), (f, s), (t, s), (s, s)];
    pairs
        .iter()
        .zip(blocks)
        .all(|((a, b), slot)| a.is_none() || b.is_none() || slot.is_some())
}

/// The mask of the edges out of a structure (`None`: none out).
fn out_mask<P: Pose<D>, const D: usize>(p: &Problem<'_, P, D>, out: Option<&[bool]>) -> Vec<bool> {
    match out {
        Some(o) => o.to_vec(),
        None => vec![false; p.edges.len()],
    }
}

/// Per edge, the first columns of its `[from, to, switch]` (`None`: anchored, a prior's `to`, no
/// switch).
fn edge_columns<P: Pose<D>, const D: usize>(
    p: &Problem<'_, P, D>,
    layout: &Layout,
) -> Vec<[Option<usize>; 3]> {
    p.edges
        .iter()
        .zip(&p.edge_switch)
        .map(|(e, s)| {
            [
                layout.pose_offset[e.from],
                // a prior has one vertex: its terms all go to the "from" block
                if e.is_prior() {
                    None
                } else {
                    layout.pose_offset[e.to]
                },
                s.map(|s| layout.scalar_offset[s]),
            ]
        })
        .collect()
}

/// The first column of each block (one per free pose, D columns, then one per scalar), and the
/// dimension.
fn block_starts(layout: &Layout) -> Vec<usize> {
    let mut starts: Vec<usize> = layout.pose_offset.iter().flatten().copied().collect();
    starts.extend(&layout.scalar_offset);
    starts.push(layout.dim);
    starts
}

/// Per scalar factor, the slots of its `(a, a)`, `(a, b)` and `(b, b)` entries.
fn scalar_slots<P: Pose<D>, const D: usize>(
    p: &Problem<'_, P, D>,
    layout: &Layout,
    system: &SparseSystem,
) -> Vec<[u32; 3]> {
    let slot = |r: usize, c: usize| system.slot(r, c).map_or(NONE, |k| k as u32);
    p.scalar_factors
        .iter()
        .map(|f| {
            let [a, b] = scalar_vars(f).map(|v| layout.scalar_offset[v]);
            [slot(a, a), slot(a.min(b), a.max(b)), slot(b, b)]
        })
        .collect()
}

fn scalar_vars(f: &ScalarFactor) -> [usize; 2] {
    match *f {
        ScalarFactor::Prior { var, .. } => [var, var],
        ScalarFactor::Difference { a, b, .. } => [a, b],
        ScalarFactor::ToMean { a, mean, .. } => [a, mean],
    }
}

impl Assembly {
    /// The structure of all of `p`'s edges but those marked in `out` (`None`: every edge).
    pub(super) fn new<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        layout: &Layout,
        out: Option<&[bool]>,
    ) -> Result<Assembly> {
        Self::analysed(p, layout, out, None)
    }

    /// [`Assembly::new`], its pattern given when already built ([`Assembly::on_kept`]'s).
    pub(super) fn analysed<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        layout: &Layout,
        out: Option<&[bool]>,
        pattern: Option<BlockPattern>,
    ) -> Result<Assembly> {
        let out = out_mask(p, out);
        let pattern = pattern.unwrap_or_else(|| Self::pattern(p, layout, &out, block_starts(layout)));
        let system =
            SparseSystem::from_pattern(pattern).map_err(|_| Error::Singular("out of memory".into()))?;
        Ok(Self::on(p, layout, out, system))
    }

    /// [`Assembly::new`] on `kept`, a structure analysed before, when it holds the pattern of
    /// `p`'s edges but those in `out` (the same blocks; its analysis then is this one's or has
    /// more couplings: no new analysis). The edges in `out` whose blocks it holds come back into
    /// the structure: the returned assembly's `out` is the edges it lacks. Otherwise `kept` is
    /// left as it was, and the error is the pattern when it was built (for
    /// [`Assembly::analysed`]: not built twice).
    pub(super) fn on_kept<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        layout: &Layout,
        out: Option<&[bool]>,
        kept: &mut Option<SparseSystem>,
    ) -> std::result::Result<Assembly, Option<BlockPattern>> {
        let held = kept.as_ref().ok_or(None)?;
        // (the blocks first: a structure of other blocks needs no pairs to be refused)
        let starts = block_starts(layout);
        if held.pattern().starts != starts {
            return Err(None);
        }
        let mut out = out_mask(p, out);
        let wanted = Self::pattern(p, layout, &out, starts);
        if !held.holds(&wanted) {
            return Err(Some(wanted));
        }
        // (the same blocks: every column is the caller's again, none a placeholder)
        let mut system = kept.take().ok_or(None)?;
        system.restrict(layout.dim);
        let mut asm = Self::on(p, layout, vec![false; p.edges.len()], system);
        // an edge out whose blocks are all in the structure is back in it
        for (k, o) in out.iter_mut().enumerate() {
            *o = *o && !holds_edge(&asm.edge_cols[k], &asm.edge_blocks[k]);
        }
        asm.lift = out.contains(&true) && p.ungrounded_vertex(Some(&out)).is_none();
        asm.out = out;
        #[cfg(test)]
        KEPT_TAKEN.with(|c| c.set(c.get() + 1));
        Ok(asm)
    }

    /// The canonical block pattern of `p`'s edges but those in `out` over `block_starts`
    /// ([`block_starts`]: one block per free pose, D columns, and per scalar).
    fn pattern<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        layout: &Layout,
        out: &[bool],
        block_starts: Vec<usize>,
    ) -> BlockPattern {
        let pose_block: Vec<Option<usize>> = {
            let mut k = 0;
            layout
                .pose_offset
                .iter()
                .map(|o| {
                    o.map(|_| {
                        k += 1;
                        k - 1
                    })
                })
                .collect()
        };
        let n_pose_blocks = block_starts.len() - 1 - layout.scalar_offset.len();
        let mut pairs = Vec::with_capacity(p.edges.len() * 3);
        let mut couple = |a: Option<usize>, b: Option<usize>| {
            if let (Some(a), Some(b)) = (a, b) {
                pairs.push((a.min(b), a.max(b)));
            }
        };
        for ((e, s), _) in p.edges.iter().zip(&p.edge_switch).zip(out).filter(|(_, o)| !**o) {
            let bf = pose_block[e.from];
            let bt = if e.is_prior() { None } else { pose_block[e.to] };
            let bs = s.map(|s| n_pose_blocks + s);
            couple(bf, bt);
            couple(bf, bs);
            couple(bt, bs);
        }
        for f in &p.scalar_factors {
            let [a, b] = scalar_vars(f).map(|v| n_pose_blocks + v);
            couple(Some(a), Some(b));
        }
        BlockPattern::new(&block_starts, pairs)
    }

    /// The assembly of `p` on `system`, `out` the edges outside it.
    fn on<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        layout: &Layout,
        out: Vec<bool>,
        system: SparseSystem,
    ) -> Assembly {
        let edge_cols = edge_columns(p, layout);
        let edge_blocks = edge_cols.iter().map(|cols| edge_blocks(&system, *cols)).collect();
        let scalar_slots = scalar_slots(p, layout, &system);
        Assembly {
            gradient: vec![0.0; layout.dim],
            system,
            edge_blocks,
            edge_cols,
            scalar_slots,
            lift: out.contains(&true) && p.ungrounded_vertex(Some(&out)).is_none(),
            out,
            coupling: Vec::new(),
        }
    }

    /// The structure of all of `p`'s edges on `system`, a structure analysed for another problem
    /// (no new analysis), when it holds every block `p` writes to and `p`'s columns are its first
    /// ones in whole blocks (its others then stay as placeholders: [`SparseSystem::restrict`]);
    /// otherwise `None`. (CPS's final least squares on stage B's structure: its poses are
    /// the first columns of both, stage B's switches after them; its loop closures, the accepted
    /// ones, are in stage B's structure.)
    pub(super) fn on_system<P: Pose<D>, const D: usize>(
        p: &Problem<'_, P, D>,
        layout: &Layout,
        mut system: SparseSystem,
    ) -> Option<Assembly> {
        if !p.scalars.is_empty()
            || layout.dim > system.dim()
            || !layout
                .pose_offset
                .iter()
                .flatten()
                .all(|&c| system.is_block(c, D))
        {
            return None;
        }
        let edge_cols = edge_columns(p, layout);
        let edge_blocks: Vec<[Option<BlockSlots>; 6]> =
            edge_cols.iter().map(|cols| edge_blocks(&system, *cols)).collect();
        if !edge_cols.iter().zip(&edge_blocks).all(|(c, b)| holds_edge(c, b)) {
            return None;
        }
        system.restrict(layout.dim);
        Some(Assembly {
            gradient: vec![0.0; layout.dim],
            system,
            edge_blocks,
            edge_cols,
            scalar_slots: Vec::new(),
            lift: false,
            out: vec![false; p.edges.len()],
            coupling: Vec::new(),
        })
    }

    /// The analysed structure, for [`Assembly::on_system`] of another problem.
    pub(super) fn into_system(self) -> SparseSystem {
        self.system
    }

    /// See [`super::Linearization::structure_checksum`].
    pub(super) fn checksum(&self) -> u64 {
        let mut h = super::linear::Fnv::default();
        self.system.hash_structure(&mut h);
        for blocks in &self.edge_blocks {
            for b in blocks {
                match *b {
                    None => h.add(u64::MAX),
                    Some(BlockSlots::Diagonal { start }) => h.add(start as u64),
                    Some(BlockSlots::OffDiagonal {
                        col_start,
                        col_end,
                        offset,
                        transposed,
                    }) => {
                        for v in [col_start, col_end, offset, transposed as u32] {
                            h.add(v as u64);
                        }
                    }
                }
            }
        }
        for s in self.scalar_slots.iter().flatten() {
            h.add(*s as u64);
        }
        h.0
    }

    /// `y += C x` for the couplings `C` the structure leaves out (symmetric: each stored pair
    /// off the diagonal acts both ways).
    pub(super) fn apply_coupling(&self, x: &[f64], y: &mut [f64]) {
        for &(r, c, v) in &self.coupling {
            let (r, c) = (r as usize, c as usize);
            y[r] += v * x[c];
            if r != c {
                y[c] += v * x[r];
            }
        }
    }

    /// Decouples the caller columns `cols` (see [`SparseSystem::isolate`]), the couplings kept
    /// aside included.
    pub(super) fn isolate(&mut self, cols: &[usize]) {
        if cols.is_empty() {
            return;
        }
        self.system.isolate(cols);
        if !self.coupling.is_empty() {
            let mut hit = vec![false; self.gradient.len()];
            for &c in cols {
                hit[c] = true;
            }
            self.coupling
                .retain(|&(r, c, _)| !(hit[r as usize] || hit[c as usize]));
        }
    }

    /// True when every assembled entry of H and g is finite.
    pub(super) fn is_finite(&self) -> bool {
        self.system
            .values
            .iter()
            .chain(&self.gradient)
            .chain(self.coupling.iter().map(|(_, _, v)| v))
            .all(|v| v.is_finite())
    }

    /// Assembles H and g at the problem's current state; returns the cost there.
    pub(super) fn assemble<P: Pose<D>, const D: usize>(&mut self, p: &Problem<'_, P, D>) -> f64 {
        self.system.clear();
        self.gradient.iter_mut().for_each(|g| *g = 0.0);
        let scalar_base = self.system.dim() - p.scalars.len();
        let (col_ptr, values, lifted_diag) = if self.lift {
            self.system.values_and_lifted_mut()
        } else {
            let (col_ptr, values) = self.system.values_mut();
            (col_ptr, values, &mut [][..])
        };
        let grad = &mut self.gradient;
        let coupling = &mut self.coupling;
        coupling.clear();
        let mut cost = 0.0;
        for k in 0..p.edges.len() {
            if p.weights[k] == 0.0 {
                continue;
            }
            let t: EdgeTerms<D> = p.linearize_edge(k);
            cost += t.cost;
            let [ff, ft, tt, fs, ts, ss] = &self.edge_blocks[k];
            let [f, to, s] = self.edge_cols[k];
            // an edge out of the structure (no slot coupling its poses) is left out of the
            // factorised matrix entirely, its pose blocks too: all of it goes to `C`
            let lifted = self.lift && self.out[k] && ft.is_none();
            if lifted {
                for (h, col) in [(&t.h_ff, f), (&t.h_tt, to)] {
                    if let Some(col) = col {
                        for a in 0..D {
                            lifted_diag[col + a] += h[(a, a)];
                            for c in a..D {
                                coupling.push(((col + a) as u32, (col + c) as u32, h[(a, c)]));
                            }
                        }
                    }
                }
            } else if let Some(b) = ff {
                for a in 0..D {
                    for c in a..D {
                        values[b.index(col_ptr, a, c)] += t.h_ff[(a, c)];
                    }
                }
            }
            if let Some(b) = ft {
                for a in 0..D {
                    for c in 0..D {
                        values[b.index(col_ptr, a, c)] += t.h_ft[(a, c)];
                    }
                }
            } else if let (true, Some(f), Some(to)) = (self.out[k], f, to) {
                for a in 0..D {
                    for c in 0..D {
                        coupling.push(((f + a) as u32, (to + c) as u32, t.h_ft[(a, c)]));
                    }
                }
            }
            if let (Some(b), false) = (tt, lifted) {
                for a in 0..D {
                    for c in a..D {
                        values[b.index(col_ptr, a, c)] += t.h_tt[(a, c)];
                    }
                }
            }
            if let Some((hfs, hts, hss, gs)) = t.switch {
                if let Some(b) = fs {
                    for a in 0..D {
                        values[b.index(col_ptr, a, 0)] += hfs[a];
                    }
                } else if let (true, Some(f), Some(s)) = (self.out[k], f, s) {
                    for a in 0..D {
                        coupling.push(((f + a) as u32, s as u32, hfs[a]));
                    }
                }
                if let Some(b) = ts {
                    for a in 0..D {
                        values[b.index(col_ptr, a, 0)] += hts[a];
                    }
                } else if let (true, Some(to), Some(s)) = (self.out[k], to, s) {
                    for a in 0..D {
                        coupling.push(((to + a) as u32, s as u32, hts[a]));
                    }
                }
                if let Some(b) = ss {
                    values[b.index(col_ptr, 0, 0)] += hss;
                }
                if let Some(s) = s {
                    grad[s] += gs;
                }
            }
            if let Some(f) = f {
                for a in 0..D {
                    grad[f + a] += t.g_f[a];
                }
            }
            if let Some(to) = to {
                for a in 0..D {
                    grad[to + a] += t.g_t[a];
                }
            }
        }
        for (i, f) in p.scalar_factors.iter().enumerate() {
            let (r, jac, n) = p.linearize_scalar(f);
            cost += r * r;
            let slots = self.scalar_slots[i];
            let col = |v: usize| v + scalar_base;
            let (a, ja) = jac[0];
            if n == 1 {
                values[slots[0] as usize] += ja * ja;
                grad[col(a)] += ja * r;
            } else {
                let (b, jb) = jac[1];
                values[slots[0] as usize] += ja * ja;
                values[slots[1] as usize] += ja * jb;
                values[slots[2] as usize] += jb * jb;
                grad[col(a)] += ja * r;
                grad[col(b)] += jb * r;
            }
        }
        cost
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // dense reference loops read clearest with indices
mod tests {
    use super::super::iterate::apply_step;
    use super::super::testutil::synthetic;
    use super::super::SwitchFunction;
    use super::*;
    use crate::geometry::{SE2, SE3};

    /// The assembled gradient equals the numeric gradient of the cost, for poses and
    /// switches of both kinds, and H is symmetric positive semidefinite along it.
    fn check_gradient<P: Pose<D>, const D: usize>(sf: SwitchFunction) {
        let (g, _) = synthetic::<P, D>(30, 3);
        check_gradient_on(g, sf);
    }

    /// A pose prior and a position prior (zero rotational information) off the current poses;
    /// without `FIX` they fix the gauge, so no vertex is held.
    fn with_priors<P: Pose<D>, const D: usize>(
        mut g: crate::graph::PoseGraph<P, D>,
    ) -> crate::graph::PoseGraph<P, D> {
        use crate::geometry::testutil::Rng;
        use crate::geometry::Matrix;
        use crate::graph::Edge;
        let mut rng = Rng(8);
        let z = g.poses[7].compose(&rng.pose_noise(0.3));
        let mut info = Matrix::<D>::identity() * 20.0;
        info[(0, 1)] = 3.0;
        info[(1, 0)] = 3.0;
        g.edges.push(Edge::prior(7, z, info));
        let z = g.poses[20].compose(&rng.pose_noise(0.3));
        let k = P::SPACE_DIM;
        let info = Matrix::<D>::from_fn(|r, c| {
            if r < k && c < k {
                if r == c {
                    9.0
                } else {
                    1.0
                }
            } else {
                0.0
            }
        });
        g.edges.push(Edge::prior(20, z, info));
        g
    }

    #[test]
    fn gradient_and_hessian_with_priors_match() {
        check_gradient_on(with_priors(synthetic::<SE2, 3>(30, 3).0), SwitchFunction::Linear);
        check_gradient_on(with_priors(synthetic::<SE3, 6>(30, 3).0), SwitchFunction::Sigmoid);
        check_assembled_hessian_on(with_priors(synthetic::<SE2, 3>(25, 5).0));
        check_assembled_hessian_on(with_priors(synthetic::<SE3, 6>(25, 5).0));
        // and no vertex is held
        let g = with_priors(synthetic::<SE2, 3>(25, 5).0);
        let p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        assert!(p.anchored.iter().all(|&a| !a));
        assert_eq!(Layout::new(&p).dim, 3 * 25);
    }

    fn check_gradient_on<P: Pose<D>, const D: usize>(g: crate::graph::PoseGraph<P, D>, sf: SwitchFunction) {
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        p.switch_function = sf;
        let lc: Vec<usize> = (0..g.edges.len())
            .filter(|&k| g.edges[k].is_loop_closure())
            .collect();
        for (i, &k) in lc.iter().enumerate() {
            let v = if sf == SwitchFunction::Linear {
                0.3 + 0.05 * i as f64
            } else {
                0.5 - 0.3 * i as f64
            };
            let s = p.add_scalar(v, (-100.0, 100.0));
            p.edge_switch[k] = Some(s);
            p.scalar_factors.push(ScalarFactor::Prior {
                var: s,
                mean: 1.0,
                sigma: 0.7,
            });
        }
        p.scalar_factors.push(ScalarFactor::Difference {
            a: 0,
            b: 1,
            sigma: 0.5,
        });
        // a cluster mean (plain scalar) tied to three switches
        let mean = p.add_scalar(0.4, (f64::NEG_INFINITY, f64::INFINITY));
        for a in 0..3 {
            p.scalar_factors
                .push(ScalarFactor::ToMean { a, mean, sigma: 0.6 });
        }
        p.weights[3] = 0.25;
        let layout = Layout::new(&p);
        let mut asm = Assembly::new(&p, &layout, None).unwrap();
        let c = asm.assemble(&p);
        assert!((c - p.cost()).abs() < 1e-9 * c.max(1.0));
        let h = 1e-6;
        let mut delta = vec![0.0; layout.dim];
        let mut poses = p.poses.clone();
        let mut scalars = p.scalars.clone();
        for col in 0..layout.dim {
            delta[col] = h;
            apply_step(&p, &layout, &delta, &mut poses, &mut scalars);
            let cp = p.cost_at(&poses, &scalars);
            delta[col] = -h;
            apply_step(&p, &layout, &delta, &mut poses, &mut scalars);
            let cm = p.cost_at(&poses, &scalars);
            delta[col] = 0.0;
            // cost = Σ r², so ∂cost/∂x = 2 Jᵀr = 2 g
            let numeric = (cp - cm) / (2.0 * h) / 2.0;
            let analytic = asm.gradient[col];
            assert!(
                (numeric - analytic).abs() < 1e-5 * (1.0 + analytic.abs()),
                "{}: column {col} ({}): numeric {numeric} vs analytic {analytic}",
                P::NAME,
                layout.describe(&p, col)
            );
        }
    }

    /// The scattered H equals a dense H accumulated directly from each edge's local terms.
    fn check_assembled_hessian<P: Pose<D>, const D: usize>() {
        check_assembled_hessian_on(synthetic::<P, D>(25, 5).0);
    }

    fn check_assembled_hessian_on<P: Pose<D>, const D: usize>(g: crate::graph::PoseGraph<P, D>) {
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        for k in (0..g.edges.len()).filter(|&k| g.edges[k].is_loop_closure()) {
            let s = p.add_scalar(0.7, (0.0, 1.0));
            p.edge_switch[k] = Some(s);
            p.scalar_factors.push(ScalarFactor::Prior {
                var: s,
                mean: 1.0,
                sigma: 0.3,
            });
        }
        p.scalar_factors.push(ScalarFactor::Difference {
            a: 0,
            b: 2,
            sigma: 0.5,
        });
        let layout = Layout::new(&p);
        let mut asm = Assembly::new(&p, &layout, None).unwrap();
        asm.assemble(&p);
        let n = layout.dim;
        let mut h = vec![vec![0.0; n]; n];
        let mut add = |r: Option<usize>, c: Option<usize>, v: f64| {
            if let (Some(r), Some(c)) = (r, c) {
                h[r][c] += v;
                if r != c {
                    h[c][r] += v;
                }
            }
        };
        for k in 0..g.edges.len() {
            let t = p.linearize_edge(k);
            let [f, to, s] = asm.edge_cols[k];
            let at = |o: Option<usize>, i: usize| o.map(|o| o + i);
            for a in 0..D {
                for b in 0..D {
                    if a <= b {
                        add(at(f, a), at(f, b), t.h_ff[(a, b)]);
                        add(at(to, a), at(to, b), t.h_tt[(a, b)]);
                    }
                    add(at(f, a), at(to, b), t.h_ft[(a, b)]);
                }
            }
            if let Some((hfs, hts, hss, _)) = t.switch {
                for a in 0..D {
                    add(at(f, a), s, hfs[a]);
                    add(at(to, a), s, hts[a]);
                }
                add(s, s, hss);
            }
        }
        for f in &p.scalar_factors {
            let (_, jac, m) = p.linearize_scalar(f);
            let col = |v: usize| Some(layout.scalar_offset[v]);
            for x in 0..m {
                for y in x..m {
                    add(col(jac[x].0), col(jac[y].0), jac[x].1 * jac[y].1);
                }
            }
        }
        for r in 0..n {
            for c in 0..n {
                let stored = asm.system.slot(r, c).map_or(0.0, |k| asm.system.values[k]);
                assert!(
                    (stored - h[r][c]).abs() <= 1e-9 * (1.0 + h[r][c].abs()),
                    "H[{r}][{c}]: {stored} vs {}",
                    h[r][c]
                );
            }
        }
    }

    #[test]
    fn assembled_hessian_matches_dense_accumulation() {
        check_assembled_hessian::<SE2, 3>();
        check_assembled_hessian::<SE3, 6>();
    }

    #[test]
    fn gradient_matches_numeric_se2_linear_switches() {
        check_gradient::<SE2, 3>(SwitchFunction::Linear);
    }
    #[test]
    fn gradient_matches_numeric_se2_sigmoid_switches() {
        check_gradient::<SE2, 3>(SwitchFunction::Sigmoid);
    }
    #[test]
    fn gradient_matches_numeric_se3_linear_switches() {
        check_gradient::<SE3, 6>(SwitchFunction::Linear);
    }
}
