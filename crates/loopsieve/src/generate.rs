//! Synthetic pose graphs of any size, with their ground truth: a robot driving a Manhattan world
//! (the world of the M3500 / city10000 benchmarks, made at 10k, 30k or 100k poses).
//!
//! The robot moves one `step` (m) per pose along a lattice of streets `block` steps apart; at
//! every intersection it goes straight, turns left or right (in 3D also up or down a level), and
//! it stays inside a square world sized so that it keeps coming back. A loop closure joins a pose
//! to an earlier one at the same lattice point (at least `min_separation` poses earlier) with
//! probability `loop_probability`. `grid` is a dense lattice (`block` 1: a turn is possible at
//! every pose, like M3500); `city` has blocks of 8 steps and a larger world (like city10000).
//!
//! Every measurement is the true relative pose perturbed by Gaussian noise in the tangent space
//! (σ per translation component in m, per rotation component in rad), with information
//! diag(1/σ²); the vertices are the composed noisy odometry (the usual initial guess). Given the
//! parameters and the seed the graph is the same, bit for bit, on every platform (the random
//! numbers are SplitMix64 with the Box–Muller transform, no platform-dependent library calls
//! besides `ln`, `sqrt`, `sin`, `cos`).

use crate::geometry::{Matrix, Pose, Vector, SE2, SE3};
use crate::graph::{AnyGraph, Edge, PoseGraph, Role};
use crate::{Error, Result};
use std::collections::HashMap;

/// The world a graph is made in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum World {
    /// Intersections at every lattice point (`block` 1), a compact world: many short loops.
    Grid,
    /// Blocks of 8 steps, a world 4× larger: long streets, fewer and longer loops.
    City,
}

impl World {
    /// `grid` or `city`.
    pub fn parse(name: &str) -> Result<World> {
        match name.trim().to_ascii_lowercase().as_str() {
            "grid" => Ok(World::Grid),
            "city" => Ok(World::City),
            _ => Err(Error::Parameter(format!(
                "unknown world `{name}`; expected `grid` or `city`"
            ))),
        }
    }

    /// Steps between intersections.
    fn block(self) -> i64 {
        match self {
            World::Grid => 1,
            World::City => 8,
        }
    }
}

/// What to generate; every field in its unit.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerateParams {
    pub world: World,
    /// Number of poses (≥ 2).
    pub poses: usize,
    /// 2 (SE(2)) or 3 (SE(3); levels stacked `step` apart).
    pub dim: usize,
    pub seed: u64,
    /// Length of one step between consecutive poses, m.
    pub step: f64,
    /// σ of each translation component of every measurement, m.
    pub sigma_xy: f64,
    /// σ of each rotation component of every measurement, degrees.
    pub sigma_theta_deg: f64,
    /// Probability that a pose back at a visited lattice point closes a loop to it.
    pub loop_probability: f64,
    /// A loop closure joins poses at least this many poses apart.
    pub min_separation: usize,
}

impl Default for GenerateParams {
    fn default() -> Self {
        GenerateParams {
            world: World::Grid,
            poses: 10_000,
            dim: 2,
            seed: 0,
            step: 1.0,
            sigma_xy: 0.02,
            sigma_theta_deg: 0.1,
            loop_probability: 0.5,
            min_separation: 20,
        }
    }
}

/// A generated graph and the true poses of its vertices (same order).
#[derive(Clone, Debug)]
pub struct Generated {
    pub graph: AnyGraph,
    /// `x y θ` (2D) or `x y z qx qy qz qw` (3D) per vertex.
    pub truth: Vec<Vec<f64>>,
}

