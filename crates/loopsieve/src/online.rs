//! Online sessions: a pose graph that grows while the robot drives, judged as it grows.
//!
//! An [`Online`] session holds the graph so far, the current estimate and the last verdicts.
//! Poses arrive with their odometry ([`Online::add_odometry`] dead-reckons the new pose from the
//! current estimate of the previous one), loop closures and priors whenever they are found, and
//! [`Online::update`] brings the estimate and the verdicts up to date:
//!
//! - **Odometry only since the last solve** (which converged): nothing to solve. A pose that
//!   hangs off the graph by one odometry edge sits at the optimum when dead-reckoned (its edge's
//!   error is zero and it changes nothing else), so the estimate is already the method's answer.
//!   Cost O(new poses).
//! - **Loop closures (or priors, known inliers) since the last solve**: the method runs on the
//!   whole graph **from the current estimate** (a warm start: a few iterations where a batch run
//!   from dead reckoning takes tens), with what it kept from the previous runs ([`Memo`]): CPS
//!   re-tests only the clusters whose members changed (a cluster's tests see only its own loop
//!   closures and the odometry between them, so the others' verdicts stand bit for bit), and
//!   tests a cluster once it has closed (no loop closure at a newer pose can join it: the robot
//!   is `window` poses past it); until then its loop closures enter stage B as untested
//!   singletons do, so a growing cluster is tested once instead of at every loop closure.
//!   Cost: the changed clusters' tests plus the warm solve — one linearisation, factorisation
//!   and solve of the graph per iteration, and by default one iteration per update, as ISAM2
//!   takes one Gauss–Newton step per update ([`Online::set_update_iterations`]): an update that
//!   stops short of convergence leaves the rest to the next one.
//! - **Odometry only since a solve that stopped at its budget**: the next step of that solve, on
//!   the graph it saw and the structure it ended on (no analysis); the poses added since hang
//!   off that graph and are placed by their odometry from the new estimate.
//!
//! Each update reports the loop closures judged for the first time and those whose verdict
//! flipped. [`Online::result`] is the method's outcome on everything added so far (solving first
//! when anything arrived since the last solve; run again from dead reckoning's least-squares
//! optimum when that is a better basin than the stream's estimate), with the same parameters and
//! fields as a batch run; [`replay`] feeds a whole graph in the order a robot would and times
//! every update.
//!
//! ```
//! use loopsieve::online::Online;
//! // a 2D square driven twice: odometry x y θ with information 100·I, one loop closure
//! let info = [100.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 100.0];
//! let step = [1.0, 0.0, std::f64::consts::FRAC_PI_2];
//! let mut s = Online::new(2, "dcs", &[]).unwrap();
//! s.add_pose(0, &[0.0, 0.0, 0.0]).unwrap();
//! for k in 0..8 {
//!     s.add_odometry(k, k + 1, &step, &info).unwrap();
//! }
//! assert!(!s.update().unwrap().solved); // odometry only: dead reckoning is the optimum
//! s.add_loop_closure(0, 8, &[0.0, 0.0, 0.0], &info, false).unwrap();
//! let u = s.update().unwrap();
//! assert!(u.solved && u.judged == vec![8] && u.flipped.is_empty());
//! assert!(s.result().unwrap().accepted[8]);
//! ```

use crate::geometry::{Matrix, Pose};
use crate::graph::{AnyGraph, Edge, Origin, PoseGraph, Role};
use crate::io::is_spd;
use crate::pipeline::{self, Memo, Outcome, Value};
use crate::solve::IterationInfo;
use crate::{map_graph, on_graph, Error, Result};
use std::collections::HashMap;
use std::time::Instant;

/// What one [`Online::update`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Update {
    /// The method ran (loop closures, priors or known inliers had arrived); false: dead
    /// reckoning only.
    pub solved: bool,
    /// Wall time of the update (seconds).
    pub seconds: f64,
    /// Solver iterations of the run (0 when not solved).
    pub iterations: usize,
    /// Loop closures (edge indices) judged for the first time.
    pub judged: Vec<usize>,
    /// Loop closures judged before whose verdict changed.
    pub flipped: Vec<usize>,
    /// The estimate is the method's fixed point (to an update's tolerance); false: the solve
    /// stopped at [`Online::set_update_iterations`] and the next update goes on from it.
    pub converged: bool,
}

/// An online session of one method (see the module documentation).
#[derive(Clone, Debug)]
pub struct Online {
    method: String,
    given: Vec<(String, Value)>,
    graph: AnyGraph,
    index: HashMap<i64, usize>,
    memo: Memo,
    /// Per edge, the verdict of the last solve (`None`: not judged yet, or not judged at all).
    verdict: Vec<Option<bool>>,
    /// Edges added since the last solve that need one (anything but the odometry edge that
    /// created its pose).
    unsolved: usize,
    /// The last update's solve stopped at the iteration budget: the next update goes on.
    pending: bool,
    /// Anything added since the last solve.
    stale: bool,
    /// The last solve was a result's (with pruning's final check), not an update's.
    checked: bool,
    /// The poses and edges of the graph the last solve saw (the first of the session's).
    solved_at: (usize, usize),
    last: Option<Outcome>,
    /// Updates and solves so far.
    pub updates: usize,
    pub solves: usize,
    /// Results whose method ran again from a fresh least-squares start
    /// ([`Online::result`]: the stream's estimate was in a worse basin).
    pub basin_restarts: usize,
    /// Results where the method run from dead reckoning (a batch run's start) ended with a lower
    /// truncated cost than the stream's answer, and replaced it ([`Online::result`]).
    pub fresh_wins: usize,
}

fn bad(msg: String) -> Error {
    Error::Parameter(msg)
}

fn pose_of<P: Pose<D>, const D: usize>(row: &[f64], what: &str) -> Result<P> {
    if row.len() != P::ROW {
        return Err(bad(format!(
            "{what}: a {}D pose has {} numbers ({}), got {}",
            P::SPACE_DIM,
            P::ROW,
            if P::ROW == 3 {
                "x y θ"
            } else {
                "x y z qx qy qz qw"
            },
            row.len()
        )));
    }
    P::from_row(row).ok_or_else(|| {
        bad(format!(
            "{what}: the pose has a non-finite number or a zero-norm quaternion"
        ))
    })
}

fn information_of<const D: usize>(flat: &[f64], what: &str) -> Result<Matrix<D>> {
    if flat.len() != D * D {
        return Err(bad(format!(
            "{what}: the information matrix has {} entries ({D}×{D}, row by row), got {}",
            D * D,
            flat.len()
        )));
    }
    let m = Matrix::<D>::from_row_slice(flat);
    if !is_spd(&m) {
        return Err(bad(format!(
            "{what}: the information matrix is not symmetric positive definite"
        )));
    }
    Ok(m)
}

