//! Making an executor's raw command feasible: the projection QP (docs/architecture.md#projection).
//!
//! Given the raw `U_nn = (ρ, δ⊥, W, S)` and the previous command, find the closest
//! `x = (ρ, δ⊥, W)` in the weighted norm ‖x − x_nn‖_Q subject to
//! - `ρ_min ≤ ρ ≤ ρ_max`, `|ρ − ρ_prev| ≤ ρ̇_max Δt`, and on monotone manifolds
//!   `ρ ≥ min(ρ_prev, ρ_meas)`, with `ρ_meas` the chart of the measured pose (`ρ ≥ ρ_prev`
//!   without one): the target never moves back behind the tool, but a lead can be taken back;
//! - `‖δ⊥‖₂ ≤ r_max` (second-order cone);
//! - `|W_i| ≤ W_max,i` (box) and `W_i = 0` where `S_i = 0` (zero cone);
//! - on surfaces `‖(W_t1, W_t2)‖ ≤ μ W_n` (second-order cone).
//!
//! Rates and bounds are the tighter of the manifold's [`ManifoldConstraints`] and the
//! [`Limits`]. [`QpProjector`] solves this with Clarabel; [`BoxProjector`] is the clamp used by
//! the `cartesian` ablation. [`projector_for`] picks the right one for a manifold.
//!
//! # How it works
//! 1. [`sanitize`]: NaN entries are replaced by the previous safe command's value, ±∞ by a
//!    large finite value of the same sign; a δ⊥ of the wrong length is truncated or padded.
//! 2. The bounds of this tick are computed ([`TickBounds`]).
//! 3. The exact projection is computed block by block ([`exact_projection`]; the force under a
//!    friction cone by [`friction_box`]), so every output satisfies every constraint to
//!    rounding and a feasible input comes back unchanged. [`QpProjector`] also solves the QP
//!    with Clarabel, normalized per block, and accepts the tick when the solver reports success
//!    and agrees with the exact projection (relative to each block's scale).
//! 4. A failed or disagreeing solve returns the *fallback*, the previous command projected onto
//!    this tick's bounds (feasible for this tick), and counts it.
//!
//! ```
//! use hire_core::{ImeCommand, InteractionManifold, Limits, Projector, chart_command};
//! use hire_ime::manifolds::{Rotation, RotationParams, Turn};
//! use hire_ime::projection::{QpConfig, QpProjector};
//! use nalgebra::{DVector, Isometry3, Vector3, Vector6};
//! let entry = Isometry3::translation(0.05, 0.0, 0.0);
//! let m = Rotation::new(Vector3::zeros(), Vector3::z(), Turn::Ccw, &entry, &RotationParams::default()).unwrap();
//! let mut qp = QpProjector::new(QpConfig::default());
//! qp.begin(&chart_command(&m, &entry));
//! let raw = ImeCommand { rho: -1.0, delta_perp: DVector::from_element(1, f64::NAN),
//!                        w_ref: Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0),
//!                        s: [false, false, true, false, false, false] };
//! let out = qp.project(&raw, &m, &Limits::default(), None, 0.02);
//! assert!(!out.fell_back);
//! assert!(out.command.rho >= 0.0);               // monotone: never below the previous ρ
//! assert!((out.command.w_ref[2] - 3.0).abs() < 1e-6 && out.command.w_ref[0] == 0.0);
//! ```

mod boxed;
mod exact;
mod qp;

pub use boxed::BoxProjector;
pub use exact::{disc_box, exact_projection, friction_box};
pub use qp::{QpConfig, QpProjector, QpStats, MAX_DISAGREEMENT};

// `ManifoldProjector` (below) dispatches per tick on the manifold's `projection()`.

use hire_core::{
    ImeCommand, InteractionManifold, Limits, ManifoldConstraints, Pose, Projection, ProjectionKind,
    ProjectionTick, Projector,
};
use nalgebra::{DVector, Vector6};

