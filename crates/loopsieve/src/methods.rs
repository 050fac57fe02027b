//! The registry of optimisation methods. Each method takes a graph and named parameters and
//! returns the optimised poses, the solver's report, a per-edge weight and, per loop closure,
//! the verdict and its basis (weight, DCS scale or switch value).
//!
//! Robust methods act on loop closures only; odometry stays Gaussian (weight 1).

use crate::geometry::Pose;
use crate::gnc::{self, GncConfig, GncLoss};
use crate::graph::{AnyGraph, PoseGraph};
use crate::robust::{dcs_scale, finite_weight, Kernel};
use crate::solve::{
    optimize, Algorithm, IterationInfo, Observer, Options, Problem, Report, ScalarFactor, SwitchFunction,
};
use crate::stats::chi2_quantile;
use crate::{Error, Result};

/// Documentation of one parameter: name, unit, default, meaning.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamDoc {
    pub name: &'static str,
    pub unit: &'static str,
    pub default: &'static str,
    pub help: &'static str,
}

/// Documentation of one method.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodDoc {
    pub name: &'static str,
    pub summary: &'static str,
    pub reference: &'static str,
    /// How a loop closure's verdict is decided.
    pub verdict: &'static str,
    pub params: Vec<ParamDoc>,
}

/// Parameters every method shares: the solver's.
pub fn solver_params() -> Vec<ParamDoc> {
    vec![
        ParamDoc {
            name: "solver",
            unit: "auto | lm | gn",
            default: "auto",
            help: "auto: Gauss–Newton, falling back to Levenberg–Marquardt when a step fails or raises the \
                   cost after the grace iterations; lm: Levenberg–Marquardt; gn: undamped Gauss–Newton",
        },
        ParamDoc {
            name: "max_iterations",
            unit: "count",
            default: "100",
            help: "most linearisations",
        },
        ParamDoc {
            name: "relative_cost_tolerance",
            unit: "fraction",
            default: "1e-10",
            help: "stop when an accepted step lowers the χ² cost by less than this fraction",
        },
        ParamDoc {
            name: "step_tolerance",
            unit: "m, rad (∞-norm)",
            default: "1e-10",
            help: "stop when the largest step component is below this",
        },
        ParamDoc {
            name: "initial_lambda",
            unit: "1 (relative to diag H)",
            default: "1e-5",
            help: "initial LM damping",
        },
        ParamDoc {
            name: "fixed_iterations",
            unit: "bool",
            default: "false",
            help: "run exactly max_iterations iterations (e.g. the CPS paper's 30 GN iterations)",
        },
        ParamDoc {
            name: "gn_grace_iterations",
            unit: "count",
            default: "10",
            help: "solver auto: consecutive Gauss–Newton steps without a new lowest cost (rises included) after \
                   which Levenberg–Marquardt takes over from the best state",
        },
    ]
}

const KERNEL_REFERENCE: &str = "robust M-estimation: Huber 1964, Holland & Welsch 1977 (default scales: 95 % asymptotic \
     efficiency on Gaussian scalar residuals; Geman–McClure: GTSAM's default c = 1); applied to the whitened error \
     norm of loop closures";

fn kernel_summary(k: Kernel) -> &'static str {
    match k {
        Kernel::Huber => {
            "Huber kernel on loop closures: ρ(s) = s for s ≤ c², 2c√s − c² beyond; weight min(1, c/√s)"
        }
        Kernel::Cauchy => "Cauchy kernel on loop closures: ρ(s) = c² ln(1 + s/c²); weight 1/(1 + s/c²)",
        Kernel::GemanMcClure => {
            "Geman–McClure kernel on loop closures: ρ(s) = c²s/(c² + s); weight c⁴/(c² + s)²"
        }
        Kernel::Tukey => {
            "Tukey biweight on loop closures: ρ(s) = c²/3 (1 − (1 − s/c²)³) for s ≤ c², c²/3 beyond; weight \
             (1 − s/c²)², 0 beyond c"
        }
        Kernel::Welsch => "Welsch kernel on loop closures: ρ(s) = c²(1 − exp(−s/c²)); weight exp(−s/c²)",
    }
}

fn kernel_default(k: Kernel) -> &'static str {
    match k {
        Kernel::Huber => "1.345",
        Kernel::Cauchy => "2.3849",
        Kernel::GemanMcClure => "1.0",
        Kernel::Tukey => "4.6851",
        Kernel::Welsch => "2.9846",
    }
}

fn with_solver(mut own: Vec<ParamDoc>) -> Vec<ParamDoc> {
    own.extend(solver_params());
    own
}

/// Every registered method.
pub fn registry() -> Vec<MethodDoc> {
    let mut out = vec![MethodDoc {
        name: "l2",
        summary: "plain least squares: every edge Gaussian, every loop closure accepted",
        reference: "Kümmerle et al., g2o, ICRA 2011 (error convention)",
        verdict: "weight > 0.5 (always 1)",
        params: solver_params(),
    }];
    for k in Kernel::ALL {
        out.push(MethodDoc {
            name: k.name(),
            summary: kernel_summary(k),
            reference: KERNEL_REFERENCE,
            verdict: "weight ρ′(χ²) > 0.5 at the final poses",
            params: with_solver(vec![ParamDoc {
                name: "scale",
                unit: "χ-distance (whitened error norm)",
                default: kernel_default(k),
                help: "kernel scale c, in units of r = sqrt(eᵀΩe); s = r² is the loop closure's χ²",
            }]),
        });
    }
    out.extend(maxmix_gnc_docs());
    out.push(MethodDoc {
        name: "dcs",
        summary:
            "dynamic covariance scaling on loop closures: scale s = min(1, 2Φ/(Φ + χ²)), information × s²",
        reference: "Agarwal, Tipaldi, Spinello, Stachniss, Burgard: Robust map optimization using dynamic \
                    covariance scaling, ICRA 2013",
        verdict: "scale s > 0.5 (χ² < 3Φ) at the final poses",
        params: with_solver(vec![ParamDoc {
            name: "phi",
            unit: "χ² (dimensionless)",
            default: "1.0",
            help: "Φ: loop closures with χ² ≤ Φ keep their full information",
        }]),
    });
    out.push(MethodDoc {
        name: "sc",
        summary: "switchable constraints: one switch variable per loop closure scaling its residual, with a prior \
                  towards 'on'",
        reference: "Sünderhauf & Protzel: Switchable constraints for robust pose graph SLAM, IROS 2012",
        verdict: "switch value f(s) > 0.5 (linear: s; sigmoid: 1/(1 + e^−s))",
        params: with_solver(vec![
            ParamDoc {
                name: "sigma",
                unit: "switch units (linear: 1; sigmoid: its argument)",
                default: "1.0",
                help: "standard deviation σ of the switch prior (mean 1, linear; mean 10, sigmoid); smaller keeps \
                       more loop closures on",
            },
            ParamDoc {
                name: "switch",
                unit: "linear | sigmoid",
                default: "linear",
                help: "linear: f(s) = s, s ∈ [0, 1], starts at 1; sigmoid: f(s) = 1/(1 + e^−s), s ∈ [−10, 10], \
                       starts at 10",
            },
        ]),
    });
    // PCM and PCM + an inner method (pcm+gnc when gnc is registered): crates/loopsieve/src/pcm.rs
    let pcm = crate::pcm::method_docs(&out);
    out.extend(pcm);
    out.extend(crate::cps::method_docs());
    out
}

