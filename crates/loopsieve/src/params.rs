//! Method documentation and parameters.
//!
//! Every method's parameters are one typed struct, declared with [`typed_params!`]: each field
//! has a type, a unit, a default (written once, as text), a range and a meaning. From it come the
//! registry documentation ([`ParamDoc`]: what `loopsieve methods`, the docs and the Python API
//! show), the parser of values given as text or numbers ([`Params::resolve`], used by the CLI,
//! Python and the bench harness — strings are parsed here, at the boundary, and nowhere else),
//! the typed value the methods run with (`from_params`) and the values a result records
//! (`values`).

use crate::solve::{Algorithm, Options, Prune, SwitchFunction};
use crate::{Error, Result};

/// Documentation of one parameter: name, unit, default, meaning, and the kind and range of
/// its values.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamDoc {
    pub name: &'static str,
    pub unit: &'static str,
    pub default: &'static str,
    pub help: &'static str,
    pub kind: Kind,
    pub range: Range,
}

/// What kind of value a parameter takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Bool,
    /// An integer ≥ 0.
    Count,
    Float,
    /// One of the names (lower case).
    Choice(&'static [&'static str]),
}

/// The numeric values a parameter may take (counts and floats; checked when a method's typed
/// parameters are built).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Range {
    /// Any value of the kind (floats: any number, infinities and NaN included).
    Any,
    /// A finite value > 0.
    Positive,
    /// A finite value ≥ 0.
    NonNegative,
    /// `low … high`, each end open or closed; `high` may be `f64::INFINITY` (always open).
    Interval {
        low: f64,
        low_open: bool,
        high: f64,
        high_open: bool,
    },
}

impl Range {
    /// `(low, high)`.
    pub const fn open(low: f64, high: f64) -> Range {
        Range::Interval {
            low,
            low_open: true,
            high,
            high_open: true,
        }
    }

    pub fn contains(self, x: f64) -> bool {
        match self {
            Range::Any => true,
            Range::Positive => x.is_finite() && x > 0.0,
            Range::NonNegative => x.is_finite() && x >= 0.0,
            Range::Interval {
                low,
                low_open,
                high,
                high_open,
            } => {
                let above = if low_open { x > low } else { x >= low };
                let below = if high_open { x < high } else { x <= high };
                x.is_finite() && above && below
            }
        }
    }

    /// How the range reads in an error message: `a finite value > 0`, `in (0, 1]`.
    pub fn describe(self) -> String {
        match self {
            Range::Any => "any value".into(),
            Range::Positive => "a finite value > 0".into(),
            Range::NonNegative => "a finite value ≥ 0".into(),
            Range::Interval {
                low,
                low_open,
                high,
                high_open,
            } => {
                let hi = if high.is_infinite() {
                    "∞".to_string()
                } else {
                    format!("{high}")
                };
                format!(
                    "in {}{low}, {hi}{}",
                    if low_open { "(" } else { "[" },
                    if high_open || high.is_infinite() { ")" } else { "]" }
                )
            }
        }
    }
}

/// A type a parameter can have.
pub trait ParamType: Sized {
    const KIND: Kind;
    /// From a value already converted to [`Self::KIND`] by [`Params::resolve`].
    fn from_value(v: &Value) -> Option<Self>;
    fn to_value(&self) -> Value;
}

impl ParamType for f64 {
    const KIND: Kind = Kind::Float;
    fn from_value(v: &Value) -> Option<f64> {
        match v {
            Value::Float(x) => Some(*x),
            Value::Int(i) => Some(*i as f64),
            _ => None,
        }
    }
    fn to_value(&self) -> Value {
        Value::Float(*self)
    }
}

impl ParamType for usize {
    const KIND: Kind = Kind::Count;
    fn from_value(v: &Value) -> Option<usize> {
        match v {
            Value::Int(i) => usize::try_from(*i).ok(),
            _ => None,
        }
    }
    fn to_value(&self) -> Value {
        Value::Int(*self as i64)
    }
}

impl ParamType for bool {
    const KIND: Kind = Kind::Bool;
    fn from_value(v: &Value) -> Option<bool> {
        match v {
            Value::Bool(b) => Some(*b),
            _ => None,
        }
    }
    fn to_value(&self) -> Value {
        Value::Bool(*self)
    }
}

