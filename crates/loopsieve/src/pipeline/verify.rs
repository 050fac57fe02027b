//! Verification: a method's answer checked against its own solution and moved to the nearest
//! fixed point of truncated least squares (TLS).
//!
//! The truncated cost of poses `x` is `F(x) = Σ_known eᵀΩe + Σ_lc min(eᵀΩe, c)`: odometry and priors
//! count fully, a loop closure counts its χ² up to the gate `c` (a rejected one costs `c`, whatever its
//! error). Starting from a method's poses the stage alternates
//!
//! 1. *demote / re-admit*: every loop closure with `eᵀΩe < c` at the current poses is accepted, the
//!    rest rejected;
//! 2. *solve*: least squares on the known edges + the accepted loop closures, from the current poses;
//!
//! until the accepted set repeats (each alternation lowers `F` or keeps it: step 1 minimises `F` over
//! the set for fixed poses, step 2 over the poses for a fixed set). Then *admission*: the rejected loop
//! closures with `eᵀΩe < admit · c` — violated, but by less than the map would bend to fit a random
//! false one — are accepted together and the alternation runs again from there; the result is kept when
//! `F` dropped (a loop closure rejected by a test against odometry alone can fit the whole map: its χ²
//! gate saw only the odometry's covariance), else the previous fixed point stays. With
//! `admit_bound`, a candidate the map predicts at more than that many variance factors
//! (`predicted_chi2`) is not tried. Rounds are bounded (`max_rounds` alternations in all).
//!
//! Two answers to one graph are compared by `F` at their fixed points: the lower wins ([`pick`]). `F`
//! uses the information as given: with information far from calibrated (errors far below or above
//! their stated σ) the gate means something else, see docs/methods.md.

use crate::geometry::{Matrix, Pose};
use crate::graph::PoseGraph;
use crate::solve::linear::SparseSystem;
use crate::solve::{Linearization, Options, Problem, Report, Silent, Solver};
use crate::Result;
use nalgebra::Cholesky;

/// The stage's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerifySettings {
    /// The gate `c` on `eᵀΩe` (χ²).
    pub threshold: f64,
    /// Rejected loop closures with `eᵀΩe < admit · c` are tried back (0: no admission).
    pub admit: f64,
    /// A candidate of the admission is tried only when its predicted χ² (`predicted_chi2`: what
    /// the least-squares cost rises by when it is added) is at most this times the fixed point's
    /// variance factor σ̂₀² (`f64::INFINITY`: no bound).
    pub admit_bound: f64,
    /// Most alternations (solves) in all ([`polish`] has as many again).
    pub max_rounds: usize,
    /// Most iterations of an alternation's solve (0: the solver's limit). A fixed point reached
    /// after a solve stopped there is not yet exact (its poses are not its set's optimum):
    /// [`polish`] makes it so.
    pub inner_iterations: usize,
}

/// A verified answer.
#[derive(Clone, Debug)]
pub struct Verified<P> {
    pub poses: Vec<P>,
    /// Per edge: accepted (known edges always).
    pub accepted: Vec<bool>,
    /// The truncated cost `F` at `poses`.
    pub cost: f64,
    /// Least-squares solves run.
    pub solves: usize,
    /// Loop closures accepted now and not in the answer given, and the reverse.
    pub admitted: usize,
    pub demoted: usize,
    /// The alternation stopped at a fixed point (false: `max_rounds` ran out).
    pub converged: bool,
    /// The poses are the least-squares optimum of `accepted` (false: the last solve stopped at
    /// [`VerifySettings::inner_iterations`]; `cost` is then an upper bound of the optimum's).
    pub exact: bool,
    /// The solver's report of the last solve (`None` when no solve ran).
    pub report: Option<Report>,
}

/// One answer of a comparison, as reported.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// Where it came from (`cps`, `dcs`).
    pub name: &'static str,
    /// The truncated cost `F` (after verification when it ran).
    pub cost: f64,
    /// Loop closures accepted.
    pub accepted: usize,
    /// Loop closures whose verdict differs from the first answer's (cps's, verified, before any
    /// descent: the first's own is 0 unless the descent changed it).
    pub differs: usize,
    /// Verification: loop closures admitted / demoted against the answer given, solves, and
    /// whether the alternation reached a fixed point (not verified: 0, 0, 0, true).
    pub admitted: usize,
    pub demoted: usize,
    pub solves: usize,
    pub converged: bool,
}

/// Answers compared by their truncated cost, and the one chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// The gate `c` (χ²).
    pub threshold: f64,
    pub answers: Vec<Answer>,
    /// Index into `answers`.
    pub chosen: usize,
    /// The descent from the chosen answer, when it ran (its report in `answers` is after it).
    pub descent: Option<Descent>,
}