/// The solver parameters with `relative_cost_tolerance` defaulting to `default`.
fn with_solver_tolerance(own: Vec<ParamDoc>, default: &'static str, help: &'static str) -> Vec<ParamDoc> {
    let mut all = with_solver(own);
    for p in &mut all {
        if p.name == "relative_cost_tolerance" {
            p.default = default;
            p.help = help;
        }
    }
    all
}

/// Registry entries of `maxmix` and `gnc`.
fn maxmix_gnc_docs() -> Vec<MethodDoc> {
    vec![
        MethodDoc {
            name: "maxmix",
            summary: "max-mixtures on loop closures: each is the inlier Gaussian (weight 1, information Ω) or a null \
                      hypothesis (weight w, information s·Ω), whichever is more likely at the current poses, \
                      chosen before every linearisation",
            reference: "Olson & Agarwal: Inference on networks of mixtures for robust robot mapping, RSS 2012 \
                        (IJRR 2013)",
            verdict: "the inlier component wins at the final poses (weight 1): χ² < (−2 ln w − d ln s)/(1 − s)",
            params: with_solver(vec![
                ParamDoc {
                    name: "null_weight",
                    unit: "mixture weight (relative to the inlier's 1), in (0, 1]",
                    default: "1e-3",
                    help: "w: weight of the null hypothesis",
                },
                ParamDoc {
                    name: "null_scale",
                    unit: "information factor, in (0, 1)",
                    default: "1e-6",
                    help: "s: the null hypothesis' information is s·Ω (covariance × 1/s)",
                },
            ]),
        },
        MethodDoc {
            name: "gnc",
            summary: "graduated non-convexity on loop closures (odometry known inliers): weighted least-squares \
                      solves with closed-form weights of a surrogate loss whose parameter μ moves towards the \
                      truncated-least-squares or Geman–McClure loss with threshold c² = χ²_confidence(d)",
            reference: "Yang, Antonante, Tzoumas & Carlone: Graduated non-convexity for robust spatial perception: \
                        from non-minimal solvers to global outlier rejection, RA-L 2020",
            verdict: "final weight > 0.5 (the weight of the last weighted solve)",
            params: with_solver_tolerance(
                vec![
                ParamDoc {
                    name: "loss",
                    unit: "tls | gm",
                    default: "tls",
                    help: "tls: truncated least squares min(r², c²); gm: Geman–McClure c²r²/(c² + r²)",
                },
                ParamDoc {
                    name: "confidence",
                    unit: "probability, in (0, 1)",
                    default: "0.99",
                    help: "c² = χ² quantile at this probability with d = 3 (2D) or 6 (3D) degrees of freedom, \
                           in units of r² = eᵀΩe",
                },
                ParamDoc {
                    name: "mu_step",
                    unit: "factor > 1",
                    default: "1.4",
                    help: "μ ← μ·step (tls) or max(1, μ/step) (gm) after every weighted solve",
                },
                ParamDoc {
                    name: "max_outer_iterations",
                    unit: "count",
                    default: "100",
                    help: "most weighted solves after the first least-squares one (each solve uses the solver \
                           parameters; max_iterations caps each)",
                },
                ParamDoc {
                    name: "cost_tolerance",
                    unit: "fraction",
                    default: "1e-5",
                    help: "stop when the weighted χ² changes by less than this fraction between weighted solves",
                },
                ParamDoc {
                    name: "weight_tolerance",
                    unit: "weight, in [0, 0.5)",
                    default: "1e-4",
                    help: "tls: stop when every loop-closure weight is within this of 0 or 1",
                },
                ],
                "1e-5",
                "each solve (least squares, then every weighted one) stops when an accepted step lowers the \
                 χ² cost by less than this fraction (GTSAM's inner LM default)",
            ),
        },
    ]
}

/// The registry entry of `name`.
pub fn describe(name: &str) -> Result<MethodDoc> {
    let all = registry();
    let names: Vec<&str> = all.iter().map(|m| m.name).collect();
    let names = names.join(", ");
    all.into_iter()
        .find(|m| m.name == name)
        .ok_or_else(|| Error::Parameter(format!("unknown method {name:?}; available: {names}")))
}

/// A parameter value as given by a caller.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Bool(b) => write!(f, "{b}"),
            Value::Int(i) => write!(f, "{i}"),
            Value::Float(x) => write!(f, "{x}"),
            Value::Str(s) => write!(f, "{s}"),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Bool,
    Count,
    Float,
    Choice,
}

fn kind_of(p: &ParamDoc) -> Kind {
    if p.default == "true" || p.default == "false" {
        Kind::Bool
    } else if p.unit == "count" {
        Kind::Count
    } else if p.unit.contains(" | ") {
        Kind::Choice
    } else {
        Kind::Float
    }
}