/// Makes the graph described by `params` (see the module docs).
pub fn generate(params: &GenerateParams) -> Result<Generated> {
    check(params)?;
    let walk = walk(params);
    let mut rng = SplitMix(params.seed ^ 0x6c6f_6f70_7369_6576); // the noise's own stream
    let sigma_r = params.sigma_theta_deg.to_radians();
    Ok(if params.dim == 2 {
        let truth: Vec<SE2> = walk
            .points
            .iter()
            .zip(&walk.headings)
            .map(|(p, &h)| SE2::new(p[0] as f64 * params.step, p[1] as f64 * params.step, heading(h)))
            .collect();
        let s = [params.sigma_xy, params.sigma_xy, sigma_r];
        let g = build::<SE2, 3>(&truth, &walk.loops, s, [1.0; 3], &mut rng);
        let rows = truth.iter().map(|p| vec![p.x, p.y, p.theta]).collect();
        Generated {
            graph: AnyGraph::Planar(g),
            truth: rows,
        }
    } else {
        let truth: Vec<SE3> = walk
            .points
            .iter()
            .zip(&walk.headings)
            .map(|(p, &h)| {
                SE3::from_xyz_quat(planar_quat(
                    p[0] as f64 * params.step,
                    p[1] as f64 * params.step,
                    p[2] as f64 * params.step,
                    heading(h),
                ))
            })
            .collect();
        let s = [
            params.sigma_xy,
            params.sigma_xy,
            params.sigma_xy,
            sigma_r,
            sigma_r,
            sigma_r,
        ];
        // the 3D error's rotation part is the quaternion's vector, ≈ half the rotation vector
        // (docs/conventions.md): noise of σ rad per axis is information 4/σ² there
        let g = build::<SE3, 6>(&truth, &walk.loops, s, [1.0, 1.0, 1.0, 0.5, 0.5, 0.5], &mut rng);
        let rows = truth.iter().map(|p| p.to_xyz_quat().to_vec()).collect();
        Generated {
            graph: AnyGraph::Spatial(g),
            truth: rows,
        }
    })
}

fn check(p: &GenerateParams) -> Result<()> {
    let bad = |what: String| Err(Error::Parameter(what));
    if p.poses < 2 || p.poses > 10_000_000 {
        return bad(format!("poses must be in [2, 10000000], got {}", p.poses));
    }
    if p.dim != 2 && p.dim != 3 {
        return bad(format!("dim must be 2 or 3, got {}", p.dim));
    }
    for (name, v) in [
        ("step", p.step),
        ("sigma_xy", p.sigma_xy),
        ("sigma_theta_deg", p.sigma_theta_deg),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return bad(format!("{name} must be a positive number, got {v}"));
        }
    }
    if !(0.0..=1.0).contains(&p.loop_probability) {
        return bad(format!(
            "loop_probability must be in [0, 1], got {}",
            p.loop_probability
        ));
    }
    if p.min_separation < 2 {
        return bad(format!(
            "min_separation must be ≥ 2 poses, got {}",
            p.min_separation
        ));
    }
    Ok(())
}

/// Heading index (0: +x, 1: +y, 2: −x, 3: −y) as an angle in (−π, π].
fn heading(h: u8) -> f64 {
    [
        0.0,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::PI,
        -std::f64::consts::FRAC_PI_2,
    ][h as usize]
}

/// `x y z qx qy qz qw` of a pose with yaw `theta` only.
fn planar_quat(x: f64, y: f64, z: f64, theta: f64) -> [f64; 7] {
    let (s, c) = (0.5 * theta).sin_cos();
    [x, y, z, 0.0, 0.0, s, c]
}

struct Walk {
    points: Vec<[i64; 3]>,
    headings: Vec<u8>,
    /// `(later, earlier)` pose indices of the loop closures.
    loops: Vec<(usize, usize)>,
}