impl<P> Verified<P> {
    /// This answer's report on `g` under `name`; `first` is the first answer's verdicts.
    pub fn answer<const D: usize>(&self, name: &'static str, g: &PoseGraph<P, D>, first: &[bool]) -> Answer
    where
        P: Pose<D>,
    {
        let lcs = g.edges.iter().zip(&self.accepted);
        Answer {
            name,
            cost: self.cost,
            accepted: lcs.filter(|(e, &a)| e.is_loop_closure() && a).count(),
            differs: differing(g, &self.accepted, first),
            admitted: self.admitted,
            demoted: self.demoted,
            solves: self.solves,
            converged: self.converged,
        }
    }
}

/// Loop closures of `g` accepted in one of `a`, `b` (verdicts per edge) and not in the other.
pub fn differing<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, a: &[bool], b: &[bool]) -> usize {
    let (only_a, only_b) = changes(g, a, b);
    only_a + only_b
}

/// An answer taken as it is (no verification): its poses, verdicts and truncated cost.
pub fn unverified<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    poses: Vec<P>,
    accepted: Vec<bool>,
    c: f64,
) -> Verified<P> {
    let cost = truncated_cost(g, &poses, c);
    Verified {
        poses,
        accepted,
        cost,
        solves: 0,
        admitted: 0,
        demoted: 0,
        converged: true,
        exact: true,
        report: None,
    }
}

/// Per edge `eᵀΩe` at `poses`.
pub(crate) fn chi2_at<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, poses: &[P]) -> Vec<f64> {
    let p = Problem::new(&g.ids, poses.to_vec(), &g.edges, &g.fixed);
    (0..g.edges.len()).map(|k| p.edge_chi2(k)).collect()
}

/// The truncated cost of per-edge χ² values.
fn truncated<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, chi2: &[f64], c: f64) -> f64 {
    (g.edges.iter().zip(chi2))
        .map(|(e, &x)| if e.is_loop_closure() { x.min(c) } else { x })
        .sum()
}

/// The truncated cost `F` of `poses` with gate `c`.
pub fn truncated_cost<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, poses: &[P], c: f64) -> f64 {
    truncated(g, &chi2_at(g, poses), c)
}

/// Per edge: known, or a loop closure with `χ² < c`.
fn gate<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, chi2: &[f64], c: f64) -> Vec<bool> {
    (g.edges.iter().zip(chi2))
        .map(|(e, &x)| !e.is_loop_closure() || x < c)
        .collect()
}

/// `keep` with the loop closures of `χ² < reach`: an admission's candidates, a held structure.
fn widened<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    keep: &[bool],
    chi2: &[f64],
    reach: f64,
) -> Vec<bool> {
    (g.edges.iter().enumerate())
        .map(|(k, e)| keep[k] || (e.is_loop_closure() && chi2[k] < reach))
        .collect()
}

/// One state of the alternation.
struct State<P> {
    poses: Vec<P>,
    keep: Vec<bool>,
    chi2: Vec<f64>,
    cost: f64,
}

struct Run<'a, P: Pose<D>, const D: usize> {
    g: &'a PoseGraph<P, D>,
    s: &'a VerifySettings,
    opts: &'a Options,
    solves: usize,
    report: Option<Report>,
    /// The edges of the structure to analyse at the first solve ([`Run::hold`]), then the
    /// analysed structure the solves start from: a solve whose set it holds takes it as it is;
    /// one it does not hold analyses its own, which is kept instead.
    wider: Option<Vec<bool>>,
    kept: Option<SparseSystem>,
}

impl<'a, P: Pose<D>, const D: usize> Run<'a, P, D> {
    fn new(g: &'a PoseGraph<P, D>, s: &'a VerifySettings, opts: &'a Options) -> Self {
        Run {
            g,
            s,
            opts,
            solves: 0,
            report: None,
            wider: None,
            kept: None,
        }
    }

    /// The solves to come (if any) start from one analysed structure: `wider`'s edges (a set with
    /// the loop closures that could join it, [`widened`]), analysed at the first solve. The alternation's sets grow and shrink by a few loop closures a step, and an
    /// analysis (ordering, symbolic factorisation) of each set was 25–30 % of a solve of two
    /// iterations (Bicocca, intel, a 100,000-pose grid). The solves' steps are their own sets'
    /// (the structure's other loop closures are not assembled), in another rounding.
    fn hold(&mut self, wider: Vec<bool>) {
        self.wider = Some(wider);
    }

    /// The verified answer of the alternation's end `st`, after `earlier` solves of a run before
    /// this one; `given`: the answer the verification started from (admitted / demoted counts).
    fn verified(
        self,
        st: State<P>,
        given: &[bool],
        converged: bool,
        exact: bool,
        earlier: usize,
    ) -> Verified<P> {
        let (admitted, demoted) = changes(self.g, &st.keep, given);
        Verified {
            poses: st.poses,
            accepted: st.keep,
            cost: st.cost,
            solves: earlier + self.solves,
            admitted,
            demoted,
            converged,
            exact,
            report: self.report,
        }
    }