impl Online {
    /// A session of `method` (any registered method) with `params` (checked now; documented
    /// defaults for the rest) on a `dim`-dimensional graph (2 or 3).
    pub fn new(dim: usize, method: &str, params: &[(String, Value)]) -> Result<Online> {
        pipeline::params(method, params)?;
        let graph = match dim {
            2 => AnyGraph::Planar(PoseGraph::new()),
            3 => AnyGraph::Spatial(PoseGraph::new()),
            _ => return Err(bad(format!("dimension must be 2 or 3, got {dim}"))),
        };
        Ok(Online {
            method: method.to_string(),
            given: params.to_vec(),
            graph,
            index: HashMap::new(),
            memo: Memo {
                update_iterations: Self::UPDATE_ITERATIONS,
                ..Memo::default()
            },
            verdict: Vec::new(),
            unsolved: 0,
            pending: false,
            stale: false,
            checked: false,
            solved_at: (0, 0),
            last: None,
            updates: 0,
            solves: 0,
            basin_restarts: 0,
            fresh_wins: 0,
        })
    }

    /// The default of [`Online::set_update_iterations`]: one Gauss–Newton step per update, as
    /// ISAM2 takes.
    pub const UPDATE_ITERATIONS: usize = 1;

    /// The iteration budget of an update (0: to convergence; default
    /// [`Online::UPDATE_ITERATIONS`]) for the methods whose solve is one loop of iterations: the
    /// back-ends but `gnc` (whose iterations are solves), and CPS's stage B and final least
    /// squares. The solve stops on the first step after this many that leaves the cost below
    /// where the update started (a Gauss–Newton step that overshoots is followed by one more); an
    /// update that stops short of convergence says so ([`Update::converged`]) and the next update
    /// goes on from it, whether or not anything arrived; [`Online::result`] always converges. The
    /// other methods (`gnc`, `pcm`, `cps+`, `ofcc`) solve to convergence at every update.
    pub fn set_update_iterations(&mut self, iterations: usize) {
        self.memo.update_iterations = iterations;
    }

    /// The method's name.
    pub fn method(&self) -> &str {
        &self.method
    }

    /// The graph so far at the current estimate.
    pub fn graph(&self) -> &AnyGraph {
        &self.graph
    }

    fn index(&self, id: i64, what: &str) -> Result<usize> {
        self.index.get(&id).copied().ok_or_else(|| {
            bad(format!(
                "{what}: no pose {id} yet; add it (add_pose or add_odometry) first"
            ))
        })
    }

    fn check_new_id(&self, id: i64, what: &str) -> Result<()> {
        if id.unsigned_abs() > crate::io::MAX_ID as u64 {
            return Err(bad(format!("{what}: id {id} is beyond ±2^53")));
        }
        match self.graph.ids().last() {
            Some(&last) if id <= last => Err(bad(format!(
                "{what}: pose {id} arrives after pose {last}; poses arrive in increasing id order"
            ))),
            _ => Ok(()),
        }
    }

    /// Adds pose `id` (greater than every id so far) at `row` (`x y θ` or `x y z qx qy qz qw`).
    /// Returns its index. Poses joined by odometry are better added by [`Online::add_odometry`],
    /// which dead-reckons them.
    pub fn add_pose(&mut self, id: i64, row: &[f64]) -> Result<usize> {
        let what = format!("pose {id}");
        self.check_new_id(id, &what)?;
        let k = self.graph.num_poses();
        on_graph!(&mut self.graph, g => {
            let p = pose_of(row, &what)?;
            g.ids.push(id);
            g.poses.push(p);
        });
        self.index.insert(id, k);
        self.stale = true;
        // a pose with a guess of its own is not at the optimum once something joins it
        if k > 0 {
            self.unsolved += 1;
        }
        Ok(k)
    }

    /// Holds pose `id` fixed (a `FIX` vertex): the gauge, instead of the first pose.
    pub fn fix(&mut self, id: i64) -> Result<()> {
        let k = self.index(id, &format!("fix {id}"))?;
        on_graph!(&mut self.graph, g => {
            if !g.fixed.contains(&k) {
                g.fixed.push(k);
                g.fixed.sort_unstable();
            }
        });
        self.stale = true;
        self.unsolved += 1;
        Ok(())
    }

    /// Adds the odometry `from → to` (measurement `z`: the pose of `to` in the frame of `from`;
    /// `information` D×D row by row). `to` must be the pose right after `from`; when it does not
    /// exist yet it is added, at the current estimate of `from` composed with `z`.
    pub fn add_odometry(&mut self, from: i64, to: i64, z: &[f64], information: &[f64]) -> Result<usize> {
        let what = format!("odometry {from} → {to}");
        let f = self.index(from, &what)?;
        let created = !self.index.contains_key(&to);
        if created {
            if f + 1 != self.graph.num_poses() {
                return Err(bad(format!(
                    "{what}: new pose {to} must follow the newest pose, which is {}, not {from}",
                    self.graph.ids().last().copied().unwrap_or_default()
                )));
            }
            self.check_new_id(to, &what)?;
        } else if self.index[&to] != f + 1 {
            return Err(bad(format!(
                "{what}: odometry joins consecutive poses; add it as a loop closure (or a known inlier)"
            )));
        }
        let k = self.graph.num_edges();
        on_graph!(&mut self.graph, g => {
            let z = pose_of(z, &what)?;
            let info = information_of(information, &what)?;
            if created {
                let x = g.poses[f].compose(&z);
                g.ids.push(to);
                g.poses.push(x);
            }
            g.edges.push(Edge { role: Role::Odometry, ..Edge::new(f, f + 1, z, info) });
        });
        if created {
            self.index.insert(to, f + 1);
        } else {
            self.unsolved += 1;
        }
        self.verdict.push(None);
        self.stale = true;
        Ok(k)
    }

    /// Adds a loop closure `from → to` between poses that exist (`known_inlier`: never judged,
    /// Gaussian like odometry). Returns its edge index.
    pub fn add_loop_closure(
        &mut self,
        from: i64,
        to: i64,
        z: &[f64],
        information: &[f64],
        known_inlier: bool,
    ) -> Result<usize> {
        let what = format!("loop closure {from} → {to}");
        let (f, t) = (self.index(from, &what)?, self.index(to, &what)?);
        if f == t {
            return Err(bad(format!(
                "{what}: joins a pose to itself; a prior is add_prior"
            )));
        }
        let role = if known_inlier {
            Role::KnownInlier
        } else {
            Role::LoopClosure
        };
        self.push_edge(&what, f, t, z, information, role, true)
    }

