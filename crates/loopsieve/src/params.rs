//! Method documentation (name, summary, reference, verdict rule, parameters with unit, default
//! and meaning) and parameter values as callers give them, checked against a method's
//! documentation and completed with its defaults.

use crate::solve::{Algorithm, Options};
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

/// `own` followed by the solver parameters.
pub(crate) fn with_solver(mut own: Vec<ParamDoc>) -> Vec<ParamDoc> {
    own.extend(solver_params());
    own
}

/// The solver parameters with `relative_cost_tolerance` defaulting to `default`.
pub(crate) fn with_solver_tolerance(
    own: Vec<ParamDoc>,
    default: &'static str,
    help: &'static str,
) -> Vec<ParamDoc> {
    let mut all = with_solver(own);
    for p in &mut all {
        if p.name == "relative_cost_tolerance" {
            p.default = default;
            p.help = help;
        }
    }
    all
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
    /// Checks `given` against the documentation `doc` of a method (unknown names, types) and
    /// fills in the defaults.
    pub fn resolve(doc: &MethodDoc, given: &[(String, Value)]) -> Result<Params> {
        let method = doc.name;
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

/// `p.float(name)`, checked to lie in the open or half-open range described by `ok`.
pub(crate) fn in_range(p: &Params, name: &str, ok: impl Fn(f64) -> bool, range: &str) -> Result<f64> {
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