/// Magnitude that replaces ±∞ in raw commands (SI units).
pub const INF_REPLACEMENT: f64 = 1e12;

/// The bounds of one projection tick.
#[derive(Debug, Clone, PartialEq)]
pub struct TickBounds {
    /// Lowest allowed ρ this tick.
    pub rho_lo: f64,
    /// Highest allowed ρ this tick.
    pub rho_hi: f64,
    /// Largest ‖δ⊥‖ (m); 0 when the limits allow none.
    pub r_max: f64,
    /// Per-axis wrench bound; 0 for axes that must carry zero wrench (unselected, or a limit
    /// that is not a positive number).
    pub w_max: Vector6<f64>,
}

impl TickBounds {
    /// Bounds for moving on from `prev` in `dt` seconds.
    ///
    /// The previous ρ is first clamped into `[ρ_min, ρ_max]`, so the interval is never empty.
    /// On a monotone manifold ρ may not fall below `min(ρ_prev, ρ_measured)`: a target ahead
    /// of the measured ρ may be taken back toward it (at the rate bound), never behind it, and
    /// never below the previous target while the measurement is ahead of it. Without a finite
    /// `measured_rho` the floor is `ρ_prev`.
    pub fn new(
        c: &ManifoldConstraints,
        limits: &Limits,
        prev_rho: f64,
        measured_rho: Option<f64>,
        s: &[bool; 6],
        dt: f64,
    ) -> Self {
        let pos = |x: f64| if x.is_finite() && x > 0.0 { x } else { 0.0 };
        let dt = pos(dt);
        let rate = pos(c.max_rho_rate).min(pos(limits.max_rho_rate));
        let (lo_r, hi_r) = if c.rho_min <= c.rho_max {
            (c.rho_min, c.rho_max)
        } else {
            (c.rho_max, c.rho_min)
        };
        let prev = if prev_rho.is_finite() {
            prev_rho.clamp(lo_r, hi_r)
        } else {
            lo_r
        };
        let mut lo = (prev - rate * dt).max(lo_r);
        if c.monotone {
            let floor = match measured_rho {
                Some(m) if m.is_finite() => prev.min(m),
                _ => prev,
            };
            lo = lo.max(floor);
        }
        let hi = (prev + rate * dt).min(hi_r);
        let mut w_max = Vector6::zeros();
        for i in 0..6 {
            w_max[i] = if s[i] { pos(limits.max_wrench[i]) } else { 0.0 };
        }
        TickBounds {
            rho_lo: lo.min(hi),
            rho_hi: hi,
            r_max: pos(c.max_delta_perp).min(pos(limits.max_delta_perp)),
            w_max,
        }
    }
}

fn clean(x: f64, fallback: f64) -> f64 {
    if x.is_nan() {
        if fallback.is_finite() {
            fallback
        } else {
            0.0
        }
    } else if x.is_infinite() {
        INF_REPLACEMENT.copysign(x)
    } else {
        x
    }
}

/// Replace non-finite entries of a raw command (NaN → the previous safe value, ±∞ → ±1e12) and
/// fit δ⊥ to `dim` entries (extra entries dropped, missing ones taken from `prev` or 0).
pub fn sanitize(raw: &ImeCommand, prev: &ImeCommand, dim: usize) -> ImeCommand {
    let prev_d = |i: usize| prev.delta_perp.get(i).copied().unwrap_or(0.0);
    let delta_perp = DVector::from_fn(dim, |i, _| match raw.delta_perp.get(i) {
        Some(&x) => clean(x, prev_d(i)),
        None => prev_d(i),
    });
    let mut w_ref = Vector6::zeros();
    for i in 0..6 {
        w_ref[i] = clean(raw.w_ref[i], prev.w_ref[i]);
    }
    ImeCommand {
        rho: clean(raw.rho, prev.rho),
        delta_perp,
        w_ref,
        s: raw.s,
    }
}