    /// Adds loop closures in one call: `from[i] → to[i]`, measurement rows `z` (m × row width,
    /// row by row) and informations (m × D × D, row by row). All are checked before any is
    /// added. Returns the edge index of the first.
    pub fn add_loop_closures(
        &mut self,
        from: &[i64],
        to: &[i64],
        z: &[f64],
        information: &[f64],
    ) -> Result<usize> {
        let (w, d) = on_graph!(&self.graph, g => shape(g));
        let m = from.len();
        if to.len() != m || z.len() != m * w || information.len() != m * d * d {
            return Err(bad(format!(
                "add_loop_closures: {m} loop closures need {m} `to` ids, {m}×{w} measurement numbers and {m}×{d}×{d} \
                 information numbers; got {}, {} and {}",
                to.len(),
                z.len(),
                information.len()
            )));
        }
        let row = |i: usize| (&z[i * w..(i + 1) * w], &information[i * d * d..(i + 1) * d * d]);
        for i in 0..m {
            let what = format!("loop closure {} → {}", from[i], to[i]);
            let (f, t) = (self.index(from[i], &what)?, self.index(to[i], &what)?);
            if f == t {
                return Err(bad(format!(
                    "{what}: joins a pose to itself; a prior is add_prior"
                )));
            }
            let (zi, ii) = row(i);
            on_graph!(&self.graph, g => check_edge(g, zi, ii, &what))?;
        }
        let first = self.graph.num_edges();
        for i in 0..m {
            let (zi, ii) = row(i);
            self.add_loop_closure(from[i], to[i], zi, ii, false)?;
        }
        Ok(first)
    }

    /// Adds a prior on pose `id`: its absolute pose `z` with `information`.
    pub fn add_prior(&mut self, id: i64, z: &[f64], information: &[f64]) -> Result<usize> {
        let what = format!("prior on {id}");
        let k = self.index(id, &what)?;
        let e = self.push_edge(&what, k, k, z, information, Role::Prior, true)?;
        on_graph!(&mut self.graph, g => g.edges[e].origin = Origin::PosePrior { parameter: 0 });
        Ok(e)
    }

    #[allow(clippy::too_many_arguments)]
    fn push_edge(
        &mut self,
        what: &str,
        f: usize,
        t: usize,
        z: &[f64],
        information: &[f64],
        role: Role,
        check_information: bool,
    ) -> Result<usize> {
        let k = self.graph.num_edges();
        on_graph!(&mut self.graph, g => {
            let z = pose_of(z, what)?;
            let info = if check_information {
                information_of(information, what)?
            } else {
                Matrix::from_row_slice(information)
            };
            g.edges.push(Edge { role, ..Edge::new(f, t, z, info) });
        });
        self.verdict.push(None);
        self.unsolved += 1;
        self.stale = true;
        Ok(k)
    }

    /// Brings the estimate and the verdicts up to date (see the module documentation).
    pub fn update(&mut self) -> Result<Update> {
        self.update_with(&mut |_| true)
    }

    /// [`Online::update`] with a per-iteration callback (false stops the solve).
    pub fn update_with(&mut self, progress: &mut dyn FnMut(&IterationInfo) -> bool) -> Result<Update> {
        let t0 = Instant::now();
        self.updates += 1;
        if self.unsolved == 0 && !self.pending {
            return Ok(Update {
                solved: false,
                seconds: t0.elapsed().as_secs_f64(),
                iterations: 0,
                judged: Vec::new(),
                flipped: Vec::new(),
                converged: true,
            });
        }
        let (iterations, judged, flipped) = self.solve(progress, true)?;
        Ok(Update {
            solved: true,
            seconds: t0.elapsed().as_secs_f64(),
            iterations,
            judged,
            flipped,
            converged: !self.pending,
        })
    }

    /// Runs the method from the current estimate; `update`: an update (pruning warm, without the
    /// final check), else the session's result (with it).
    fn solve(
        &mut self,
        progress: &mut dyn FnMut(&IterationInfo) -> bool,
        update: bool,
    ) -> Result<(usize, Vec<usize>, Vec<usize>)> {
        self.memo.online_update = update;
        self.memo.continuing = update && self.unsolved == 0;
        self.memo.capped = false;
        self.memo.cps_tests.open_after = update.then(|| self.graph.num_poses().saturating_sub(1));
        // an update that only continues the last solves the graph that one saw: the poses added
        // since hang off it by the odometry that created them (each at its optimum given the one
        // before it, pulling on nothing), and are placed from the new estimate afterwards — the
        // same answer, on the last update's structure (no new analysis)
        let (n, m) = self.solved_at;
        let prefix = (self.memo.continuing && n < self.graph.num_poses()).then(|| {
            map_graph!(&self.graph, g => PoseGraph {
                ids: g.ids[..n].to_vec(),
                poses: g.poses[..n].to_vec(),
                edges: g.edges[..m].to_vec(),
                fixed: g.fixed.clone(),
            })
        });
        let out = pipeline::run_memo(
            prefix.as_ref().unwrap_or(&self.graph),
            &self.method,
            &self.given,
            progress,
            &mut self.memo,
        );
        self.memo.online_update = false;
        self.memo.cps_tests.open_after = None;
        let mut out = out?;
        if prefix.is_some() {
            // (the next continuing update solves that graph again: the poses hung stay hung)
            self.hang_tail(&mut out, m);
        } else {
            self.solved_at = (self.graph.num_poses(), self.graph.num_edges());
        }
        let iterations = out.report.iterations;
        // stopped at the update's budget: the next update goes on
        self.pending = self.memo.capped && !out.report.converged;
        let (judged, flipped) = self.adopt(out);
        self.checked = !update;
        self.unsolved = 0;
        self.stale = false;
        self.solves += 1;
        Ok((iterations, judged, flipped))
    }

    /// The method's outcome on everything added so far (solving first when anything arrived
    /// since the last solve): the same fields and parameters as a batch run. When it solves, it
    /// also checks the estimate's basin (a least-squares restart of the accepted set) and, for the
    /// robust methods, runs the method from dead reckoning and keeps the answer with the lower
    /// truncated cost (one batch run more; docs/online.md).
    pub fn result(&mut self) -> Result<Outcome> {
        if self.stale || self.last.is_none() || !self.checked {
            self.solve(&mut |_| true, false)?;
            self.leave_a_worse_basin()?;
            self.compare_with_a_fresh_start()?;
        }
        Ok(self.last.clone().expect("solved above"))
    }