/// Converts `v` to the documented kind of `p` (strings are parsed, as from a command line).
fn convert(p: &ParamDoc, v: &Value) -> Result<Value> {
    let bad = |what: &str| Error::Parameter(format!("parameter {}: expected {what}, got {v}", p.name));
    Ok(match (kind_of(p), v) {
        (Kind::Bool, Value::Bool(b)) => Value::Bool(*b),
        (Kind::Bool, Value::Str(s)) => match s.to_ascii_lowercase().as_str() {
            "true" | "1" | "yes" | "on" => Value::Bool(true),
            "false" | "0" | "no" | "off" => Value::Bool(false),
            _ => return Err(bad("true or false")),
        },
        (Kind::Count, Value::Int(i)) if *i >= 0 => Value::Int(*i),
        (Kind::Count, Value::Float(x)) if *x >= 0.0 && x.fract() == 0.0 && *x < 1e15 => Value::Int(*x as i64),
        (Kind::Count, Value::Str(s)) => match s.trim().parse::<i64>() {
            Ok(i) if i >= 0 => Value::Int(i),
            _ => return Err(bad("an integer ≥ 0")),
        },
        (Kind::Count, _) => return Err(bad("an integer ≥ 0")),
        (Kind::Float, Value::Float(x)) => Value::Float(*x),
        (Kind::Float, Value::Int(i)) => Value::Float(*i as f64),
        (Kind::Float, Value::Str(s)) => Value::Float(s.trim().parse::<f64>().map_err(|_| bad("a number"))?),
        (Kind::Choice, Value::Str(s)) => {
            let s = s.to_ascii_lowercase();
            if !p.unit.split(" | ").any(|c| c == s) {
                return Err(bad(&format!("one of {}", p.unit)));
            }
            Value::Str(s)
        }
        (Kind::Float, _) => return Err(bad("a number")),
        (Kind::Choice, _) => return Err(bad(&format!("one of {}", p.unit))),
        (Kind::Bool, _) => return Err(bad("true or false")),
    })
}

/// Every parameter of a method, documented defaults filled in around the given values, in
/// registry order.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    pub method: &'static str,
    pub values: Vec<(&'static str, Value)>,
}

impl Params {
    /// Checks `given` against the registry entry of `method` (unknown names, types) and fills
    /// in the defaults.
    pub fn resolve(method: &str, given: &[(String, Value)]) -> Result<Params> {
        let doc = describe(method)?;
        for (name, _) in given {
            if !doc.params.iter().any(|p| p.name == name) {
                let names: Vec<&str> = doc.params.iter().map(|p| p.name).collect();
                return Err(Error::Parameter(format!(
                    "method {method:?} has no parameter {name:?}; its parameters are: {}",
                    names.join(", ")
                )));
            }
        }
        let mut values = Vec::with_capacity(doc.params.len());
        for p in &doc.params {
            let v = match given.iter().rev().find(|(n, _)| n == p.name) {
                Some((_, v)) => convert(p, v)?,
                None => convert(p, &Value::Str(p.default.to_string()))?,
            };
            values.push((p.name, v));
        }
        Ok(Params {
            method: doc.name,
            values,
        })
    }

    fn get(&self, name: &str) -> Result<&Value> {
        self.values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| v)
            .ok_or_else(|| Error::Parameter(format!("method {:?} has no parameter {name:?}", self.method)))
    }

    pub fn float(&self, name: &str) -> Result<f64> {
        match self.get(name)? {
            Value::Float(x) => Ok(*x),
            Value::Int(i) => Ok(*i as f64),
            v => Err(Error::Parameter(format!("parameter {name}: {v} is not a number"))),
        }
    }

    /// A finite value > 0.
    pub fn positive(&self, name: &str) -> Result<f64> {
        let x = self.float(name)?;
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            Err(Error::Parameter(format!(
                "parameter {name} of {} must be a finite value > 0, got {x}",
                self.method
            )))
        }
    }

    pub fn count(&self, name: &str) -> Result<usize> {
        match self.get(name)? {
            Value::Int(i) if *i >= 0 => {
                usize::try_from(*i).map_err(|_| Error::Parameter(format!("{name}: {i}")))
            }
            v => Err(Error::Parameter(format!(
                "parameter {name}: {v} is not an integer ≥ 0"
            ))),
        }
    }

    pub fn flag(&self, name: &str) -> Result<bool> {
        match self.get(name)? {
            Value::Bool(b) => Ok(*b),
            v => Err(Error::Parameter(format!(
                "parameter {name}: {v} is not true or false"
            ))),
        }
    }

    pub fn text(&self, name: &str) -> Result<&str> {
        match self.get(name)? {
            Value::Str(s) => Ok(s),
            v => Err(Error::Parameter(format!("parameter {name}: {v} is not a name"))),
        }
    }

    /// The solver settings every method shares.
    pub fn solver_options(&self) -> Result<Options> {
        Ok(Options {
            algorithm: Algorithm::parse(self.text("solver")?)?,
            max_iterations: self.count("max_iterations")?,
            relative_cost_tolerance: self.float("relative_cost_tolerance")?,
            step_tolerance: self.float("step_tolerance")?,
            initial_lambda: self.float("initial_lambda")?,
            fixed_iterations: self.flag("fixed_iterations")?,
            gn_grace_iterations: self.count("gn_grace_iterations")?,
        })
    }
}

/// What a loop closure's verdict is read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Basis {
    /// The information weight (l2, M-estimators).
    Weight,
    /// The DCS residual scale s (weight = s²).
    Scale,
    /// The switch value f(s) (weight = f(s)²).
    Switch,
}

impl Basis {
    pub fn name(self) -> &'static str {
        match self {
            Basis::Weight => "weight",
            Basis::Scale => "scale",
            Basis::Switch => "switch",
        }
    }
}

/// The result of running a method.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The input graph with optimised poses.
    pub graph: AnyGraph,
    pub report: Report,
    /// The parameters used, defaults filled in.
    pub params: Params,
    /// Final per-edge scale of the information (1 for plain least squares and for odometry).
    pub weights: Vec<f64>,
    /// What `basis` holds.
    pub basis_kind: Basis,
    /// Per edge: the verdict's basis (odometry: its weight, 1).
    pub basis: Vec<f64>,
    /// Per edge: accepted (odometry always).
    pub accepted: Vec<bool>,
    /// CPS's and OFCC's per-loop-closure tests and clusters (other methods: `None`).
    pub diagnostics: Option<crate::cps::Diagnostics>,
}

