//! The order of rows and columns: variants by method, then ablation; tasks by the task list.
//!
//! The method and ablation order is the configs directory's ([`Order::from_configs`]: by
//! `[method] rank` / `[ablation] rank`, then by name), so a new method's config places it;
//! without configs ([`Order::default`]) variants sort by name.

use crate::config::{Experiment, TASKS};

/// Table order of methods and ablations.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Order {
    methods: Vec<String>,
    ablations: Vec<String>,
}

impl Order {
    /// The order of the configs under `exp` ([`Experiment::methods`], [`Experiment::ablations`]).
    pub fn from_configs(exp: &Experiment) -> crate::Result<Self> {
        Ok(Order {
            methods: exp.methods()?,
            ablations: exp.ablations()?,
        })
    }

    /// Place of method `name` in table order; methods not in the list come after all listed
    /// ones.
    pub fn method_rank(&self, name: &str) -> usize {
        rank(&self.methods, name)
    }

    /// Place of ablation `name` in table order; ablations not in the list come after all listed
    /// ones.
    pub fn ablation_rank(&self, name: &str) -> usize {
        rank(&self.ablations, name)
    }

    /// Sort key of a variant (`method` or `method+ablation`): the method's rank, the plain
    /// method before its ablations, then the name.
    pub fn variant(&self, v: &str) -> (usize, String) {
        let (m, a) = match v.split_once('+') {
            Some((m, a)) => (m, Some(a)),
            None => (v, None),
        };
        let ai = a.map_or(0, |a| 1 + self.ablation_rank(a));
        (self.method_rank(m) * 1000 + ai, v.to_string())
    }
}

fn rank(list: &[String], name: &str) -> usize {
    list.iter().position(|x| x == name).unwrap_or(list.len())
}

/// Sort key of a task: its place in the task list (unknown tasks last), then the name.
pub fn task_order(t: &str) -> (usize, String) {
    (
        TASKS.iter().position(|x| *x == t).unwrap_or(99),
        t.to_string(),
    )
}
