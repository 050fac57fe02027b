//! The registry's documentation types: every method's name, summary, reference, verdict rule and
//! parameters (unit, default, meaning), as `loopsieve methods` prints them.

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

/// Every registered method, in the order `loopsieve methods` lists them.
pub fn registry() -> Vec<MethodDoc> {
    let mut out = vec![super::l2::doc()];
    out.extend(super::mestimator::docs());
    out.push(super::maxmix::doc());
    out.push(super::gnc::doc());
    out.push(super::dcs::doc());
    out.push(super::switchable::doc());
    // PCM and PCM + an inner method (pcm+gnc when gnc is registered): crates/loopsieve/src/pcm.rs
    let pcm = crate::pcm::method_docs(&out);
    out.extend(pcm);
    out.extend(crate::cps::method_docs());
    out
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

/// The registry entry of `name`.
pub fn describe(name: &str) -> Result<MethodDoc> {
    let all = registry();
    let names: Vec<&str> = all.iter().map(|m| m.name).collect();
    let names = names.join(", ");
    all.into_iter()
        .find(|m| m.name == name)
        .ok_or_else(|| Error::Parameter(format!("unknown method {name:?}; available: {names}")))
}