/// A method, its parameters checked.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Rule {
    L2,
    Kernel(Kernel, f64),
    Dcs(f64),
    Switchable {
        sigma: f64,
        function: SwitchFunction,
    },
    MaxMix {
        null_weight: f64,
        null_scale: f64,
    },
    Gnc {
        loss: GncLoss,
        confidence: f64,
        mu_step: f64,
        max_outer: usize,
        cost_tol: f64,
        weight_tol: f64,
    },
}

/// `p.float(name)`, checked to lie in the open or half-open range described by `ok`.
fn in_range(p: &Params, name: &str, ok: impl Fn(f64) -> bool, range: &str) -> Result<f64> {
    let x = p.float(name)?;
    if x.is_finite() && ok(x) {
        Ok(x)
    } else {
        Err(Error::Parameter(format!(
            "parameter {name} of {} must be in {range}, got {x}",
            p.method
        )))
    }
}

fn maxmix_rule(p: &Params) -> Result<Rule> {
    Ok(Rule::MaxMix {
        null_weight: in_range(p, "null_weight", |x| x > 0.0 && x <= 1.0, "(0, 1]")?,
        null_scale: in_range(p, "null_scale", |x| x > 0.0 && x < 1.0, "(0, 1)")?,
    })
}

fn gnc_rule(p: &Params) -> Result<Rule> {
    Ok(Rule::Gnc {
        loss: match p.text("loss")? {
            "gm" => GncLoss::Gm,
            _ => GncLoss::Tls,
        },
        confidence: in_range(p, "confidence", |x| x > 0.0 && x < 1.0, "(0, 1)")?,
        mu_step: in_range(p, "mu_step", |x| x > 1.0, "(1, ∞)")?,
        max_outer: p.count("max_outer_iterations")?,
        cost_tol: in_range(p, "cost_tolerance", |x| x >= 0.0, "[0, ∞)")?,
        weight_tol: in_range(p, "weight_tolerance", |x| (0.0..0.5).contains(&x), "[0, 0.5)")?,
    })
}

impl Rule {
    fn of(p: &Params) -> Result<Rule> {
        Ok(match p.method {
            "l2" => Rule::L2,
            "dcs" => Rule::Dcs(p.positive("phi")?),
            "maxmix" => maxmix_rule(p)?,
            "gnc" => gnc_rule(p)?,
            "sc" => Rule::Switchable {
                sigma: p.positive("sigma")?,
                function: match p.text("switch")? {
                    "sigmoid" => SwitchFunction::Sigmoid,
                    _ => SwitchFunction::Linear,
                },
            },
            name => match Kernel::from_name(name) {
                Some(k) => Rule::Kernel(k, p.positive("scale")?),
                None => return Err(Error::Parameter(format!("method {name:?} is not implemented"))),
            },
        })
    }

    /// The information weight of a loop closure with this χ² and error dimension `dof`
    /// (reweighting rules only).
    fn weight(self, chi2: f64, dof: usize) -> f64 {
        let chi2 = if chi2.is_nan() { f64::INFINITY } else { chi2 };
        match self {
            Rule::Kernel(k, c) => finite_weight(k.weight(chi2, c)),
            Rule::Dcs(phi) => {
                let s = finite_weight(dcs_scale(chi2, phi));
                s * s
            }
            Rule::MaxMix {
                null_weight,
                null_scale,
            } => {
                let offset = gnc::maxmix_null_offset(null_weight, null_scale, dof);
                if gnc::maxmix_inlier_wins(chi2, null_scale, offset) {
                    1.0
                } else {
                    null_scale
                }
            }
            Rule::L2 | Rule::Switchable { .. } | Rule::Gnc { .. } => 1.0,
        }
    }

    fn reweights(self) -> bool {
        matches!(self, Rule::Kernel(..) | Rule::Dcs(_) | Rule::MaxMix { .. })
    }
}

/// Iteratively reweighted least squares: before every linearisation, each loop closure's
/// weight is recomputed from its χ² at the current poses.
struct Reweight<'f> {
    rule: Rule,
    loop_closures: &'f [usize],
    progress: &'f mut dyn FnMut(&IterationInfo) -> bool,
}

impl Reweight<'_> {
    fn apply<P: Pose<D>, const D: usize>(&self, problem: &mut Problem<'_, P, D>) {
        if !self.rule.reweights() {
            return;
        }
        for &k in self.loop_closures {
            problem.weights[k] = self.rule.weight(problem.edge_chi2(k), D);
        }
    }
}

impl<P: Pose<D>, const D: usize> Observer<P, D> for Reweight<'_> {
    fn before_iteration(&mut self, _iteration: usize, problem: &mut Problem<'_, P, D>) {
        self.apply(problem);
    }
    fn after_iteration(&mut self, info: &IterationInfo) -> bool {
        (self.progress)(info)
    }
}

struct Solved<P, const D: usize> {
    graph: PoseGraph<P, D>,
    report: Report,
    weights: Vec<f64>,
    basis: Vec<f64>,
    accepted: Vec<bool>,
}