    /// The stream's estimate can lie in a worse basin than a batch run's: loop closures judged
    /// before the ones around them arrived bend the map, and the warm solves stay in that basin.
    /// (city10000 with 30 % mixed outliers, an update every 100 poses: the accepted graph's least
    /// squares from the estimate end at cost 4953 and ATE 0.17 m, from dead reckoning at 510 and
    /// 0.0017 m.) So the result's accepted graph is solved twice by least squares, from the result's
    /// poses and from the spanning-tree initialisation (dead reckoning); when the second ends lower,
    /// the method runs again from there, as a batch run from that guess (a fresh memo), and its
    /// outcome is the result.
    fn leave_a_worse_basin(&mut self) -> Result<()> {
        let Some(last) = &self.last else {
            return Ok(());
        };
        let (Some((warm, _)), Some((fresh, start))) = (
            accepted_least_squares(&last.graph, &last.accepted, false),
            accepted_least_squares(&last.graph, &last.accepted, true),
        ) else {
            return Ok(());
        };
        if warm - fresh <= BASIN_MARGIN * warm.max(1.0) {
            return Ok(());
        }
        let mut graph = self.graph.clone();
        match (&mut graph, &start) {
            (AnyGraph::Planar(g), AnyGraph::Planar(s)) => g.poses.clone_from(&s.poses),
            (AnyGraph::Spatial(g), AnyGraph::Spatial(s)) => g.poses.clone_from(&s.poses),
            _ => return Ok(()),
        }
        let mut memo = Memo::default();
        let out = pipeline::run_memo(&graph, &self.method, &self.given, &mut |_| true, &mut memo)?;
        self.adopt(out);
        self.memo = memo;
        self.basin_restarts += 1;
        Ok(())
    }

    /// The stream can also end with other verdicts than a batch run, in a worse state that no
    /// least-squares restart of its accepted set leaves: false loop closures accepted early bend
    /// the map, and the true ones that contradict them are then switched off (sphere2500 with 20 %
    /// aliasing outliers, CPS, an update every 50 poses: 81 % of the verdicts the batch run's, ATE
    /// 55 m against 0.42 m). So a robust method also runs from dead reckoning (the spanning-tree
    /// initialisation, a batch run's start when the file holds dead reckoning; skipped when poses
    /// are held), and the answer with the lower truncated cost
    /// `F = Σ_known χ² + Σ_loop closures min(χ², c)`, `c = χ²_d(0.95)` on every edge
    /// ([`pipeline::verify::truncated_cost`], the referee of `cps+`) is the result; the stream's
    /// unless the fresh one is lower by more than [`BASIN_MARGIN`] of it.
    fn compare_with_a_fresh_start(&mut self) -> Result<()> {
        if self.method == "l2" {
            // one objective, every edge accepted: the least-squares restart above is this
            return Ok(());
        }
        let Some(last) = &self.last else {
            return Ok(());
        };
        let mut graph = self.graph.clone();
        if !on_graph!(&mut graph, g => dead_reckoned(g)) {
            return Ok(());
        }
        let mut memo = Memo::default();
        // a check: when the fresh run fails (e.g. a singular system from dead reckoning), the
        // stream's answer stands
        let Ok(out) = pipeline::run_memo(&graph, &self.method, &self.given, &mut |_| true, &mut memo) else {
            return Ok(());
        };
        // the referee sees the information as the calibration found it (scaled up when it was
        // far looser than the residuals: there a bent answer with false loop closures has the
        // lower F at the file's information, the reason for the calibration)
        let scale = calibration_scale(&out).max(calibration_scale(last));
        let mut referee = self.graph.clone();
        if scale != 1.0 {
            referee.scale_information(scale);
        }
        let (Some(now), Some(fresh)) = (
            truncated_cost(&referee, &last.graph),
            truncated_cost(&referee, &out.graph),
        ) else {
            return Ok(());
        };
        if now - fresh <= BASIN_MARGIN * now.max(1.0) {
            return Ok(());
        }
        self.adopt(out);
        self.memo = memo;
        self.fresh_wins += 1;
        Ok(())
    }

    /// Extends `out`, an outcome on the session's graph up to its first `m` edges, to the whole
    /// graph: the edges after them are the odometry that created the poses after its own, each
    /// placed where its odometry puts it from the estimate of the pose before (weight 1,
    /// accepted).
    fn hang_tail(&self, out: &mut Outcome, m: usize) {
        match (&mut out.graph, &self.graph) {
            (AnyGraph::Planar(o), AnyGraph::Planar(g)) => hang(o, g, m),
            (AnyGraph::Spatial(o), AnyGraph::Spatial(g)) => hang(o, g, m),
            _ => unreachable!("an outcome has its graph's dimension"),
        }
        let edges = self.graph.num_edges();
        out.weights.resize(edges, 1.0);
        out.basis.resize(edges, 1.0);
        out.accepted.resize(edges, true);
    }

    /// Makes `out` the session's state (its poses the estimate, its verdicts the loop closures'),
    /// and returns the loop closures judged for the first time and those whose verdict flipped.
    fn adopt(&mut self, out: Outcome) -> (Vec<usize>, Vec<usize>) {
        let (mut judged, mut flipped) = (Vec::new(), Vec::new());
        for (k, role) in self.graph.roles().iter().enumerate() {
            if *role != Role::LoopClosure {
                continue;
            }
            let now = out.accepted[k];
            match self.verdict[k] {
                None => judged.push(k),
                Some(before) if before != now => flipped.push(k),
                Some(_) => {}
            }
            self.verdict[k] = Some(now);
        }
        self.graph = out.graph.clone();
        self.last = Some(out);
        (judged, flipped)
    }

    /// Per edge: the verdict of the last solve (`None`: not judged yet, or not a loop closure).
    pub fn verdicts(&self) -> &[Option<bool>] {
        &self.verdict
    }
}

/// A least-squares optimum from a fresh start counts as a better basin when its cost is lower by
/// more than this fraction of the other (well above the solver's tolerance), and by more than this
/// much in absolute terms (costs below 1, a χ² unit, are all the optimum's rounding).
const BASIN_MARGIN: f64 = 1e-4;

/// Extends `solved`, the first poses and `m` edges of `g`, by `g`'s other poses and edges, each
/// pose placed where the edge that created it (odometry from the pose before) puts it.
fn hang<P: Pose<D>, const D: usize>(solved: &mut PoseGraph<P, D>, g: &PoseGraph<P, D>, m: usize) {
    let n = solved.poses.len();
    solved.ids.extend_from_slice(&g.ids[n..]);
    solved.edges.extend_from_slice(&g.edges[m..]);
    for e in &g.edges[m..] {
        debug_assert!(e.to == e.from + 1 && e.to == solved.poses.len());
        let next = solved.poses[e.from].compose(&e.measurement);
        solved.poses.push(next);
    }
}

/// Sets `g`'s poses to the spanning-tree initialisation (dead reckoning); false (poses unchanged
/// or partly set) when poses other than the root are held — a fresh start would move them; the
/// root, vertex 0, keeps its pose — or the initialisation fails.
fn dead_reckoned<P: Pose<D>, const D: usize>(g: &mut PoseGraph<P, D>) -> bool {
    !g.fixed.iter().any(|&v| v != 0) && crate::init::spanning_tree(g).is_ok()
}