/// The robot's path on the lattice and the loop closures it finds.
fn walk(p: &GenerateParams) -> Walk {
    let mut rng = SplitMix(p.seed);
    let block = p.world.block();
    // a world of side ~ √poses steps (grid) or 2·√poses (city): the robot covers it many times
    let scale = if p.world == World::Grid { 0.5 } else { 2.0 };
    let half = ((scale * (p.poses as f64).sqrt()).ceil() as i64 / block).max(2) * block;
    let levels = if p.dim == 3 { 3 } else { 1 };
    let dirs: [[i64; 2]; 4] = [[1, 0], [0, 1], [-1, 0], [0, -1]];
    let (mut at, mut h) = ([0i64, 0, 0], 0u8);
    let mut points = Vec::with_capacity(p.poses);
    let mut headings = Vec::with_capacity(p.poses);
    let mut loops = Vec::new();
    let mut visits: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for k in 0..p.poses {
        if k > 0 {
            let crossing = at[0] % block == 0 && at[1] % block == 0;
            let mut climbed = false;
            if crossing {
                let u = rng.uniform();
                if levels > 1 && u < 0.1 {
                    // a ramp: up or down a level (staying within the levels)
                    let up = at[2] == 0 || (at[2] < levels - 1 && rng.uniform() < 0.5);
                    at[2] += if up { 1 } else { -1 };
                    climbed = true;
                } else if u < 0.4 {
                    h = (h + if rng.uniform() < 0.5 { 1 } else { 3 }) % 4;
                }
            }
            if !climbed {
                // turn back into the world before leaving it
                for _ in 0..4 {
                    let d = dirs[h as usize];
                    let next = [at[0] + d[0], at[1] + d[1]];
                    if next[0].abs() <= half && next[1].abs() <= half {
                        break;
                    }
                    h = (h + 1) % 4;
                }
                let d = dirs[h as usize];
                at = [at[0] + d[0], at[1] + d[1], at[2]];
            }
        }
        if let Some(before) = visits.get(&at) {
            let eligible = before.partition_point(|&j| j + p.min_separation <= k);
            if eligible > 0 && rng.uniform() < p.loop_probability {
                let j = before[(rng.next() % eligible as u64) as usize];
                loops.push((k, j));
            }
        }
        visits.entry(at).or_default().push(k);
        points.push(at);
        headings.push(h);
    }
    Walk {
        points,
        headings,
        loops,
    }
}

/// Odometry and loop closures measured from `truth` with noise of σ per tangent component;
/// vertices = composed odometry. `error_scale[k]`: how the edge error's component k scales with
/// the tangent component (1, or ½ for the 3D quaternion-vector error), so that the information
/// is the inverse covariance of the error the solver sees.
fn build<P: Pose<D>, const D: usize>(
    truth: &[P],
    loops: &[(usize, usize)],
    sigma: [f64; D],
    error_scale: [f64; D],
    rng: &mut SplitMix,
) -> PoseGraph<P, D> {
    let mut info = Matrix::<D>::zeros();
    for k in 0..D {
        let s = sigma[k] * error_scale[k];
        info[(k, k)] = 1.0 / (s * s);
    }
    let mut noisy = |z: P| {
        let mut xi = Vector::<D>::zeros();
        for (k, s) in sigma.iter().enumerate() {
            xi[k] = s * rng.normal();
        }
        z.compose(&P::exp(&xi))
    };
    let n = truth.len();
    let mut g = PoseGraph::<P, D>::new();
    g.ids = (0..n as i64).collect();
    g.poses = Vec::with_capacity(n);
    g.poses.push(truth[0]);
    for k in 1..n {
        let z = noisy(truth[k - 1].between(&truth[k]));
        let next = g.poses[k - 1].compose(&z);
        g.poses.push(next);
        g.edges.push(Edge::new(k - 1, k, z, info));
    }
    for &(k, j) in loops {
        let z = noisy(truth[j].between(&truth[k]));
        let mut e = Edge::new(j, k, z, info);
        e.role = Role::LoopClosure;
        g.edges.push(e);
    }
    g
}