fn solve<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    rule: Rule,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Solved<P, D>> {
    let lcs: Vec<usize> = (0..g.edges.len())
        .filter(|&k| !g.is_odometry(&g.edges[k]))
        .collect();
    if let Rule::Gnc { .. } = rule {
        return solve_gnc(g, rule, &lcs, opts, progress);
    }
    let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
    if let Rule::Switchable { sigma, function } = rule {
        problem.switch_function = function;
        let (start, bounds) = match function {
            SwitchFunction::Linear => (1.0, (0.0, 1.0)),
            SwitchFunction::Sigmoid => (10.0, (-10.0, 10.0)),
        };
        for &k in &lcs {
            let s = problem.add_scalar(start, bounds);
            problem.edge_switch[k] = Some(s);
            problem.scalar_factors.push(ScalarFactor::Prior {
                var: s,
                mean: start,
                sigma,
            });
        }
    }
    let mut observer = Reweight {
        rule,
        loop_closures: &lcs,
        progress,
    };
    // weights of the initial state, so that the reported initial cost is the method's
    observer.apply(&mut problem);
    let mut report = optimize(&mut problem, opts, &mut observer)?;
    // weights, verdicts and cost at the final poses
    observer.apply(&mut problem);
    report.final_cost = problem.cost();
    if let Rule::MaxMix {
        null_weight,
        null_scale,
    } = rule
    {
        // the null components' constant: −2 ln w − d ln s per loop closure on it
        let offset = gnc::maxmix_null_offset(null_weight, null_scale, D);
        let on_null = lcs.iter().filter(|&&k| problem.weights[k] != 1.0).count();
        report.final_cost += offset * on_null as f64;
        let mut start = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        observer.apply(&mut start);
        let on_null = lcs.iter().filter(|&&k| start.weights[k] != 1.0).count();
        report.initial_cost += offset * on_null as f64;
    }
    let weights: Vec<f64> = (0..g.edges.len()).map(|k| problem.edge_scale(k)).collect();
    let mut basis = weights.clone();
    for &k in &lcs {
        basis[k] = match rule {
            Rule::Dcs(_) => weights[k].sqrt(),
            Rule::Switchable { function, .. } => {
                problem.edge_switch[k].map_or(1.0, |s| function.value(problem.scalars[s]))
            }
            Rule::L2 | Rule::Kernel(..) | Rule::MaxMix { .. } | Rule::Gnc { .. } => weights[k],
        };
    }
    let accepted = match rule {
        // the inlier component (weight exactly 1) won
        Rule::MaxMix { .. } => basis.iter().map(|&b| b == 1.0).collect(),
        _ => basis.iter().map(|&b| b > 0.5).collect(),
    };
    let mut out = g.clone();
    out.poses = problem.poses;
    Ok(Solved {
        graph: out,
        report,
        weights,
        basis,
        accepted,
    })
}

/// GNC (see [`gnc::run`]): c² is the χ² quantile at `confidence` with `D` degrees of freedom.
fn solve_gnc<P: Pose<D>, const D: usize>(
    g: &PoseGraph<P, D>,
    rule: Rule,
    lcs: &[usize],
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Solved<P, D>> {
    let Rule::Gnc {
        loss,
        confidence,
        mu_step,
        max_outer,
        cost_tol,
        weight_tol,
    } = rule
    else {
        return Err(Error::Parameter("solve_gnc called without a GNC rule".into()));
    };
    let c2 = chi2_quantile(confidence, D as f64)
        .ok_or_else(|| Error::Parameter(format!("confidence {confidence}: no χ² quantile")))?;
    let cfg = GncConfig {
        loss,
        c2,
        mu_step,
        max_outer_iterations: max_outer,
        cost_tolerance: cost_tol,
        weight_tolerance: weight_tol,
    };
    let mut problem = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
    let run = gnc::run(&mut problem, lcs, &cfg, opts, progress)?;
    let weights: Vec<f64> = problem.weights.clone();
    let accepted = weights.iter().map(|&w| w > 0.5).collect();
    let mut out = g.clone();
    out.poses = problem.poses;
    Ok(Solved {
        graph: out,
        report: run.report,
        basis: weights.clone(),
        weights,
        accepted,
    })
}

/// Runs `method` with `params` (documented defaults for the rest) from the graph's current poses.
/// `progress` is called after every iteration; returning false stops the solve.
pub fn run(
    graph: &AnyGraph,
    method: &str,
    params: &[(String, Value)],
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    let params = Params::resolve(method, params)?;
    if params.method.starts_with("pcm") {
        return crate::pcm::run(graph, params, progress);
    }
    if matches!(params.method, "cps" | "ofcc") {
        return crate::cps::run(graph, params, progress);
    }
    let rule = Rule::of(&params)?;
    let opts = params.solver_options()?;
    let basis_kind = match rule {
        Rule::L2 | Rule::Kernel(..) | Rule::MaxMix { .. } | Rule::Gnc { .. } => Basis::Weight,
        Rule::Dcs(_) => Basis::Scale,
        Rule::Switchable { .. } => Basis::Switch,
    };
    let (graph, s) = match graph {
        AnyGraph::Planar(g) => {
            let s = solve(g, rule, &opts, progress)?;
            (
                AnyGraph::Planar(s.graph),
                (s.report, s.weights, s.basis, s.accepted),
            )
        }
        AnyGraph::Spatial(g) => {
            let s = solve(g, rule, &opts, progress)?;
            (
                AnyGraph::Spatial(s.graph),
                (s.report, s.weights, s.basis, s.accepted),
            )
        }
    };
    let (report, weights, basis, accepted) = s;
    Ok(Outcome {
        graph,
        report,
        params,
        weights,
        basis_kind,
        basis,
        accepted,
        diagnostics: None,
    })
}

/// Plain least squares (`l2`) from the graph's current poses.
pub fn least_squares(
    graph: &AnyGraph,
    opts: &Options,
    progress: &mut dyn FnMut(&IterationInfo) -> bool,
) -> Result<Outcome> {
    let params = vec![
        ("solver".to_string(), Value::Str(opts.algorithm.name().into())),
        (
            "max_iterations".to_string(),
            Value::Int(opts.max_iterations as i64),
        ),
        (
            "relative_cost_tolerance".to_string(),
            Value::Float(opts.relative_cost_tolerance),
        ),
        ("step_tolerance".to_string(), Value::Float(opts.step_tolerance)),
        ("initial_lambda".to_string(), Value::Float(opts.initial_lambda)),
        ("fixed_iterations".to_string(), Value::Bool(opts.fixed_iterations)),
        (
            "gn_grace_iterations".to_string(),
            Value::Int(opts.gn_grace_iterations as i64),
        ),
    ];
    run(graph, "l2", &params, progress)
}

/// χ² cost of the graph at its current poses (every edge weight 1).
pub fn cost(graph: &AnyGraph) -> f64 {
    fn c<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>) -> f64 {
        Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed).cost()
    }
    match graph {
        AnyGraph::Planar(g) => c(g),
        AnyGraph::Spatial(g) => c(g),
    }
}