    /// Least squares on `keep` from `poses`, at most [`VerifySettings::inner_iterations`]
    /// iterations when `capped`; the poses and whether they are the optimum (the solve converged,
    /// or ran to the solver's own limit).
    fn solve(&mut self, poses: Vec<P>, keep: &[bool], capped: bool) -> Result<(Vec<P>, bool)> {
        let mut opts = *self.opts;
        if capped && self.s.inner_iterations > 0 {
            opts.max_iterations = opts.max_iterations.min(self.s.inner_iterations);
        }
        if let Some(wider) = self.wider.take() {
            let edges = self.g.edges_where(&wider);
            let problem = Problem::new(&self.g.ids, poses.clone(), &edges, &self.g.fixed);
            self.kept = Some(Solver::new(&problem)?.into_system());
        }
        let (poses, report) =
            super::least_squares_from(self.g, keep, poses, None, &opts, &mut Silent, &mut self.kept)?;
        let exact = report.converged || opts.max_iterations == self.opts.max_iterations;
        self.report = Some(report);
        self.solves += 1;
        Ok((poses, exact))
    }

    fn state(&self, poses: Vec<P>, keep: Vec<bool>) -> State<P> {
        let chi2 = chi2_at(self.g, &poses);
        let cost = truncated(self.g, &chi2, self.s.threshold);
        State {
            poses,
            keep,
            chi2,
            cost,
        }
    }

    /// The alternation from `keep` solved at `poses`, to its end: the state, whether it is a
    /// fixed point (the set repeated) and whether its poses are its set's optimum. `solved`:
    /// `poses` are already the least-squares optimum of `keep` (no first solve); `capped`: solves
    /// of at most [`VerifySettings::inner_iterations`].
    fn fixed_point(
        &mut self,
        poses: Vec<P>,
        keep: Vec<bool>,
        solved: bool,
        capped: bool,
    ) -> Result<(State<P>, bool, bool)> {
        let (poses, mut exact) = if solved {
            (poses, true)
        } else {
            self.solve(poses, &keep, capped)?
        };
        let mut st = self.state(poses, keep);
        loop {
            let next = gate(self.g, &st.chi2, self.s.threshold);
            if next == st.keep {
                return Ok((st, true, exact));
            }
            if self.solves >= self.s.max_rounds {
                return Ok((st, false, exact));
            }
            let (poses, e) = self.solve(st.poses, &next, capped)?;
            st = self.state(poses, next);
            exact = e;
        }
    }
}

/// Takes out of `candidates` (a fixed point's set `best.keep` and the loop closures to admit) each
/// one whose predicted χ² at `best` exceeds `bound` × the variance factor of `best`: a random false
/// loop closure can fit under the gate `c` by bending the map when the information is far looser
/// than the residuals (manhattan, σ̂₀² ≈ 0.024: a false one predicted at χ² 7.1 < c = 7.8 is 290 σ̂₀²
/// away, the accepted true ones' removal gains at most 15), while a true one rescued is a residual of
/// the map's own scale (intel, σ̂₀² ≈ 0.28: the rescued ones at most 34 σ̂₀²; smallgrid3d's loop
/// closure 233, 40). No bound without a variance factor.
fn bar_unlikely<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    best: &State<P>,
    candidates: &mut [bool],
    bound: f64,
) -> Result<()> {
    // (the state's χ² are at its poses)
    let Some(factor) = super::calibrate::factor_of_chi2::<D>(&best.chi2, &best.keep, best.poses.len()) else {
        return Ok(());
    };
    for (k, x) in predicted_chi2(g, &best.poses, &best.keep, candidates)? {
        if x > bound * factor {
            candidates[k] = false;
        }
    }
    Ok(())
}

/// Verifies an answer (`poses`, `accepted`) of `g`: the TLS fixed point from it with admission (see
/// the module docs). `opts` drive every least-squares solve. `solved`: `poses` are the least-squares
/// optimum of `accepted` (when the first gate keeps exactly `accepted`, no first solve). `known`: a
/// fixed point found before; when the first gate keeps exactly its set, or an admission's
/// candidates are exactly its set (and it has the lower truncated cost), the alternation would
/// solve the same least-squares problem again and arrive there: it is returned (no solve).
pub fn verify<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    poses: Vec<P>,
    accepted: &[bool],
    s: &VerifySettings,
    opts: &Options,
    solved: bool,
    known: Option<&Verified<P>>,
) -> Result<Verified<P>> {
    let mut run = Run::new(g, s, opts);
    // the known fixed point, its counts against this answer, after `solves` of this run
    let known_after = |k: &Verified<P>, solves: usize| {
        let (admitted, demoted) = changes(g, &k.accepted, accepted);
        Verified {
            solves,
            admitted,
            demoted,
            ..k.clone()
        }
    };
    // the first gate at the answer's own poses (they need not be a least-squares optimum: a
    // reweighting method's are not), then the alternation
    let chi2 = chi2_at(g, &poses);
    let keep = gate(g, &chi2, s.threshold);
    if let Some(k) = known.filter(|k| k.accepted == keep) {
        return Ok(known_after(k, 0));
    }
    let already = solved && keep == accepted;
    // (the alternation gates at c, the admission reaches admit · c)
    run.hold(widened(g, &keep, &chi2, s.admit.max(1.0) * s.threshold));
    let (mut best, mut converged, mut exact) = run.fixed_point(poses, keep, already, true)?;
    while s.admit > 0.0 && converged && run.solves < s.max_rounds {
        let mut candidates = widened(g, &best.keep, &best.chi2, s.admit * s.threshold);
        if candidates != best.keep && s.admit_bound.is_finite() {
            bar_unlikely(g, &best, &mut candidates, s.admit_bound)?;
        }
        if candidates == best.keep {
            break;
        }
        // the admission would solve a fixed point's set found before: it ends there
        if let Some(k) = known.filter(|k| k.accepted == candidates && k.cost < best.cost) {
            return Ok(known_after(k, run.solves));
        }
        let (next, c, e) = run.fixed_point(best.poses.clone(), candidates, false, true)?;
        if next.cost < best.cost && next.keep != best.keep {
            best = next;
            converged = c;
            exact = e;
        } else {
            break;
        }
    }
    Ok(run.verified(best, accepted, converged, exact, 0))
}