/// SplitMix64 (Steele, Lea & Flood 2014): a small, fast generator whose stream is fixed by the
/// seed on every platform.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 random bits.
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller, one of the pair).
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::{optimize, Options, Silent};

    fn params(world: World, poses: usize, dim: usize, seed: u64) -> GenerateParams {
        GenerateParams {
            world,
            poses,
            dim,
            seed,
            ..GenerateParams::default()
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_graph_and_another_seed_another() {
        let a = generate(&params(World::Grid, 2000, 2, 7)).unwrap();
        let b = generate(&params(World::Grid, 2000, 2, 7)).unwrap();
        let c = generate(&params(World::Grid, 2000, 2, 8)).unwrap();
        assert_eq!(a.graph, b.graph);
        assert_eq!(a.truth, b.truth);
        assert_ne!(a.graph, c.graph);
    }

    #[test]
    fn graphs_have_odometry_loops_and_stay_in_their_world() {
        for (world, dim) in [
            (World::Grid, 2),
            (World::City, 2),
            (World::Grid, 3),
            (World::City, 3),
        ] {
            let n = 5000;
            let g = generate(&params(world, n, dim, 1)).unwrap();
            assert_eq!(g.graph.num_poses(), n);
            assert_eq!(g.truth.len(), n);
            let roles = g.graph.roles();
            let odo = roles.iter().filter(|r| **r == Role::Odometry).count();
            let lc = roles.iter().filter(|r| **r == Role::LoopClosure).count();
            assert_eq!(odo, n - 1, "{world:?} {dim}D");
            // a world sized to be revisited: many loop closures, fewer than poses
            assert!(lc > n / 20 && lc < n, "{world:?} {dim}D: {lc} loop closures");
            let extent = g
                .truth
                .iter()
                .map(|t| t[0].abs().max(t[1].abs()))
                .fold(0.0, f64::max);
            assert!(
                extent < 2.5 * (n as f64).sqrt() + 10.0,
                "{world:?}: extent {extent}"
            );
            if dim == 3 {
                assert!(
                    g.truth.iter().any(|t| t[2] > 0.5),
                    "3D: the robot never changed level"
                );
            }
        }
    }

    #[test]
    fn least_squares_recovers_the_truth_to_the_noise_level() {
        for dim in [2, 3] {
            let gen = generate(&params(World::Grid, 3000, dim, 3)).unwrap();
            let (before, after, chi2, dof) = match gen.graph {
                AnyGraph::Planar(mut g) => {
                    let xy = |g: &PoseGraph<SE2, 3>| g.poses.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>();
                    let before = rms_xy(&xy(&g), &gen.truth);
                    let (chi2, dof) = solve(&mut g);
                    (before, rms_xy(&xy(&g), &gen.truth), chi2, dof)
                }
                AnyGraph::Spatial(mut g) => {
                    let xy = |g: &PoseGraph<SE3, 6>| {
                        g.poses
                            .iter()
                            .map(|p| [p.position()[0], p.position()[1]])
                            .collect::<Vec<_>>()
                    };
                    let before = rms_xy(&xy(&g), &gen.truth);
                    let (chi2, dof) = solve(&mut g);
                    (before, rms_xy(&xy(&g), &gen.truth), chi2, dof)
                }
            };
            // the noise is what the information says: χ² at the optimum ~ its degrees of freedom
            let z = (chi2 - dof) / (2.0 * dof).sqrt();
            assert!(
                z.abs() < 4.0,
                "{dim}D: χ² {chi2} for {dof} degrees of freedom (z = {z})"
            );
            // odometry drifts by metres; the optimum is close to the truth
            assert!(before > 1.0, "{dim}D: odometry already at the truth ({before} m)");
            assert!(
                after < 0.1 * before && after < 1.0,
                "{dim}D: optimum {after} m (odometry {before} m)"
            );
        }
    }

    /// Least squares in place; returns χ² at the optimum and its degrees of freedom.
    fn solve<P: Pose<D>, const D: usize>(g: &mut PoseGraph<P, D>) -> (f64, f64) {
        let mut p = crate::solve::Problem::new(&g.ids, g.poses.clone(), &g.edges, &[]);
        let r = optimize(&mut p, &Options::default(), &mut Silent).unwrap();
        assert!(r.converged, "{}", r.termination);
        g.poses = p.poses;
        (r.final_cost, ((g.edges.len() + 1 - g.poses.len()) * D) as f64)
    }

    fn rms_xy(est: &[[f64; 2]], truth: &[Vec<f64>]) -> f64 {
        let s: f64 = est
            .iter()
            .zip(truth)
            .map(|(e, t)| (e[0] - t[0]).powi(2) + (e[1] - t[1]).powi(2))
            .sum();
        (s / est.len() as f64).sqrt()
    }

    #[test]
    fn bad_parameters_are_named() {
        let e = generate(&GenerateParams {
            poses: 1,
            ..GenerateParams::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("poses"), "{e}");
        let e = generate(&GenerateParams {
            sigma_xy: 0.0,
            ..GenerateParams::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("sigma_xy"), "{e}");
        assert!(World::parse("forest").unwrap_err().to_string().contains("grid"));
    }
}