/// Clamp a command onto the tick's constraints (a feasibility repair, not the projection):
/// ρ into its interval, δ⊥ radially into the ball (or per component into the box when
/// `boxed`), each wrench axis into its bound, then the tangential force scaled into the
/// friction cone. The projection itself is [`exact_projection`].
pub fn polish(cmd: &mut ImeCommand, b: &TickBounds, c: &ManifoldConstraints, boxed: bool) {
    cmd.rho = cmd.rho.clamp(b.rho_lo, b.rho_hi);
    if boxed {
        for d in cmd.delta_perp.iter_mut() {
            *d = d.clamp(-b.r_max, b.r_max);
        }
    } else {
        let n = cmd.delta_perp.norm();
        if n > b.r_max {
            if n.is_finite() && n > 0.0 {
                cmd.delta_perp *= b.r_max / n;
            } else {
                cmd.delta_perp.fill(0.0);
            }
        }
    }
    for i in 0..6 {
        cmd.w_ref[i] = cmd.w_ref[i].clamp(-b.w_max[i], b.w_max[i]);
    }
    if let Some(f) = &c.friction {
        let n = f.normal_axis;
        let [a, t] = f.tangential_axes;
        if cmd.w_ref[n] < 0.0 {
            cmd.w_ref[n] = 0.0;
        }
        let wt = cmd.w_ref[a].hypot(cmd.w_ref[t]);
        let cap = f.mu.max(0.0) * cmd.w_ref[n];
        if wt > cap {
            let k = if wt > 0.0 { cap / wt } else { 0.0 };
            cmd.w_ref[a] *= k;
            cmd.w_ref[t] *= k;
        }
    }
}

/// Whether `cmd` satisfies every constraint of this tick, with absolute slack `tol` (used by
/// tests and debug checks).
pub fn satisfies(
    cmd: &ImeCommand,
    b: &TickBounds,
    c: &ManifoldConstraints,
    boxed: bool,
    tol: f64,
) -> bool {
    let finite = cmd.rho.is_finite()
        && cmd.delta_perp.iter().all(|x| x.is_finite())
        && cmd.w_ref.iter().all(|x| x.is_finite());
    let rho_ok = cmd.rho >= b.rho_lo - tol && cmd.rho <= b.rho_hi + tol;
    let d_ok = if boxed {
        cmd.delta_perp.iter().all(|d| d.abs() <= b.r_max + tol)
    } else {
        cmd.delta_perp.norm() <= b.r_max + tol
    };
    let w_ok =
        (0..6).all(|i| cmd.w_ref[i].abs() <= b.w_max[i] + tol && (cmd.s[i] || cmd.w_ref[i] == 0.0));
    let f_ok = c.friction.as_ref().is_none_or(|f| {
        let [a, t] = f.tangential_axes;
        cmd.w_ref[a].hypot(cmd.w_ref[t]) <= f.mu * cmd.w_ref[f.normal_axis] + tol
    });
    finite && rho_ok && d_ok && w_ok && f_ok
}

/// The projector a manifold asks for ([`InteractionManifold::projection`]): [`BoxProjector`]
/// for box-only charts (`cartesian`, the no-manifold ablation), [`QpProjector`] with `config`
/// for every other manifold.
pub fn projector_for(manifold: &dyn InteractionManifold, config: &QpConfig) -> Box<dyn Projector> {
    match manifold.projection() {
        ProjectionKind::Box => Box::new(BoxProjector::new()),
        ProjectionKind::Qp => Box::new(QpProjector::new(config.clone())),
    }
}

/// A projector for an executor whose manifold is only known at each contact onset: each tick
/// goes to the projector the tick's manifold asks for ([`InteractionManifold::projection`]), or
/// always to the [`BoxProjector`] when built with [`ManifoldProjector::boxed`] (the
/// `box-clamp` setting).
pub struct ManifoldProjector {
    qp: QpProjector,
    boxed: BoxProjector,
    force_box: bool,
}