/// A verified answer made exact: when its last solve stopped at
/// [`VerifySettings::inner_iterations`], the alternation goes on from it with solves to the
/// solver's tolerance (at most `max_rounds` more) to a fixed point whose poses are its set's
/// optimum; its truncated cost only drops. `accepted`: the answer given to [`verify`] (for the
/// admitted / demoted counts).
pub fn polish<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    v: Verified<P>,
    accepted: &[bool],
    s: &VerifySettings,
    opts: &Options,
) -> Result<Verified<P>> {
    if v.exact {
        return Ok(v);
    }
    let mut run = Run::new(g, s, opts);
    run.hold(widened(g, &v.accepted, &chi2_at(g, &v.poses), s.threshold));
    let (st, converged, _) = run.fixed_point(v.poses, v.accepted, false, false)?;
    Ok(run.verified(st, accepted, converged, true, v.solves))
}

/// Loop closures accepted in `now` and not in `before`, and the reverse.
fn changes<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, now: &[bool], before: &[bool]) -> (usize, usize) {
    let lcs = g.edges.iter().map(|e| e.is_loop_closure());
    let (mut admitted, mut demoted) = (0, 0);
    for ((lc, &now), &before) in lcs.zip(now).zip(before) {
        admitted += usize::from(lc && now && !before);
        demoted += usize::from(lc && !now && before);
    }
    (admitted, demoted)
}

/// What the descent ([`descend`]) did to an answer.
#[derive(Clone, Debug, PartialEq)]
pub struct Descent {
    /// The truncated cost `F` before it.
    pub cost_before: f64,
    /// Loop closures left out, in the order taken (edge indices).
    pub removed: Vec<usize>,
    /// Loop closures tried (each one least-squares solve and its fixed point).
    pub tried: usize,
    /// Least-squares solves run.
    pub solves: usize,
}

/// Which loop closures [`descend`] tries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DescentSettings {
    /// Most loop closures tried per round.
    pub tries: usize,
    /// How much lower `F` must be for a step (and the removal gain above the gate).
    pub margin: f64,
    /// Least removal gain of a loop closure tried.
    pub least_gain: f64,
}

/// Per accepted loop closure of `keep` (edge index), its *removal gain* at `poses`, the
/// least-squares optimum of `keep`: `δ_k = e_kᵀ (Ω_k⁻¹ − J_k H⁻¹ J_kᵀ)⁻¹ e_k`, with `H = JᵀΩJ` of
/// `keep` at `poses`, `e_k` its error and `J_k` its Jacobian there — what the least-squares cost
/// drops by when `k` is left out (exactly for linear edges, to first order here). `δ_k ≥ e_kᵀΩ_ke_k`:
/// a loop closure the map has bent to fit has a small χ² and a large `δ`. Leaving `k` out changes
/// `F` by about `c − δ_k` (it then costs the gate `c`). One factorisation, and per loop closure one
/// sparse solve along the elimination-tree paths from its two poses. A loop closure without which
/// the rest is not determined (`Ω_k⁻¹ − J_k H⁻¹ J_kᵀ` not positive definite) gets none.
pub(crate) fn removal_gains<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    poses: &[P],
    keep: &[bool],
) -> Result<Vec<(usize, f64)>> {
    let lcs: Vec<bool> = (g.edges.iter().zip(keep))
        .map(|(e, &k)| k && e.is_loop_closure())
        .collect();
    marginal_chi2(g, poses, keep, &lcs, -1.0)
}

/// Per loop closure `k` not in `keep` with `which[k]`, its *predicted χ²* at `poses`, the
/// least-squares optimum of `keep`: `e_kᵀ (Ω_k⁻¹ + J_k H⁻¹ J_kᵀ)⁻¹ e_k` (`H` of `keep`) — its χ²
/// against the map's prediction of its relative pose with that prediction's marginal covariance,
/// and what the least-squares cost rises by when `k` is added (exactly for linear edges): the
/// removal gain ([`removal_gains`]) it would have in `keep` with it. `F` drops by about
/// `c − predicted` when `k` is admitted. One factorisation, one sparse solve per loop closure.
pub(crate) fn predicted_chi2<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    poses: &[P],
    keep: &[bool],
    which: &[bool],
) -> Result<Vec<(usize, f64)>> {
    let outside: Vec<bool> = (which.iter().zip(keep)).map(|(&w, &k)| w && !k).collect();
    marginal_chi2(g, poses, keep, &outside, 1.0)
}