/// Implements [`ParamType`] for an enum whose variants are written as names.
#[macro_export]
macro_rules! choice_param {
    ($ty:ty { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $crate::params::ParamType for $ty {
            const KIND: $crate::params::Kind = $crate::params::Kind::Choice(&[$($name),+]);
            fn from_value(v: &$crate::params::Value) -> Option<Self> {
                match v {
                    $($crate::params::Value::Str(s) if s == $name => Some(<$ty>::$variant),)+
                    _ => None,
                }
            }
            fn to_value(&self) -> $crate::params::Value {
                $crate::params::Value::Str(
                    match self {
                        $(<$ty>::$variant => $name,)+
                    }
                    .to_string(),
                )
            }
        }
    };
}

choice_param!(Algorithm { Auto => "auto", LevenbergMarquardt => "lm", GaussNewton => "gn" });
choice_param!(SwitchFunction { Linear => "linear", Sigmoid => "sigmoid" });

/// Declares a method's typed parameters: a struct with public fields, `Default` (from the
/// documented defaults), `docs()` (their [`ParamDoc`]s, in field order), `from_params` (checked,
/// from resolved [`Params`]) and `values()` (as a result records them).
///
/// ```
/// loopsieve::typed_params! {
///     /// My method's parameters.
///     pub struct MyParams {
///         /// Φ: the kernel's width.
///         phi: f64 = "1.0", unit "χ²", range loopsieve::params::Range::Positive,
///     }
/// }
/// assert_eq!(MyParams::default().phi, 1.0);
/// assert_eq!(MyParams::docs()[0].help, "Φ: the kernel's width.");
/// ```
#[macro_export]
macro_rules! typed_params {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $(
                #[doc = $help:literal]
                $field:ident : $ty:ty = $default:literal, unit $unit:literal, range $range:expr,
            )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq)]
        $vis struct $name {
            $(#[doc = $help] pub $field: $ty,)*
        }

        impl Default for $name {
            fn default() -> Self {
                $name {
                    $($field: $crate::params::parse_default::<$ty>(stringify!($field), $default),)*
                }
            }
        }

        impl $name {
            /// The documentation of every field, in order.
            pub fn docs() -> Vec<$crate::params::ParamDoc> {
                vec![$($crate::params::ParamDoc {
                    name: stringify!($field),
                    unit: $unit,
                    default: $default,
                    help: $help.trim_ascii_start(),
                    kind: <$ty as $crate::params::ParamType>::KIND,
                    range: $range,
                },)*]
            }

            /// The fields from resolved parameters, each checked against its range.
            pub fn from_params(p: &$crate::params::Params) -> $crate::Result<Self> {
                Ok($name {
                    $($field: p.typed::<$ty>(stringify!($field), $range)?,)*
                })
            }

            /// `(name, value)` of every field, in order.
            pub fn values(&self) -> Vec<(&'static str, $crate::params::Value)> {
                vec![$((stringify!($field), $crate::params::ParamType::to_value(&self.$field)),)*]
            }
        }
    };
}

/// A documented default, parsed as the parameter's type (a bad default is a bug: the registry
/// test parses every one).
pub fn parse_default<T: ParamType>(name: &str, text: &str) -> T {
    let doc = ParamDoc {
        name: "",
        unit: "",
        default: "",
        help: "",
        kind: T::KIND,
        range: Range::Any,
    };
    convert(&doc, &Value::Str(text.to_string()))
        .ok()
        .and_then(|v| T::from_value(&v))
        .unwrap_or_else(|| panic!("the documented default {text:?} of {name} is not a valid value"))
}

