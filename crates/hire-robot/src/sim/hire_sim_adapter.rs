//! The [`SimWorld`] adapter for hire-sim (feature `sim`): [`hire_sim::Sim`] is a world of one
//! task episode, stepped at 1 ms, with its emulated motion–force arm, 100 Hz F/T sensor,
//! ray-cast cameras and stage detectors.
//!
//! ```no_run
//! use hire_robot::sim::hire_sim_adapter::hire_sim_backend;
//! use hire_sim::{SimConfig, TaskKind};
//! let backend = hire_sim_backend(TaskKind::Latch, 7, SimConfig::default()).unwrap();
//! // hire_robot::run_episode(&mut policy, &mut backend, &cfg, 7)
//! # let _ = backend;
//! ```

use super::{SimBackend, SimWorld};
use crate::backend::TaskStatus;
use crate::{Error, Result};
use hire_core::{BackendCommand, Image, RobotState, WrenchSample};
use hire_sim::{Sim, SimConfig, TaskKind, View};

fn view_of(name: &str) -> Option<View> {
    match name {
        "global" => Some(View::Global),
        "wrist" => Some(View::Wrist),
        _ => None,
    }
}

impl SimWorld for Sim {
    fn name(&self) -> &str {
        self.task().name()
    }
    fn reset(&mut self, seed: u64) -> Result<RobotState> {
        Sim::reset(self, seed)
            .map_err(|e| Error::backend(format!("sim:{}", self.task().name()), e.to_string()))?;
        Ok(Sim::robot_state(self))
    }
    fn dt(&self) -> f64 {
        Sim::dt(self)
    }
    fn step(&mut self, cmd: &BackendCommand) -> Result<()> {
        Sim::step(self, cmd);
        Ok(())
    }
    fn robot_state(&self) -> RobotState {
        Sim::robot_state(self)
    }
    fn poll_wrench(&mut self) -> Option<WrenchSample> {
        Sim::poll_wrench(self)
    }
    /// Only the task's own views render (the connector task has no global view).
    fn render(&mut self, view: &str) -> Result<Option<Image>> {
        Ok(view_of(view)
            .filter(|v| self.views().contains(v))
            .map(|v| Sim::render(self, v)))
    }
    fn instruction(&self) -> String {
        Sim::instruction(self)
    }
    fn task_status(&self) -> TaskStatus {
        let stages = self.stage_outcomes();
        let done = self.done();
        let success = done.then(|| self.failure().is_none() && stages.iter().all(|s| s.success));
        TaskStatus {
            stages,
            done,
            success,
            metrics: self.metrics(),
        }
    }
    fn decision_point(&self) -> Option<hire_core::dataset::DecisionPoint> {
        Sim::decision_point(self)
    }
}

/// A simulated-time backend over a hire-sim episode of `task`, with the task's own limits.
pub fn hire_sim_backend(task: TaskKind, seed: u64, config: SimConfig) -> Result<SimBackend<Sim>> {
    let sim = Sim::new(task, seed, config)
        .map_err(|e| Error::backend(format!("sim:{}", task.name()), e.to_string()))?;
    let limits = sim.limits();
    Ok(SimBackend::new(sim, limits))
}