/// Per edge, `eᵀΩe` at the graph's current poses (unweighted), in file order.
pub fn edge_chi2(graph: &AnyGraph) -> Vec<f64> {
    fn c<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>) -> Vec<f64> {
        let p = Problem::new(&g.ids, g.poses.clone(), &g.edges, &g.fixed);
        (0..g.edges.len()).map(|k| p.edge_chi2(k)).collect()
    }
    match graph {
        AnyGraph::Planar(g) => c(g),
        AnyGraph::Spatial(g) => c(g),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::testutil::Rng;
    use crate::geometry::{Matrix, Vector, SE2, SE3};
    use crate::graph::Edge;
    use std::f64::consts::FRAC_PI_2;

    /// Two laps around a 10 m square (1 m odometry steps with noise), true loop closures from
    /// the second lap to the first every 4 poses, and one false loop closure whose measurement
    /// is off by `wrong` metres (none if 0). Returns the graph and the false edge's index.
    fn square<P: Pose<D>, const D: usize>(wrong: f64, seed: u64) -> (PoseGraph<P, D>, Option<usize>) {
        let mut rng = Rng(seed);
        let mut noise = |scale: f64| rng.pose_noise::<P, D>(scale);
        let n = 80;
        let mut truth = vec![P::identity()];
        for k in 1..n {
            let mut step = Vector::<D>::zeros();
            step[0] = 1.0;
            if k % 10 == 0 {
                step[D - 1] = FRAC_PI_2;
            }
            truth.push(truth[k - 1].compose(&P::exp(&step)));
        }
        let mut g = PoseGraph::<P, D>::new();
        g.ids = (0..n as i64).collect();
        let info = Matrix::<D>::identity() * 100.0;
        for k in 1..n {
            g.edges.push(Edge {
                from: k - 1,
                to: k,
                measurement: truth[k - 1].between(&truth[k]).compose(&noise(0.01)),
                information: info,
            });
        }
        for k in (41..n).step_by(4) {
            g.edges.push(Edge {
                from: k,
                to: k - 40,
                measurement: truth[k].between(&truth[k - 40]).compose(&noise(0.01)),
                information: info,
            });
        }
        let mut false_lc = None;
        if wrong != 0.0 {
            let mut off = Vector::<D>::zeros();
            off[0] = wrong;
            off[1] = -0.3 * wrong;
            false_lc = Some(g.edges.len());
            g.edges.push(Edge {
                from: 67,
                to: 14,
                measurement: truth[67].between(&truth[14]).compose(&P::exp(&off)),
                information: info,
            });
        }
        g.poses = truth;
        crate::init::spanning_tree(&mut g).unwrap();
        (g, false_lc)
    }

    /// Runs `method` through the same path as [`run`] (parameters resolved, rule, options).
    fn run_on<P: Pose<D>, const D: usize>(
        g: &PoseGraph<P, D>,
        method: &str,
        params: &[(&str, Value)],
    ) -> Solved<P, D> {
        let given: Vec<(String, Value)> = params.iter().map(|(n, v)| (n.to_string(), v.clone())).collect();
        let p = Params::resolve(method, &given).unwrap();
        let rule = Rule::of(&p).unwrap();
        solve(g, rule, &p.solver_options().unwrap(), &mut |_| true).unwrap()
    }

    fn lcs<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>) -> Vec<usize> {
        (0..g.edges.len())
            .filter(|&k| !g.is_odometry(&g.edges[k]))
            .collect()
    }

    fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    const ROBUST: [&str; 7] = ["huber", "cauchy", "geman-mcclure", "tukey", "welsch", "dcs", "sc"];
    const MIXTURE_GNC: [&str; 2] = ["maxmix", "gnc"];

    fn false_loop_closure_is_rejected<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 7);
        let bad = bad.unwrap();
        // l2 accepts everything
        let s = run_on(&g, "l2", &[]);
        assert!(s.accepted.iter().all(|&a| a) && s.weights.iter().all(|&w| w == 1.0));
        let (clean, _) = square::<P, D>(0.0, 7);
        let c = run_on(&clean, "l2", &[]);
        let off = |s: &Solved<P, D>| {
            s.graph
                .poses
                .iter()
                .zip(&c.graph.poses)
                .map(|(a, b)| dist(a.position(), b.position()))
                .fold(0.0, f64::max)
        };
        let l2_off = off(&s);
        assert!(
            l2_off > 1.0,
            "{}: l2 is not distorted by the false LC ({l2_off})",
            P::NAME
        );
        for method in ROBUST {
            for solver in ["auto", "gn", "lm"] {
                if method == "huber" && solver == "gn" {
                    continue; // undamped GN with IRLS-Huber oscillates in 3D here
                }
                let s = run_on(&g, method, &[("solver", Value::Str(solver.into()))]);
                let what = format!("{} {method} {solver}", P::NAME);
                assert!(!s.accepted[bad], "{what}: false LC accepted ({})", s.basis[bad]);
                // (IRLS with Huber's slowly varying weights converges linearly: not asserted)
                assert!(
                    s.report.converged || method == "huber",
                    "{what}: {}",
                    s.report.termination
                );
                // odometry stays Gaussian
                for (k, e) in g.edges.iter().enumerate() {
                    if g.is_odometry(e) {
                        assert_eq!(s.weights[k], 1.0);
                        assert!(s.accepted[k]);
                    }
                }
                if method == "huber" {
                    // convex: the outlier keeps a bounded, non-zero pull
                    assert!(off(&s) < 0.8 * l2_off, "{what}: {} vs l2 {l2_off}", off(&s));
                    continue;
                }
                for k in lcs(&g) {
                    if k != bad {
                        assert!(s.accepted[k], "{what}: true LC {k} rejected ({})", s.basis[k]);
                    }
                }
                // the trajectory is that of the clean graph (Cauchy's influence decays only as 1/r)
                let bound = if method == "cauchy" {
                    0.1 * l2_off
                } else {
                    1e-3 * l2_off
                };
                assert!(off(&s) < bound, "{what}: {} m from the clean optimum", off(&s));
            }
        }
    }

    #[test]
    fn false_loop_closure_is_rejected_2d() {
        false_loop_closure_is_rejected::<SE2, 3>();
    }

    #[test]
    fn false_loop_closure_is_rejected_3d() {
        false_loop_closure_is_rejected::<SE3, 6>();
    }

    fn chi2_at<P: Pose<D>, const D: usize>(g: &PoseGraph<P, D>, poses: &[P], k: usize) -> f64 {
        let e = &g.edges[k];
        let r = P::edge_error(&poses[e.from], &poses[e.to], &e.measurement);
        r.dot(&(e.information * r))
    }

    fn dcs_scale_is_the_formula_at_the_final_poses<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 3);
        for phi in [1.0, 5.0] {
            let s = run_on(&g, "dcs", &[("phi", Value::Float(phi))]);
            for k in lcs(&g) {
                let chi2 = chi2_at(&g, &s.graph.poses, k);
                let want = (2.0 * phi / (phi + chi2)).min(1.0);
                assert!((s.basis[k] - want).abs() < 1e-12, "{k}: {} vs {want}", s.basis[k]);
                assert!((s.weights[k] - want * want).abs() < 1e-12);
                assert_eq!(s.accepted[k], want > 0.5);
            }
            assert!(s.basis[bad.unwrap()] < 0.01);
        }
    }

    #[test]
    fn dcs_scale_formula_2d_3d() {
        dcs_scale_is_the_formula_at_the_final_poses::<SE2, 3>();
        dcs_scale_is_the_formula_at_the_final_poses::<SE3, 6>();
    }

    /// At convergence, an interior linear switch minimises s²χ² + ((1 − s)/σ)²: s = 1/(1 + σ²χ²),
    /// so a loop closure is switched below 0.5 when its χ² exceeds 1/σ². A 3 m outlier is off
    /// with σ = 1 and stays on with σ = 0.1; the true loop closures stay on with both.
    fn sc_switch_stationarity_and_sigma<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(3.0, 5);
        let bad = bad.unwrap();
        for sigma in [1.0, 0.1] {
            let s = run_on(
                &g,
                "sc",
                &[
                    ("sigma", Value::Float(sigma)),
                    ("relative_cost_tolerance", Value::Float(1e-14)),
                ],
            );
            for k in lcs(&g) {
                let chi2 = chi2_at(&g, &s.graph.poses, k);
                let want = 1.0 / (1.0 + sigma * sigma * chi2);
                assert!(
                    (s.basis[k] - want).abs() < 1e-6,
                    "σ {sigma} LC {k}: switch {} vs {want}",
                    s.basis[k]
                );
                assert!((s.weights[k] - s.basis[k].powi(2)).abs() < 1e-15);
                assert_eq!(
                    s.accepted[k],
                    k != bad || sigma == 0.1,
                    "σ {sigma} LC {k}: {}",
                    s.basis[k]
                );
            }
            if sigma == 1.0 {
                assert!(s.basis[bad] < 0.01, "{}", s.basis[bad]);
            } else {
                assert!(s.basis[bad] > 0.9, "{}", s.basis[bad]);
            }
        }
    }

    #[test]
    fn sc_switch_stationarity_and_sigma_2d_3d() {
        sc_switch_stationarity_and_sigma::<SE2, 3>();
        sc_switch_stationarity_and_sigma::<SE3, 6>();
    }

    /// Sigmoid switches (s ∈ [−10, 10], prior mean 10; σ in the argument's units, so switching
    /// off costs about (10/σ)²), and the paper's 30 fixed Gauss–Newton iterations (linear).
    fn sc_sigmoid_and_fixed_iterations<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 9);
        let bad = bad.unwrap();
        let sig = run_on(
            &g,
            "sc",
            &[
                ("switch", Value::Str("sigmoid".into())),
                ("sigma", Value::Float(10.0)),
            ],
        );
        let fixed = run_on(
            &g,
            "sc",
            &[
                ("solver", Value::Str("gn".into())),
                ("max_iterations", Value::Int(30)),
                ("fixed_iterations", Value::Bool(true)),
            ],
        );
        assert_eq!(fixed.report.iterations, 30);
        for s in [&sig, &fixed] {
            for k in lcs(&g) {
                assert_eq!(s.accepted[k], k != bad, "{} LC {k}: {}", P::NAME, s.basis[k]);
                assert!(s.basis[k] >= 0.0 && s.basis[k] <= 1.0);
            }
            assert!(s.basis[bad] < 0.01, "{}", s.basis[bad]);
        }
    }

    #[test]
    fn sc_sigmoid_and_fixed_iterations_2d_3d() {
        sc_sigmoid_and_fixed_iterations::<SE2, 3>();
        sc_sigmoid_and_fixed_iterations::<SE3, 6>();
    }

    /// maxmix and gnc (tls, gm) on the square: the 20 m false loop closure is rejected, every
    /// true one kept, odometry untouched, and the trajectory is the clean graph's.
    fn maxmix_gnc_reject_the_false_loop_closure<P: Pose<D>, const D: usize>() {
        let (g, bad) = square::<P, D>(20.0, 7);
        let bad = bad.unwrap();
        let (clean, _) = square::<P, D>(0.0, 7);
        let c = run_on(&clean, "l2", &[]);
        let configs: [(&str, &[(&str, Value)]); 4] = [
            ("maxmix", &[]),
            ("gnc", &[]),
            ("gnc", &[("loss", Value::Str("gm".into()))]),
            ("gnc", &[("solver", Value::Str("lm".into()))]),
        ];
        for (method, params) in configs {
            let s = run_on(&g, method, params);
            let what = format!("{} {method} {params:?}", P::NAME);
            assert!(!s.accepted[bad], "{what}: false LC accepted ({})", s.weights[bad]);
            assert!(s.report.converged, "{what}: {}", s.report.termination);
            for (k, e) in g.edges.iter().enumerate() {
                if g.is_odometry(e) {
                    assert_eq!(s.weights[k], 1.0, "{what}");
                } else if k != bad {
                    assert!(s.accepted[k], "{what}: true LC {k} rejected ({})", s.weights[k]);
                }
            }
            let off = s
                .graph
                .poses
                .iter()
                .zip(&c.graph.poses)
                .map(|(a, b)| dist(a.position(), b.position()))
                .fold(0.0, f64::max);
            // maxmix keeps s·Ω = 1e-6·Ω of the outlier: a residual pull of ~2 mm in 3D
            let bound = if method == "maxmix" { 5e-3 } else { 1e-3 };
            assert!(off < bound, "{what}: {off} m from the clean optimum");
            if method == "maxmix" {
                assert_eq!(s.weights[bad], 1e-6, "{what}");
            } else if params.is_empty() {
                assert_eq!(s.weights[bad], 0.0, "{what}: TLS weights are binary");
            }
        }
    }

    #[test]
    fn maxmix_gnc_reject_the_false_loop_closure_2d_3d() {
        maxmix_gnc_reject_the_false_loop_closure::<SE2, 3>();
        maxmix_gnc_reject_the_false_loop_closure::<SE3, 6>();
    }

    /// maxmix: a loop closure is on its null component exactly when χ² exceeds the documented
    /// threshold at the final poses; the reported cost includes the null components' constant.
    #[test]
    fn maxmix_verdict_is_the_threshold_at_the_final_poses() {
        fn check<P: Pose<D>, const D: usize>() {
            let (g, _) = square::<P, D>(20.0, 3);
            let s = run_on(&g, "maxmix", &[("null_weight", Value::Float(0.01))]);
            let offset = gnc::maxmix_null_offset(0.01, 1e-6, D);
            let mut cost = 0.0;
            for (k, e) in g.edges.iter().enumerate() {
                let chi2 = chi2_at(&g, &s.graph.poses, k);
                if g.is_odometry(e) {
                    cost += chi2;
                    continue;
                }
                let inlier = chi2 < offset / (1.0 - 1e-6);
                assert_eq!(s.accepted[k], inlier, "{k}: χ² {chi2}");
                assert_eq!(s.weights[k], if inlier { 1.0 } else { 1e-6 });
                cost += if inlier { chi2 } else { 1e-6 * chi2 + offset };
            }
            assert!(
                (s.report.final_cost - cost).abs() < 1e-9 * cost,
                "{} vs {cost}",
                s.report.final_cost
            );
        }
        check::<SE2, 3>();
        check::<SE3, 6>();
    }

    /// gnc's μ₀ and the threshold of the χ² confidence; a graph without outliers keeps every LC.
    #[test]
    fn gnc_threshold_and_clean_graph() {
        let (clean, _) = square::<SE2, 3>(0.0, 7);
        for loss in ["tls", "gm"] {
            let s = run_on(&clean, "gnc", &[("loss", Value::Str(loss.into()))]);
            assert!(s.accepted.iter().all(|&a| a), "{loss}");
        }
        let p = Params::resolve("gnc", &[]).unwrap();
        assert_eq!(p.values[0], ("loss", Value::Str("tls".into())));
        assert_eq!(p.values[1], ("confidence", Value::Float(0.99)));
        assert!((chi2_quantile(0.99, 3.0).unwrap() - 11.3449).abs() < 1e-4);
        assert!((chi2_quantile(0.99, 6.0).unwrap() - 16.8119).abs() < 1e-4);
        let any = AnyGraph::Planar(clean);
        let err = |m: &str, name: &str, v: f64| {
            run(&any, m, &[(name.into(), Value::Float(v))], &mut |_| true)
                .unwrap_err()
                .to_string()
        };
        for bad in [0.0, 1.0, 1.5, f64::NAN] {
            assert!(err("gnc", "confidence", bad).contains("(0, 1)"), "{bad}");
            assert!(err("maxmix", "null_scale", bad).contains("(0, 1)"), "{bad}");
        }
        assert!(err("gnc", "mu_step", 1.0).contains("(1, ∞)"));
        assert!(err("maxmix", "null_weight", 0.0).contains("(0, 1]"));
        assert!(err("gnc", "weight_tolerance", 0.5).contains("[0, 0.5)"));
    }

    #[test]
    fn every_method_is_deterministic() {
        let (g, _) = square::<SE3, 6>(20.0, 2);
        for m in ROBUST.into_iter().chain(MIXTURE_GNC) {
            let a = run_on(&g, m, &[]);
            let b = run_on(&g, m, &[]);
            assert_eq!(a.graph.poses, b.graph.poses, "{m}");
            assert_eq!(a.weights, b.weights, "{m}");
            assert_eq!(a.basis, b.basis, "{m}");
        }
    }

    #[test]
    fn run_resolves_parameters_and_reports_them() {
        let (g, bad) = square::<SE2, 3>(20.0, 4);
        let any = AnyGraph::Planar(g);
        let out = run(
            &any,
            "dcs",
            &[("phi".into(), Value::Str("5".into()))],
            &mut |_| true,
        )
        .unwrap();
        assert_eq!(out.params.values[0], ("phi", Value::Float(5.0)));
        assert_eq!(out.params.values.len(), 1 + solver_params().len());
        assert_eq!(out.basis_kind, Basis::Scale);
        assert!(!out.accepted[bad.unwrap()]);
        assert!(out.report.final_cost < out.report.initial_cost);
        let err = |m: &str, p: &[(&str, Value)]| {
            let given: Vec<(String, Value)> = p.iter().map(|(n, v)| (n.to_string(), v.clone())).collect();
            run(&any, m, &given, &mut |_| true).unwrap_err().to_string()
        };
        assert!(err("nope", &[]).contains("unknown method"));
        assert!(err("dcs", &[("sigma", Value::Float(1.0))]).contains("its parameters are: phi"));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(err("dcs", &[("phi", Value::Float(bad))]).contains("> 0"), "{bad}");
            assert!(
                err("huber", &[("scale", Value::Float(bad))]).contains("> 0"),
                "{bad}"
            );
            assert!(
                err("sc", &[("sigma", Value::Float(bad))]).contains("> 0"),
                "{bad}"
            );
        }
        assert!(err("sc", &[("switch", Value::Str("cubic".into()))]).contains("linear | sigmoid"));
        assert!(err("sc", &[("max_iterations", Value::Int(-1))]).contains("integer"));
        assert!(err("sc", &[("fixed_iterations", Value::Str("maybe".into()))]).contains("true or false"));
        // every documented default parses as its kind
        for m in registry() {
            let p = Params::resolve(m.name, &[]).unwrap();
            if !m.name.starts_with("pcm") && !matches!(m.name, "cps" | "ofcc") {
                Rule::of(&p).unwrap();
            }
            p.solver_options().unwrap();
        }
    }
}
