//! Planners by name, as the sweep and the CLI select them.

use super::context::{PlannerContext, PlannerError, PlannerOptions};
use super::ns::NS;
use super::pas::PAS;
use super::{Planner, MPCFORMER, MPCFORMER_PHYSICS};

/// A planner's builder: its file's `build` function.
type Builder = fn(&PlannerContext, &PlannerOptions) -> Result<Box<dyn Planner>, PlannerError>;

/// Every planner this build knows: a new planner is its file plus one line here.
const PLANNERS: [(&str, Builder); 4] = [
    (PAS, super::pas::build),
    (NS, super::ns::build),
    (MPCFORMER_PHYSICS, super::mpcformer::build_physics),
    (MPCFORMER, super::mpcformer::build_learned),
];

/// Every planner name this build knows, in the registry's order.
pub fn planner_names() -> Vec<&'static str> {
    PLANNERS.iter().map(|(n, _)| *n).collect()
}

fn unknown(name: &str) -> PlannerError {
    PlannerError::Unknown { name: name.to_string(), known: planner_names().join(", ") }
}

/// Checks names before any work starts.
pub(crate) fn check_names(names: &[String]) -> Result<(), PlannerError> {
    match names.iter().find(|n| !PLANNERS.iter().any(|(known, _)| known == n)) {
        Some(n) => Err(unknown(n)),
        None => Ok(()),
    }
}

/// Builds the planner called `name` for the scenario of `ctx` with the user's `opts`.
pub fn build(name: &str, ctx: &PlannerContext, opts: &PlannerOptions) -> Result<Box<dyn Planner>, PlannerError> {
    let (_, builder) = PLANNERS.iter().find(|(n, _)| *n == name).ok_or_else(|| unknown(name))?;
    builder(ctx, opts)
}
