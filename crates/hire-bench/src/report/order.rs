//! The order of rows and columns: variants by method, then ablation; tasks by the task list.
//!
//! [`method_rank`] and [`ablation_rank`] are the only places the report reads the method and
//! ablation lists, so where those lists come from can change in one place.

use crate::config::{ABLATIONS, METHODS, TASKS};

/// Place of method `name` in table order; methods not in the list come after all listed ones.
pub fn method_rank(name: &str) -> usize {
    METHODS
        .iter()
        .position(|x| *x == name)
        .unwrap_or(METHODS.len())
}

/// Place of ablation `name` in table order; ablations not in the list come after all listed
/// ones.
pub fn ablation_rank(name: &str) -> usize {
    ABLATIONS
        .iter()
        .position(|x| *x == name)
        .unwrap_or(ABLATIONS.len())
}

/// Sort key of a variant (`method` or `method+ablation`): the method's rank, the plain method
/// before its ablations, then the name.
pub fn variant_order(v: &str) -> (usize, String) {
    let (m, a) = match v.split_once('+') {
        Some((m, a)) => (m, Some(a)),
        None => (v, None),
    };
    let ai = a.map_or(0, |a| 1 + ablation_rank(a));
    (method_rank(m) * 100 + ai, v.to_string())
}

/// Sort key of a task: its place in the task list (unknown tasks last), then the name.
pub fn task_order(t: &str) -> (usize, String) {
    (
        TASKS.iter().position(|x| *x == t).unwrap_or(99),
        t.to_string(),
    )
}