/// The scale the information calibration applied to an outcome's information (`cps+`'s in its
/// diagnostics, a back-end method's in the outcome; 1: none).
fn calibration_scale(out: &Outcome) -> f64 {
    let own = out.calibration.as_ref().map(|c| c.scale);
    match &out.diagnostics {
        Some(pipeline::Diagnostics::Cps(t)) => t.calibration.as_ref().map(|c| c.scale),
        _ => own,
    }
    .unwrap_or(1.0)
}

/// The truncated cost (gate `χ²_d(0.95)`) of `graph`'s edges at the poses of `at` (the same
/// graph's); `None` when the two do not match.
fn truncated_cost(graph: &AnyGraph, at: &AnyGraph) -> Option<f64> {
    fn gate(d: usize) -> f64 {
        crate::stats::chi2_quantile(0.95, d as f64).unwrap_or(f64::INFINITY)
    }
    match (graph, at) {
        (AnyGraph::Planar(g), AnyGraph::Planar(a)) if a.poses.len() == g.poses.len() => {
            Some(pipeline::verify::truncated_cost(g, &a.poses, gate(3)))
        }
        (AnyGraph::Spatial(g), AnyGraph::Spatial(a)) if a.poses.len() == g.poses.len() => {
            Some(pipeline::verify::truncated_cost(g, &a.poses, gate(6)))
        }
        _ => None,
    }
}

/// The least-squares optimum (cost, graph) of `graph`'s accepted edges (odometry, priors and the
/// accepted loop closures), from its poses or (`fresh`) from the spanning-tree initialisation;
/// `None` when the accepted edges leave a pose unconnected or the solve fails.
fn accepted_least_squares(graph: &AnyGraph, accepted: &[bool], fresh: bool) -> Option<(f64, AnyGraph)> {
    let mut sub = graph.clone();
    on_graph!(&mut sub, g => {
        let mut k = 0;
        g.edges.retain(|_| {
            k += 1;
            accepted[k - 1]
        });
        if fresh && !dead_reckoned(g) {
            return None;
        }
    });
    let out = pipeline::run(&sub, "l2", &[], &mut |_| true).ok()?;
    Some((out.report.final_cost, out.graph))
}

/// (row width, tangent dimension) of the graph's poses.
fn shape<P: Pose<D>, const D: usize>(_: &PoseGraph<P, D>) -> (usize, usize) {
    (P::ROW, D)
}

/// Checks a measurement row and an information for the graph's pose type.
fn check_edge<P: Pose<D>, const D: usize>(
    _: &PoseGraph<P, D>,
    z: &[f64],
    information: &[f64],
    what: &str,
) -> Result<()> {
    pose_of::<P, D>(z, what)?;
    information_of::<D>(information, what)?;
    Ok(())
}

/// One update of a [`replay`].
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayStep {
    /// Id of the newest pose.
    pub pose: i64,
    /// Poses and edges so far.
    pub poses: usize,
    pub edges: usize,
    /// Loop closures (judged ones) that arrived with this update.
    pub loop_closures: usize,
    pub solved: bool,
    /// Wall time of adding this update's poses and edges and of the update (seconds).
    pub seconds: f64,
    pub iterations: usize,
    /// [`Update::converged`].
    pub converged: bool,
    pub judged: usize,
    /// Loop closures (the file's edge indices) whose verdict flipped in this update.
    pub flipped: Vec<usize>,
}

/// What a [`replay`] measured and gave.
#[derive(Clone, Debug)]
pub struct Replay {
    pub steps: Vec<ReplayStep>,
    /// The final outcome on the whole graph, edges in the file's order.
    pub outcome: Outcome,
    /// Wall time of the final [`Online::result`] (the check on the full structure after the
    /// updates).
    pub final_seconds: f64,
    /// The session's solves.
    pub solves: usize,
    /// The session's [`Online::basin_restarts`] and [`Online::fresh_wins`].
    pub basin_restarts: usize,
    pub fresh_wins: usize,
}

/// Edge `k` of `g` is the odometry step into pose `v` (from `v − 1`): the one that creates it.
fn creates<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, k: usize, v: usize) -> bool {
    let e = &g.edges[k];
    v > 0 && e.is_odometry() && e.to == v && e.from + 1 == v
}

/// The edges of `g` by the pose (index) they arrive with: an edge arrives with its newer
/// endpoint; at each pose the odometry edge that creates it comes first, then the rest in file
/// order.
fn arrivals<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>) -> Vec<Vec<usize>> {
    let mut at: Vec<Vec<usize>> = vec![Vec::new(); g.poses.len()];
    for (k, e) in g.edges.iter().enumerate() {
        at[e.from.max(e.to)].push(k);
    }
    for (v, list) in at.iter_mut().enumerate() {
        if let Some(i) = list.iter().position(|&k| creates(g, k, v)) {
            let k = list.remove(i);
            list.insert(0, k);
        }
    }
    at
}

/// Feeds `graph` to an online session of `method` in the order a robot would (poses in id order,
/// each edge when its newer pose arrives; the first pose at the file's pose, every other one
/// dead-reckoned from the estimate, or placed relative to the previous one as in the file when
/// no odometry joins them), with an update after every `every` poses (and after the last) on a
/// budget of `update_iterations` solver iterations ([`Online::set_update_iterations`]), then
/// takes the session's [`Online::result`]. `on_step` sees every update; false stops the replay
/// (an error).
pub fn replay(
    graph: &AnyGraph,
    method: &str,
    params: &[(String, Value)],
    every: usize,
    update_iterations: usize,
    on_step: &mut dyn FnMut(&ReplayStep) -> bool,
) -> Result<Replay> {
    if every == 0 {
        return Err(bad("replay: updates every 0 poses; give at least 1".into()));
    }
    let mut s = Online::new(graph.dimension(), method, params)?;
    s.set_update_iterations(update_iterations);
    let at = on_graph!(graph, g => arrivals(g));
    let n = graph.num_poses();
    let mut file_edge: Vec<usize> = Vec::with_capacity(graph.num_edges());
    let mut steps = Vec::new();
    let roles = graph.roles();
    let (mut t0, mut lcs) = (Instant::now(), 0usize);
    for (v, arriving) in at.iter().enumerate() {
        on_graph!(graph, g => feed_pose(&mut s, g, v, arriving, &mut file_edge))?;
        lcs += arriving
            .iter()
            .filter(|&&k| roles[k] == Role::LoopClosure)
            .count();
        if (v + 1) % every != 0 && v + 1 != n {
            continue;
        }
        let u = s.update()?;
        let step = ReplayStep {
            pose: graph.ids()[v],
            poses: v + 1,
            edges: s.graph.num_edges(),
            loop_closures: lcs,
            solved: u.solved,
            seconds: t0.elapsed().as_secs_f64(),
            iterations: u.iterations,
            converged: u.converged,
            judged: u.judged.len(),
            flipped: u.flipped.iter().map(|&k| file_edge[k]).collect(),
        };
        if !on_step(&step) {
            return Err(Error::Parameter("replay stopped by its callback".into()));
        }
        steps.push(step);
        t0 = Instant::now();
        lcs = 0;
    }
    let t1 = Instant::now();
    let outcome = s.result()?.reindexed(&file_edge);
    Ok(Replay {
        steps,
        outcome,
        final_seconds: t1.elapsed().as_secs_f64(),
        solves: s.solves,
        basin_restarts: s.basin_restarts,
        fresh_wins: s.fresh_wins,
    })
}

