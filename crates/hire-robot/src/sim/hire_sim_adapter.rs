//! The [`super::SimWorld`] adapter for hire-sim (feature `sim`).
//!
//! hire-sim has not published its world API yet; until it does, this module is empty and
//! [`super::double::SpringWall`] is the only [`super::SimWorld`]. The adapter will wrap
//! hire-sim's task world: `reset(seed)` → rebuild the scene, `step(&BackendCommand)` → one
//! 1 ms physics step of its motion–force arm emulation, `poll_wrench()` → its 100 Hz F/T
//! sensor, `render(view)` → its ray-cast cameras, `task_status()` → its stage detectors.