/// `e_kᵀ (Ω_k⁻¹ + sign · J_k H⁻¹ J_kᵀ)⁻¹ e_k` for the edges `k` with `which[k]`, `H = JᵀΩJ` of `keep`
/// at `poses` (one factorisation; per edge one sparse solve along the elimination-tree paths from
/// its two poses); none for an edge whose matrix is not positive definite.
fn marginal_chi2<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    poses: &[P],
    keep: &[bool],
    which: &[bool],
    sign: f64,
) -> Result<Vec<(usize, f64)>> {
    let edges = g.edges_where(keep);
    let p = Problem::new(&g.ids, poses.to_vec(), &edges, &g.fixed);
    let mut lin = Linearization::new(&p)?;
    lin.factorize(&p)?;
    let mut out = Vec::new();
    let mut buf = vec![0.0; D * D];
    for (k, e) in g.edges.iter().enumerate().filter(|&(k, _)| which[k]) {
        let l = P::linearize_edge(&poses[e.from], &poses[e.to], &e.measurement);
        let y = lin.forward_edge((e.from, &l.j_from), (e.to, &l.j_to))?;
        y.cross(&y, &mut buf);
        let jhj = Matrix::<D>::from_row_slice(&buf);
        let Some(cov) = Cholesky::new(e.information).map(|c| c.inverse()) else {
            continue;
        };
        let s = cov + sign * jhj;
        let x = Cholesky::new(0.5 * (s + s.transpose())).map(|c| l.error.dot(&c.solve(&l.error)));
        if let Some(x) = x.filter(|x| x.is_finite()) {
            out.push((k, x));
        }
    }
    Ok(out)
}

/// Descent on `F` from a verified answer `v` that is exact (its poses its set's optimum): the
/// accepted loop closures whose removal gain (`removal_gains`) exceeds the gate by `t.margin`
/// — leaving them out is predicted to lower `F` by more than that — and is at least
/// `t.least_gain` are tried, at most `t.tries`, largest gain first: each left out, least squares from `v`'s poses, then the
/// alternation to its fixed point ([`verify`] and [`polish`]). The lowest `F` among them is taken
/// when it is below `v`'s by more than `t.margin`, and the descent goes on from there (at most
/// [`VerifySettings::max_rounds`] rounds). This finds what a fixed point of the alternation cannot
/// see: a false loop closure the map has bent to fit passes the gate at its own solution. `given`:
/// the method's answer before verification (for the admitted / demoted counts).
pub fn descend<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    v: &Verified<P>,
    given: &[bool],
    s: &VerifySettings,
    opts: &Options,
    t: &DescentSettings,
) -> Result<(Verified<P>, Descent)> {
    let mut cur = v.clone();
    let mut d = Descent {
        cost_before: v.cost,
        removed: Vec::new(),
        tried: 0,
        solves: 0,
    };
    for _ in 0..s.max_rounds {
        let mut gains = removal_gains(g, &cur.poses, &cur.accepted)?;
        gains.retain(|&(_, gain)| gain > s.threshold + t.margin && gain >= t.least_gain);
        gains.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        gains.truncate(t.tries);
        let mut best: Option<(Verified<P>, usize)> = None;
        for &(k, _) in &gains {
            let mut keep = cur.accepted.clone();
            keep[k] = false;
            let mut run = Run::new(g, s, opts);
            let (poses, _) = run.solve(cur.poses.clone(), &keep, false)?;
            let next = verify(g, poses, &keep, s, opts, true, None)?;
            let next = polish(g, next, &keep, s, opts)?;
            d.tried += 1;
            d.solves += run.solves + next.solves;
            let bar = best.as_ref().map_or(cur.cost - t.margin, |(b, _)| b.cost);
            if next.cost < bar {
                best = Some((next, k));
            }
        }
        let Some((next, k)) = best else { break };
        d.removed.push(k);
        cur = next;
    }
    let (admitted, demoted) = changes(g, &cur.accepted, given);
    cur.admitted = admitted;
    cur.demoted = demoted;
    cur.solves = v.solves + d.solves;
    Ok((cur, d))
}

/// Relative difference of truncated costs below which two answers tie (the solver's tolerance: the
/// same accepted set solved from two starts ends this close).
pub const TIE: f64 = 1e-9;