impl ManifoldProjector {
    /// Per-manifold dispatch, the QP with `config`.
    pub fn new(config: QpConfig) -> Self {
        ManifoldProjector {
            qp: QpProjector::new(config),
            boxed: BoxProjector::new(),
            force_box: false,
        }
    }

    /// Box clamps on every manifold.
    pub fn boxed() -> Self {
        ManifoldProjector {
            force_box: true,
            ..Self::new(QpConfig::default())
        }
    }
}

impl Projector for ManifoldProjector {
    fn project_tick(&mut self, raw: &ImeCommand, tick: &ProjectionTick<'_>) -> Projection {
        if self.force_box || tick.manifold.projection() == ProjectionKind::Box {
            self.boxed.project_tick(raw, tick)
        } else {
            self.qp.project_tick(raw, tick)
        }
    }

    fn begin(&mut self, start: &ImeCommand) {
        self.qp.begin(start);
        self.boxed.begin(start);
    }

    fn failures(&self) -> u64 {
        self.qp.failures() + self.boxed.failures()
    }
}

/// What every projector starts a tick from: the manifold's constraints and transverse
/// dimension, the previous command ([`previous_or_initial`]), the sanitized raw command and
/// the tick's bounds (with the measured pose's ρ as the monotone floor's fallback).
pub(crate) struct Tick {
    pub c: ManifoldConstraints,
    pub dim: usize,
    pub prev: ImeCommand,
    pub x: ImeCommand,
    pub bounds: TickBounds,
}

impl Tick {
    pub(crate) fn new(
        last: Option<&ImeCommand>,
        raw: &ImeCommand,
        tick: &ProjectionTick<'_>,
    ) -> Tick {
        let c = tick.manifold.constraints();
        let dim = tick.manifold.transverse_dim();
        let prev = previous_or_initial(last, &c, dim);
        let x = sanitize(raw, &prev, dim);
        let bounds = TickBounds::new(
            &c,
            tick.limits,
            prev.rho,
            measured_rho(tick.manifold, tick.measured),
            &x.s,
            tick.dt,
        );
        Tick {
            c,
            dim,
            prev,
            x,
            bounds,
        }
    }
}

/// A tick's projection `command`, kept in `last` as the projector's previous command.
pub(crate) fn remember(
    last: &mut Option<ImeCommand>,
    command: ImeCommand,
    fell_back: bool,
) -> Projection {
    *last = Some(command.clone());
    Projection { command, fell_back }
}

/// The chart ρ of a measured pose, where there is one and it is finite.
pub(crate) fn measured_rho(
    manifold: &dyn InteractionManifold,
    measured: Option<&Pose>,
) -> Option<f64> {
    measured
        .map(|p| manifold.chart(p).0)
        .filter(|r| r.is_finite())
}

/// The previous command of a projector if it fits this manifold's transverse dimension, else
/// [`initial_command`].
pub(crate) fn previous_or_initial(
    last: Option<&ImeCommand>,
    c: &ManifoldConstraints,
    dim: usize,
) -> ImeCommand {
    match last {
        Some(p) if p.delta_perp.len() == dim => p.clone(),
        _ => initial_command(c, dim),
    }
}

/// The command to fall back to before any interval started: ρ at the nearest bound to 0,
/// no correction, no wrench.
pub(crate) fn initial_command(c: &ManifoldConstraints, dim: usize) -> ImeCommand {
    let lo = c.rho_min.min(c.rho_max);
    let hi = c.rho_min.max(c.rho_max);
    ImeCommand {
        rho: if lo.is_finite() && hi.is_finite() {
            0.0f64.clamp(lo, hi)
        } else {
            0.0
        },
        delta_perp: DVector::zeros(dim),
        w_ref: Vector6::zeros(),
        s: [false; 6],
    }
}