/// Adds pose `v` of `g` and the edges arriving with it (`edges`, [`arrivals`]) to `s`, recording
/// each edge's file index.
fn feed_pose<P: Pose<D>, const D: usize>(
    s: &mut Online,
    g: &PoseGraph<P, D>,
    v: usize,
    edges: &[usize],
    file_edge: &mut Vec<usize>,
) -> Result<()> {
    let flat = |m: &Matrix<D>| m.transpose().as_slice().to_vec(); // row by row
    let mut rest = edges;
    match edges.first() {
        Some(&k) if creates(g, k, v) => {
            let e = &g.edges[k];
            s.add_odometry(
                g.ids[v - 1],
                g.ids[v],
                &e.measurement.to_row(),
                &flat(&e.information),
            )?;
            file_edge.push(k);
            rest = &edges[1..];
        }
        _ if v == 0 => {
            s.add_pose(g.ids[0], &g.poses[0].to_row())?;
        }
        _ => {
            let prev = on_graph!(&s.graph, o => o.poses[v - 1].to_row());
            let prev = P::from_row(&prev).expect("an estimate of the same pose type");
            let x = prev.compose(&g.poses[v - 1].between(&g.poses[v]));
            s.add_pose(g.ids[v], &x.to_row())?;
        }
    }
    if g.fixed.contains(&v) {
        s.fix(g.ids[v])?;
    }
    for &k in rest {
        let e = &g.edges[k];
        let (f, t) = (e.from, e.to);
        let what = format!("edge {k} ({} → {})", g.ids[f], g.ids[t]);
        let z = e.measurement.to_row();
        let j = s.push_edge(&what, f, t, &z, &flat(&e.information), e.role, false)?;
        on_graph!(&mut s.graph, o => o.edges[j].origin = e.origin);
        file_edge.push(k);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::testutil::square;
    use crate::geometry::{SE2, SE3};

    fn max_position_gap(a: &AnyGraph, b: &AnyGraph) -> f64 {
        fn gap<P: Pose<D>, const D: usize>(a: &PoseGraph<P, D>, b: &AnyGraph) -> f64 {
            on_graph!(b, b => a
                .poses
                .iter()
                .zip(&b.poses)
                .map(|(x, y)| {
                    let (p, q) = (x.position(), y.position());
                    (0..3).map(|i| (p[i] - q[i]).abs()).fold(0.0, f64::max)
                })
                .fold(0.0, f64::max))
        }
        on_graph!(a, a => gap(a, b))
    }

    /// Replayed (every pose, and in batches of 7) and batch runs end at the same optimum with
    /// the same verdicts, 2D and 3D, for least squares, DCS and CPS.
    fn replay_matches_batch<P: Pose<D>, const D: usize>()
    where
        AnyGraph: From<PoseGraph<P, D>>,
    {
        let (g, false_lc) = square::<P, D>(3.0, 7);
        let g = AnyGraph::from(g);
        for method in ["l2", "dcs", "cps"] {
            let batch = pipeline::run(&g, method, &[], &mut |_| true).unwrap();
            for (every, iterations) in [(1, 1), (7, 1), (1, 0), (7, 0)] {
                let r = replay(&g, method, &[], every, iterations, &mut |_| true).unwrap();
                let what = format!("{method} every {every}, {iterations} iterations per update");
                assert_eq!(r.outcome.accepted, batch.accepted, "{what}");
                let gap = max_position_gap(&r.outcome.graph, &batch.graph);
                assert!(gap < 1e-6, "{what}: poses {gap} m from batch");
                if iterations > 0 && method != "cps" {
                    // (CPS counts stage B's and the final least squares' iterations)
                    assert!(r.steps.iter().all(|s| s.iterations <= iterations), "{what}");
                }
                assert_eq!(r.steps.len(), g.num_poses().div_ceil(every));
                assert_eq!(r.outcome.graph.num_edges(), g.num_edges());
            }
            if method != "l2" {
                assert!(
                    !batch.accepted[false_lc.unwrap()],
                    "{method} rejects the false loop closure"
                );
            }
        }
    }

    #[test]
    fn replay_matches_batch_2d() {
        replay_matches_batch::<SE2, 3>();
    }

    #[test]
    fn replay_matches_batch_3d() {
        replay_matches_batch::<SE3, 6>();
    }

    /// A ring whose poses arrive wound twice around (each guess turns twice the odometry's turn),
    /// closed by one loop closure: least squares from the guesses stops in a local minimum, so the
    /// update's estimate is there; the result leaves it for dead reckoning's basin (the optimum,
    /// cost 0), once, and the session stays there.
    #[test]
    fn the_result_leaves_a_worse_basin_than_dead_reckoning() {
        let n = 40;
        let step = std::f64::consts::TAU / n as f64;
        let info = [100.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1000.0];
        let mut s = Online::new(2, "l2", &[]).unwrap();
        s.set_update_iterations(0);
        let mut x = [0.0f64; 3];
        for i in 0..n {
            s.add_pose(i as i64, &x).unwrap();
            x = [x[0] + x[2].cos(), x[1] + x[2].sin(), x[2] + 2.0 * step];
        }
        for i in 0..n - 1 {
            s.add_odometry(i as i64, i as i64 + 1, &[1.0, 0.0, step], &info)
                .unwrap();
        }
        s.add_loop_closure(n as i64 - 1, 0, &[1.0, 0.0, step], &info, false)
            .unwrap();
        assert!(s.update().unwrap().solved);
        let stuck = s.last.as_ref().unwrap().report.final_cost;
        assert!(stuck > 900.0, "the update's least squares: cost {stuck}");
        let out = s.result().unwrap();
        assert_eq!(s.basin_restarts, 1);
        assert!(out.report.final_cost < 1e-12, "{}", out.report.final_cost);
        let solves = s.solves;
        assert_eq!(s.result().unwrap().report.final_cost, out.report.final_cost);
        assert_eq!((s.solves, s.basin_restarts), (solves, 1));
    }

    /// One Gauss–Newton step per update (the default): a loop closure that bends a dead-reckoned
    /// ring takes several steps; each update takes one, says it has not converged, and the next
    /// update goes on without anything new until it has — at the estimate of a session that
    /// solves to convergence at once, for least squares and DCS (Φ large enough to keep the loop
    /// closure's pull: a reweighting solve).
    #[test]
    fn an_update_takes_one_step_and_the_next_goes_on() {
        let n = 30;
        let turn = std::f64::consts::TAU / n as f64;
        let info = [100.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1000.0];
        for (method, params) in [
            ("l2", vec![]),
            ("dcs", vec![("phi".to_string(), Value::Float(1e5))]),
        ] {
            let session = |iterations: usize| {
                let mut s = Online::new(2, method, &params).unwrap();
                s.set_update_iterations(iterations);
                s.add_pose(0, &[0.0, 0.0, 0.0]).unwrap();
                // odometry that turns 10 % too little: the loop closure closes a 36° gap
                for i in 0..n - 1 {
                    s.add_odometry(i as i64, i as i64 + 1, &[1.0, 0.0, 0.9 * turn], &info)
                        .unwrap();
                }
                s.add_loop_closure(n as i64 - 1, 0, &[1.0, 0.0, turn], &info, false)
                    .unwrap();
                s
            };
            let mut full = session(0);
            let u = full.update().unwrap();
            assert!(
                u.converged && u.iterations > 2,
                "{method}: {} iterations",
                u.iterations
            );
            let mut s = session(1);
            let mut steps = 0;
            loop {
                let u = s.update().unwrap();
                assert!(u.solved && u.iterations == 1, "{method}: update {steps}");
                steps += 1;
                if u.converged {
                    break;
                }
                assert!(steps < 20, "{method}: no convergence in {steps} updates");
            }
            assert!(steps > 2, "{method}: converged after {steps} updates");
            assert!(!s.update().unwrap().solved, "{method}: nothing left to solve");
            let gap = max_position_gap(s.graph(), full.graph());
            assert!(gap < 1e-4, "{method}: {gap} m from the converged session");
            let gap = max_position_gap(&s.result().unwrap().graph, &full.result().unwrap().graph);
            assert!(gap < 1e-9, "{method}: results {gap} m apart");
        }
    }

    /// An update that only continues the last (odometry arrived since, the last one stopped at
    /// its budget) solves the graph the last one saw, on the structure that solve ended on (CPS:
    /// stage B's) without an analysis, and places the new poses where their odometry puts them
    /// from the new estimate; the session converges to the batch answer.
    #[test]
    fn a_continuing_update_leaves_the_new_poses_out_of_its_solve() {
        // odometry that turns 10 % too little, a loop closure that closes the 36° gap: one step
        // per update does not converge at once
        let n = 30;
        let turn = std::f64::consts::TAU / n as f64;
        let info = [100.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 1000.0];
        for method in ["cps", "l2", "dcs"] {
            let mut s = Online::new(2, method, &[]).unwrap();
            s.set_update_iterations(1);
            s.add_pose(0, &[0.0, 0.0, 0.0]).unwrap();
            for i in 0..n - 1 {
                s.add_odometry(i, i + 1, &[1.0, 0.0, 0.9 * turn], &info).unwrap();
            }
            s.add_loop_closure(n - 1, 0, &[1.0, 0.0, turn], &info, false)
                .unwrap();
            assert!(!s.update().unwrap().converged, "{method}: converged at once");
            let mut poses = n;
            let mut continued = 0;
            loop {
                // two poses more by odometry, then an update that only continues the last
                for _ in 0..2 {
                    s.add_odometry(poses - 1, poses, &[1.0, 0.0, 0.9 * turn], &info)
                        .unwrap();
                    poses += 1;
                }
                let taken = crate::solve::KEPT_TAKEN.with(|c| c.get());
                let u = s.update().unwrap();
                assert!(u.solved, "{method}: a continuing update did not solve");
                continued += 1;
                let now = crate::solve::KEPT_TAKEN.with(|c| c.get());
                assert!(now > taken, "{method}: the solve analysed its structure again");
                // the new poses sit where their odometry puts them from the new estimate
                let AnyGraph::Planar(g) = s.graph() else {
                    unreachable!()
                };
                for e in &g.edges[g.edges.len() - 2..] {
                    assert_eq!(g.poses[e.to], g.poses[e.from].compose(&e.measurement), "{method}");
                }
                if u.converged {
                    break;
                }
                assert!(continued < 30, "{method}: no convergence in {continued} updates");
            }
            let batch = pipeline::run(s.graph(), method, &[], &mut |_| true).unwrap();
            let ours = s.result().unwrap();
            assert_eq!(ours.accepted, batch.accepted, "{method}");
            let gap = max_position_gap(&ours.graph, &batch.graph);
            assert!(gap < 1e-6, "{method}: {gap} m from batch");
        }
    }

    /// An update that only continues the last (nothing judged arrived) continues CPS's stage B
    /// and its final least squares each from its own last solution: with nothing new the
    /// session converges within a few updates, after which odometry-only updates do not solve.
    /// (Each started from the other's optimum — stage B's is not least squares' — they never
    /// did: on manhattan with 30 % mixed outliers 3450 of 3456 solving updates stopped
    /// unconverged, and every update solved.) 2D and 3D.
    #[test]
    fn cps_updates_converge_when_nothing_arrives() {
        fn check<P: Pose<D>, const D: usize>()
        where
            AnyGraph: From<PoseGraph<P, D>>,
        {
            let (g, _) = square::<P, D>(3.0, 5);
            let mut s = Online::new(P::SPACE_DIM, "cps", &[]).unwrap();
            let mut file_edge = Vec::new();
            for (v, arriving) in arrivals(&g).iter().enumerate() {
                feed_pose(&mut s, &g, v, arriving, &mut file_edge).unwrap();
                s.update().unwrap();
            }
            let mut updates = 1;
            while !s.update().unwrap().converged {
                updates += 1;
                assert!(updates <= 5, "{D}: not converged after {updates} updates");
            }
            let n = g.poses.len() as i64;
            let step = P::exp(&crate::geometry::Vector::<D>::from_fn(|r, _| {
                if r == 0 {
                    1.0
                } else {
                    0.0
                }
            }));
            let info: Vec<f64> = Matrix::<D>::identity().scale(100.0).as_slice().to_vec();
            s.add_odometry(n - 1, n, &step.to_row(), &info).unwrap();
            assert!(!s.update().unwrap().solved, "{D}: an odometry-only update solved");
            let batch = pipeline::run(&AnyGraph::from(g.clone()), "cps", &[], &mut |_| true).unwrap();
            let ours = s.result().unwrap();
            // the session's edges in arrival order, file_edge: their indices in the file
            for (i, &k) in file_edge.iter().enumerate() {
                assert_eq!(ours.accepted[i], batch.accepted[k], "{D}: edge {k}");
            }
        }
        check::<SE2, 3>();
        check::<SE3, 6>();
    }

    #[test]
    fn odometry_only_updates_do_not_solve_and_sit_at_the_optimum() {
        let (g, _) = square::<SE2, 3>(0.0, 3);
        let mut s = Online::new(2, "l2", &[]).unwrap();
        s.add_pose(0, &g.poses[0].to_row()).unwrap();
        for e in g.edges.iter().filter(|e| e.is_odometry()) {
            let info: Vec<f64> = e.information.transpose().as_slice().to_vec();
            s.add_odometry(e.from as i64, e.to as i64, &e.measurement.to_row(), &info)
                .unwrap();
            assert!(!s.update().unwrap().solved);
        }
        let dead_reckoned = s.graph().clone();
        let out = s.result().unwrap();
        assert!(
            out.report.final_cost < 1e-20,
            "dead reckoning is the chain's optimum"
        );
        assert!(max_position_gap(&dead_reckoned, &out.graph) < 1e-12);
    }

    #[test]
    fn cps_re_tests_only_clusters_that_changed() {
        let (g, _) = square::<SE2, 3>(3.0, 5);
        let g = AnyGraph::from(g);
        let mut memo = Memo::default();
        let a = pipeline::run_memo(&g, "cps", &[], &mut |_| true, &mut memo).unwrap();
        let tested = memo.cps_tests.misses;
        assert!(tested > 0 && memo.cps_tests.hits == 0);
        let b = pipeline::run_memo(&g, "cps", &[], &mut |_| true, &mut memo).unwrap();
        assert_eq!(memo.cps_tests.misses, tested, "nothing re-tested");
        assert_eq!(memo.cps_tests.hits, tested);
        assert_eq!(a.accepted, b.accepted);
        // stage A's verdicts (not the switches: the second run starts warm from the first's)
        let tests = |o: &Outcome| {
            let t = o.diagnostics.as_ref().and_then(|d| d.tests()).unwrap();
            let lcs: Vec<_> = t
                .lcs
                .iter()
                .map(|l| (l.edge, l.cluster, l.class, l.test, l.ofc.to_bits(), l.passed))
                .collect();
            format!("{lcs:?} {:?}", t.clusters)
        };
        assert_eq!(tests(&a), tests(&b));
    }

    #[test]
    fn reindexed_by_a_permutation_and_back_is_the_same() {
        let (g, _) = square::<SE2, 3>(3.0, 5);
        let g = AnyGraph::from(g);
        for method in ["cps", "pcm", "ofcc"] {
            let out = pipeline::run(&g, method, &[], &mut |_| true).unwrap();
            let n = out.accepted.len();
            let perm: Vec<usize> = (0..n).map(|k| (k * 7 + 3) % n).collect();
            let mut inverse = vec![0; n];
            for (k, &p) in perm.iter().enumerate() {
                inverse[p] = k;
            }
            assert_ne!(perm, (0..n).collect::<Vec<_>>());
            let back = out.reindexed(&perm).reindexed(&inverse);
            assert_eq!(back.graph, out.graph, "{method}");
            assert_eq!(back.accepted, out.accepted);
            assert_eq!(back.weights, out.weights);
            // Debug: NaN Δf of untested singletons compare equal
            assert_eq!(
                format!("{:?}", back.diagnostics),
                format!("{:?}", out.diagnostics),
                "{method}"
            );
        }
    }

    #[test]
    fn bad_input_is_refused_and_changes_nothing() {
        let info = [100.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 100.0];
        let mut s = Online::new(2, "dcs", &[]).unwrap();
        s.add_pose(10, &[0.0, 0.0, 0.0]).unwrap();
        s.add_odometry(10, 11, &[1.0, 0.0, 0.0], &info).unwrap();
        s.add_odometry(11, 12, &[1.0, 0.0, 0.0], &info).unwrap();
        let err = |r: Result<usize>| r.unwrap_err().to_string();
        assert!(err(s.add_pose(5, &[0.0; 3])).contains("increasing id order"));
        assert!(err(s.add_odometry(10, 13, &[1.0, 0.0, 0.0], &info)).contains("must follow the newest pose"));
        assert!(err(s.add_odometry(10, 12, &[1.0, 0.0, 0.0], &info)).contains("consecutive"));
        assert!(err(s.add_loop_closure(10, 99, &[0.0; 3], &info, false)).contains("no pose 99"));
        assert!(err(s.add_loop_closure(10, 12, &[0.0; 2], &info, false)).contains("3 numbers"));
        let not_spd = [1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert!(err(s.add_loop_closure(10, 12, &[0.0; 3], &not_spd, false)).contains("positive definite"));
        assert!(err(s.add_loop_closure(10, 12, &[f64::NAN, 0.0, 0.0], &info, false)).contains("non-finite"));
        // a batch with one bad loop closure adds none
        let mut z = vec![2.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let infos: Vec<f64> = info.iter().chain(info.iter()).copied().collect();
        assert!(err(s.add_loop_closures(&[10, 11], &[12, 77], &z, &infos)).contains("no pose 77"));
        assert_eq!(s.graph().num_edges(), 2);
        z.truncate(5);
        assert!(err(s.add_loop_closures(&[10, 11], &[12, 12], &z, &infos)).contains("measurement numbers"));
        assert_eq!(
            s.add_loop_closures(&[10], &[12], &[2.0, 0.0, 0.0], &info)
                .unwrap(),
            2
        );
        assert!(Online::new(4, "l2", &[]).is_err());
        assert!(Online::new(2, "nope", &[]).is_err());
        assert!(Online::new(2, "dcs", &[("phi".into(), Value::Float(-1.0))]).is_err());
    }

    #[test]
    fn replays_are_deterministic() {
        let (g, _) = square::<SE3, 6>(3.0, 11);
        let g = AnyGraph::from(g);
        let a = replay(&g, "cps", &[], 3, Online::UPDATE_ITERATIONS, &mut |_| true).unwrap();
        let b = replay(&g, "cps", &[], 3, Online::UPDATE_ITERATIONS, &mut |_| true).unwrap();
        assert_eq!(a.outcome.graph, b.outcome.graph);
        assert_eq!(a.outcome.accepted, b.outcome.accepted);
        let strip = |r: &Replay| {
            r.steps
                .iter()
                .map(|s| (s.poses, s.solved, s.iterations, s.flipped.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(&a), strip(&b));
    }
}