/// The index of the answer with the lowest truncated cost (the first on a tie, within [`TIE`]).
pub fn pick<P>(answers: &[Verified<P>]) -> usize {
    let mut best = 0;
    for (k, a) in answers.iter().enumerate() {
        if a.cost < answers[best].cost * (1.0 - TIE) {
            best = k;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::testutil::square;
    use crate::geometry::{Vector, SE2, SE3};
    use crate::params::SolverParams;
    use crate::solve::optimize;

    fn settings<const D: usize>(admit: f64) -> VerifySettings {
        VerifySettings {
            threshold: crate::stats::chi2_quantile(0.99, D as f64).unwrap(),
            admit,
            admit_bound: f64::INFINITY,
            max_rounds: 20,
            inner_iterations: 0,
        }
    }

    /// The square with a false loop closure (its edge index), the solver's default options, every
    /// edge accepted, and the least-squares poses of all of them (bent by the false one).
    fn bent_square<P: Pose<D>, const D: usize>() -> (PoseGraph<P, D>, usize, Options, Vec<bool>, Vec<P>) {
        let (g, bad) = square::<P, D>(20.0, 7);
        let opts = SolverParams::default().options();
        let all = vec![true; g.edges.len()];
        let poses = {
            let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
            optimize(&mut p, &opts, &mut Silent).unwrap();
            p.poses
        };
        (g, bad.unwrap(), opts, all, poses)
    }

    /// From "everything accepted" (the least-squares solution bent by a false loop closure), the
    /// fixed point rejects the false one and keeps every true one, at the clean optimum.
    fn demotes_the_false_one<P: Pose<D>, const D: usize>() {
        let (g, bad, opts, all, poses) = bent_square::<P, D>();
        let v = verify(&g, poses, &all, &settings::<D>(10.0), &opts, false, None).unwrap();
        assert!(v.converged);
        assert!(!v.accepted[bad], "{}", P::NAME);
        assert_eq!(v.accepted.iter().filter(|a| !**a).count(), 1, "{}", P::NAME);
        assert_eq!((v.admitted, v.demoted), (0, 1));
        let mut clean = g.clone();
        clean.edges.remove(bad);
        let mut q = Problem::new(&clean.ids, g.poses.clone(), &clean.edges, &clean.fixed);
        optimize(&mut q, &opts, &mut Silent).unwrap();
        let d = v
            .poses
            .iter()
            .zip(&q.poses)
            .map(|(a, b)| a.between(b).log().norm());
        assert!(d.fold(0.0, f64::max) < 1e-6, "{}", P::NAME);
        // the cost is F at the returned poses
        let f = truncated_cost(&g, &v.poses, settings::<D>(0.0).threshold);
        assert!((f - v.cost).abs() <= 1e-9 * f.max(1.0));
    }

    #[test]
    fn the_fixed_point_demotes_a_false_loop_closure() {
        demotes_the_false_one::<SE2, 3>();
        demotes_the_false_one::<SE3, 6>();
    }

    /// The clean square with a true loop closure `k` stiffened and rejected: the graph, `k`, the
    /// answer's verdicts (all but `k`), its poses (the least-squares optimum without `k`, which
    /// violates `k` by more than the gate and less than 10 times it) and the solver's options.
    fn rejected_true_one() -> (PoseGraph<SE2, 3>, usize, Vec<bool>, Vec<SE2>, Options) {
        let (mut g, bad) = square::<SE2, 3>(20.0, 11);
        g.edges.remove(bad.unwrap());
        let opts = SolverParams::default().options();
        let lcs = g.loop_closures();
        let k = lcs[lcs.len() / 2];
        // stiffen it so that the map without it violates it beyond the gate
        g.edges[k].information *= 600.0;
        let mut keep = vec![true; g.edges.len()];
        keep[k] = false;
        let poses = {
            let edges = g.edges_where(&keep);
            let mut p = Problem::new(&g.ids, g.poses.clone(), &edges, &g.fixed);
            optimize(&mut p, &opts, &mut Silent).unwrap();
            p.poses
        };
        (g, k, keep, poses, opts)
    }

    /// A true loop closure rejected by the answer and violated at its poses by more than the gate
    /// (the map was solved without it) but less than `admit` times the gate is admitted; with
    /// admission off it stays out.
    #[test]
    fn admission_rescues_a_true_loop_closure_violated_at_the_answer() {
        let (g, k, keep, poses, opts) = rejected_true_one();
        let s = settings::<3>(10.0);
        let x = chi2_at(&g, &poses)[k];
        assert!(x > s.threshold && x < s.admit * s.threshold, "χ² {x}");
        let off = verify(&g, poses.clone(), &keep, &settings::<3>(0.0), &opts, false, None).unwrap();
        assert!(!off.accepted[k]);
        let on = verify(&g, poses.clone(), &keep, &s, &opts, false, None).unwrap();
        assert!(on.accepted[k] && on.admitted == 1 && on.cost < off.cost);
        assert_eq!(pick(&[off, on]), 1);
    }

    /// An admission whose candidates are the set of a fixed point found before (`known`, another
    /// answer's) ends there without solving it again: the known answer bit for bit, its counts
    /// against this answer, one solve fewer.
    #[test]
    fn an_admission_into_a_known_fixed_point_ends_there() {
        let (g, k, keep, poses, opts) = rejected_true_one();
        let s = settings::<3>(10.0);
        let on = verify(&g, poses.clone(), &keep, &s, &opts, false, None).unwrap();
        assert!(on.accepted[k] && on.solves == 2);
        let again = verify(&g, poses, &keep, &s, &opts, false, Some(&on)).unwrap();
        assert_eq!(
            (&again.accepted, again.cost.to_bits()),
            (&on.accepted, on.cost.to_bits())
        );
        assert_eq!(again.poses, on.poses);
        assert_eq!((again.admitted, again.demoted, again.solves), (1, 0, 1));
    }

    /// The structure held for a verification ([`Run::hold`]: the answer's set and the loop
    /// closures within the admission's reach, analysed at the first solve) serves the solves of
    /// the set and of the set with its admission: no analysis of their own, the same optima
    /// (within rounding) as solves on their own structures. A loop closure beyond the reach is
    /// not held: its set analyses anew.
    #[test]
    fn the_held_structure_serves_the_set_and_its_admission() {
        let (g, k, keep, poses, opts) = rejected_true_one();
        let s = settings::<3>(10.0);
        let chi2 = chi2_at(&g, &poses);
        assert!(chi2[k] < s.admit * s.threshold);
        let taken = || crate::solve::KEPT_TAKEN.with(|c| c.get());
        let own = |set: &[bool]| super::super::least_squares_on(&g, set, poses.clone(), &opts, &mut Silent);
        let mut with_k = keep.clone();
        with_k[k] = true;
        let mut run = Run::new(&g, &s, &opts);
        run.hold(widened(&g, &keep, &chi2, s.admit * s.threshold));
        for set in [&keep, &with_k] {
            let before = taken();
            let (held, _) = run.solve(poses.clone(), set, false).unwrap();
            assert_eq!(taken(), before + 1, "the held structure serves");
            let (alone, _) = own(set).unwrap();
            let gap = (held.iter().zip(&alone))
                .map(|(a, b)| a.between(b).log().norm())
                .fold(0.0, f64::max);
            assert!(gap < 1e-9, "{gap}");
        }
        // within the gate's reach alone the held structure is the set's own: k's set is not held
        let mut narrow = Run::new(&g, &s, &opts);
        narrow.hold(widened(&g, &keep, &chi2, s.threshold));
        narrow.solve(poses.clone(), &keep, false).unwrap();
        let before = taken();
        narrow.solve(poses.clone(), &with_k, false).unwrap();
        assert_eq!(
            taken(),
            before,
            "a set the structure does not hold analyses its own"
        );
    }

    /// Solves capped at one iteration reach a fixed point that is not exact (the poses short of
    /// the set's optimum, the cost above it); polished, it is the uncapped verification's answer:
    /// the same set, the same poses within 1e-9, the cost no higher than before polishing.
    fn capped_then_polished<P: Pose<D>, const D: usize>() {
        let (g, bad, opts, all, poses) = bent_square::<P, D>();
        let exact = verify(&g, poses.clone(), &all, &settings::<D>(10.0), &opts, false, None).unwrap();
        assert!(exact.exact);
        let capped_settings = VerifySettings {
            inner_iterations: 1,
            ..settings::<D>(10.0)
        };
        let capped = verify(&g, poses.clone(), &all, &capped_settings, &opts, false, None).unwrap();
        assert!(!capped.exact && !capped.accepted[bad], "{}", P::NAME);
        let before = capped.cost;
        let done = polish(&g, capped, &all, &capped_settings, &opts).unwrap();
        assert!(done.exact && done.converged);
        assert_eq!(done.accepted, exact.accepted, "{}", P::NAME);
        assert_eq!((done.admitted, done.demoted), (exact.admitted, exact.demoted));
        assert!(done.cost <= before && (done.cost - exact.cost).abs() <= 1e-9 * exact.cost);
        let gap = (done.poses.iter().zip(&exact.poses))
            .map(|(a, b)| a.between(b).log().norm())
            .fold(0.0, f64::max);
        assert!(gap < 1e-9, "{}: {gap}", P::NAME);
        // an exact answer is returned as it is
        let again = polish(&g, done.clone(), &all, &capped_settings, &opts).unwrap();
        assert_eq!((again.poses, again.solves), (done.poses, done.solves));
    }

    #[test]
    fn a_capped_fixed_point_polished_is_the_exact_one() {
        capped_then_polished::<SE2, 3>();
        capped_then_polished::<SE3, 6>();
    }

    /// The removal gain of every loop closure of the square at its least-squares optimum is the
    /// drop of the least-squares cost when it is left out and the rest solved again (to first
    /// order: within 1 % on these nearly linear edges), and at least its own χ².
    fn gains_are_the_cost_drop<P: Pose<D>, const D: usize>() {
        let (mut g, bad) = square::<P, D>(0.0, 5);
        assert!(bad.is_none());
        let opts = SolverParams::default().options();
        let all = vec![true; g.edges.len()];
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        optimize(&mut p, &opts, &mut Silent).unwrap();
        g.poses = p.poses.clone();
        let full = p.cost();
        let chi2 = chi2_at(&g, &g.poses);
        let gains = removal_gains(&g, &g.poses, &all).unwrap();
        assert_eq!(gains.len(), g.loop_closures().len(), "{}", P::NAME);
        for &(k, gain) in &gains {
            let mut keep = all.clone();
            keep[k] = false;
            let edges = g.edges_where(&keep);
            let mut q = Problem::new(&g.ids, g.poses.clone(), &edges, &g.fixed);
            optimize(&mut q, &opts, &mut Silent).unwrap();
            let drop = full - q.cost();
            assert!(
                (gain - drop).abs() <= 0.01 * drop,
                "{} edge {k}: δ {gain} drop {drop}",
                P::NAME
            );
            assert!(
                gain >= chi2[k] * (1.0 - 1e-9),
                "{} edge {k}: δ {gain} χ² {}",
                P::NAME,
                chi2[k]
            );
            // the other way round: k's predicted χ² at the optimum without it is the rise of
            // the cost when it is added (to first order: 2 % on SE(3)'s smallest, 0.004), and at
            // most its χ² there
            let mut which = vec![false; g.edges.len()];
            which[k] = true;
            let pred = predicted_chi2(&g, &q.poses, &keep, &which).unwrap();
            let without = chi2_at(&g, &q.poses)[k];
            assert!(pred.len() == 1 && pred[0].0 == k, "{}", P::NAME);
            assert!(
                (pred[0].1 - drop).abs() <= 0.01 * drop + 1e-4 && pred[0].1 <= without * (1.0 + 1e-9),
                "{} edge {k}: predicted {} rise {drop} χ² {without}",
                P::NAME,
                pred[0].1
            );
        }
    }

    /// Also: the predicted χ² of a loop closure left out is the cost's rise when it comes back.
    #[test]
    fn removal_gains_are_the_cost_drop_of_leaving_each_out() {
        gains_are_the_cost_drop::<SE2, 3>();
        gains_are_the_cost_drop::<SE3, 6>();
    }

    fn tries() -> DescentSettings {
        DescentSettings {
            tries: 4,
            margin: 2.0,
            least_gain: 0.0,
        }
    }

    /// A false loop closure stiff enough for the map to bend to it passes the gate at its own
    /// solution (χ² < 0.1), and the alternation's fixed point keeps it (in 2D it rejects 7 true
    /// loop closures the bend violates: the m3500 case of issue 12). Its removal gain is the
    /// largest; the descent leaves it out and ends at the clean optimum, every true loop closure
    /// accepted, `F` 371 → 11 (2D), 1111 → 17 (3D).
    fn descent_undoes_a_bend<P: Pose<D>, const D: usize>() {
        let (mut g, bad) = square::<P, D>(20.0, 7);
        let bad = bad.unwrap();
        g.edges[bad].information *= 1e4;
        let s = settings::<D>(10.0);
        let opts = SolverParams::default().options();
        let all = vec![true; g.edges.len()];
        let mut p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        optimize(&mut p, &opts, &mut Silent).unwrap();
        let v = verify(&g, p.poses.clone(), &all, &s, &opts, true, None).unwrap();
        assert!(v.accepted[bad] && chi2_at(&g, &v.poses)[bad] < 0.1, "{}", P::NAME);
        let gains = removal_gains(&g, &v.poses, &v.accepted).unwrap();
        let top = gains.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        assert_eq!(top.0, bad, "{}", P::NAME);
        let (d, report) = descend(&g, &v, &all, &s, &opts, &tries()).unwrap();
        assert_eq!(report.removed, vec![bad], "{}", P::NAME);
        assert!(d.cost < v.cost - 2.0 && d.exact && d.converged);
        for k in g.loop_closures() {
            assert_eq!(d.accepted[k], k != bad, "{} edge {k}", P::NAME);
        }
        assert_eq!((d.admitted, d.demoted), (0, 1));
        let mut clean = g.clone();
        clean.edges.remove(bad);
        let mut q = Problem::new(&clean.ids, g.poses.clone(), &clean.edges, &clean.fixed);
        optimize(&mut q, &opts, &mut Silent).unwrap();
        let gap = (d.poses.iter().zip(&q.poses))
            .map(|(a, b)| a.between(b).log().norm())
            .fold(0.0, f64::max);
        assert!(gap < 1e-6, "{}: {gap}", P::NAME);
        // from the clean answer there is nothing to descend
        let (again, none) = descend(&g, &d, &d.accepted, &s, &opts, &tries()).unwrap();
        assert!(none.removed.is_empty() && again.accepted == d.accepted);
    }

    #[test]
    fn descent_leaves_out_a_false_loop_closure_the_map_bent_to_fit() {
        descent_undoes_a_bend::<SE2, 3>();
        descent_undoes_a_bend::<SE3, 6>();
    }

    /// A graph with no loop closure is its own least-squares optimum, every edge accepted.
    #[test]
    fn no_loop_closures() {
        let (mut g, _) = square::<SE2, 3>(20.0, 3);
        g.edges.retain(|e| !e.is_loop_closure());
        let mut poses = g.poses.clone();
        poses[5] = poses[5].compose(&SE2::exp(&Vector::<3>::new(0.1, 0.0, 0.0)));
        let opts = SolverParams::default().options();
        let v = verify(
            &g,
            poses,
            &vec![true; g.edges.len()],
            &settings::<3>(10.0),
            &opts,
            false,
            None,
        )
        .unwrap();
        assert!(v.accepted.iter().all(|a| *a) && v.converged && v.solves == 1);
        assert!(v.cost < 1e-12);
    }
}