crate::typed_params! {
    /// The solver settings every method shares (the parameters of `l2`).
    pub struct SolverParams {
        /// auto: Gauss–Newton, falling back to Levenberg–Marquardt when a step fails or raises the cost after the grace iterations; lm: Levenberg–Marquardt; gn: undamped Gauss–Newton
        solver: Algorithm = "auto", unit "auto | lm | gn", range Range::Any,
        /// most linearisations
        max_iterations: usize = "100", unit "count", range Range::Any,
        /// stop when an accepted step lowers the χ² cost by less than this fraction
        relative_cost_tolerance: f64 = "1e-10", unit "fraction", range Range::Any,
        /// stop when the largest step component is below this
        step_tolerance: f64 = "1e-10", unit "m, rad (∞-norm)", range Range::Any,
        /// initial LM damping
        initial_lambda: f64 = "1e-5", unit "1 (relative to diag H)", range Range::Any,
        /// run exactly max_iterations iterations (e.g. the CPS paper's 30 GN iterations)
        fixed_iterations: bool = "false", unit "bool", range Range::Any,
        /// solver auto: consecutive Gauss–Newton steps without a new lowest cost (rises included) after which Levenberg–Marquardt takes over from the best state
        gn_grace_iterations: usize = "10", unit "count", range Range::Any,
        /// solver auto: Gauss–Newton steps in a row that each nearly reverse the one before (cosine < −0.9, length within 2×: a cycle between two states) after which Levenberg–Marquardt takes over from the best state; 0: never
        gn_cycle_steps: usize = "3", unit "count", range Range::Any,
        /// loop closures whose scale (weight, DCS scale², switch²) is ≤ 1e-6 at a linearisation leave the factor's structure; their couplings still enter every step (conjugate gradients) and one whose scale rises comes back: the same fixed point, faster with many outliers (docs/methods.md)
        prune: bool = "true", unit "bool", range Range::Any,
        /// chord method near the optimum: after a Gauss–Newton step that lowered the cost by at most this fraction and was a tenth of the one before or less, the next steps reuse the last factorisation while they keep lowering it by at most this fraction, tenfold less and shorter each time (same optimum and stop tests; no scalar variables, unchanged weights); 0: factorise every iteration
        reuse_factorization: f64 = "1e-6", unit "fraction", range Range::NonNegative,
    }
}

impl SolverParams {
    /// The solver's options.
    pub fn options(&self) -> Options {
        Options {
            algorithm: self.solver,
            max_iterations: self.max_iterations,
            relative_cost_tolerance: self.relative_cost_tolerance,
            step_tolerance: self.step_tolerance,
            initial_lambda: self.initial_lambda,
            fixed_iterations: self.fixed_iterations,
            gn_grace_iterations: self.gn_grace_iterations,
            gn_cycle_steps: self.gn_cycle_steps,
            stop_after: 0,
            prune: self.prune.then(Prune::default),
            reuse_factorization: self.reuse_factorization,
        }
    }
}

/// Parameters every method shares: the solver's.
pub fn solver_params() -> Vec<ParamDoc> {
    SolverParams::docs()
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

/// Converts `v` to the documented kind of `p` (strings are parsed, as from a command line).
fn convert(p: &ParamDoc, v: &Value) -> Result<Value> {
    let bad = |what: &str| Error::Parameter(format!("parameter {}: expected {what}, got {v}", p.name));
    let choices = |names: &[&str]| format!("one of {}", names.join(" | "));
    Ok(match (p.kind, v) {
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
        (Kind::Choice(names), Value::Str(s)) => {
            let s = s.to_ascii_lowercase();
            if !names.contains(&s.as_str()) {
                return Err(bad(&choices(names)));
            }
            Value::Str(s)
        }
        (Kind::Float, _) => return Err(bad("a number")),
        (Kind::Choice(names), _) => return Err(bad(&choices(names))),
        (Kind::Bool, _) => return Err(bad("true or false")),
    })
}

/// Parameter `name`'s value `v` (already of its kind) within `range`.
fn check_range(method: &str, name: &str, range: Range, v: &Value) -> Result<()> {
    let x = match v {
        Value::Float(x) => *x,
        Value::Int(i) => *i as f64,
        _ => return Ok(()),
    };
    if range.contains(x) {
        return Ok(());
    }
    Err(Error::Parameter(format!(
        "parameter {name} of {method} must be {}, got {x}",
        range.describe()
    )))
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
            check_range(method, p.name, p.range, &v)?;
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

    /// Parameter `name` as a `T`, checked against `range`.
    pub fn typed<T: ParamType>(&self, name: &str, range: Range) -> Result<T> {
        let v = self.get(name)?;
        check_range(self.method, name, range, v)?;
        T::from_value(v)
            .ok_or_else(|| Error::Parameter(format!("parameter {name}: {v} is not a {:?} value", T::KIND)))
    }

    /// The solver settings every method shares.
    pub fn solver_options(&self) -> Result<Options> {
        Ok(SolverParams::from_params(self)?.options())
    }
}
