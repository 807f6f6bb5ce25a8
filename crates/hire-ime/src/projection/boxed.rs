//! Box clamping: the projector of the `cartesian` (no-manifold) ablation.

use super::{exact_projection, remember, Tick};
use hire_core::{ImeCommand, Projection, ProjectionTick, Projector};

/// Per-axis clamping instead of the QP: ρ into its range and rate window, each δ⊥ component
/// into the manifold's `±max_delta_perp` (a displacement bound of the cartesian chart, so
/// `Limits::max_delta_perp`, a bound on *corrections*, does not apply), each wrench axis into
/// its bound, unselected axes to zero (and, if a manifold declares a friction cone, the force
/// projected exactly onto the cone ∩ box, [`super::friction_box`]). This is the exact
/// projection onto those constraints; a feasible raw command comes back unchanged. Never
/// fails.
#[derive(Debug, Clone, Default)]
pub struct BoxProjector {
    last: Option<ImeCommand>,
}

impl BoxProjector {
    /// A projector with no previous command.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Projector for BoxProjector {
    fn project_tick(&mut self, raw: &ImeCommand, tick: &ProjectionTick<'_>) -> Projection {
        let Tick {
            c, x, mut bounds, ..
        } = Tick::new(self.last.as_ref(), raw, tick);
        // Cartesian δ⊥ is a displacement from the entry pose, not a transverse correction:
        // only the manifold's own box applies (the twist caps bound how fast it is reached).
        bounds.r_max = if c.max_delta_perp.is_finite() {
            c.max_delta_perp.max(0.0)
        } else {
            0.0
        };
        remember(
            &mut self.last,
            exact_projection(&x, &bounds, &c, true),
            false,
        )
    }

    fn begin(&mut self, start: &ImeCommand) {
        let mut s = start.clone();
        if !s.rho.is_finite() {
            s.rho = 0.0;
        }
        s.delta_perp
            .iter_mut()
            .filter(|d| !d.is_finite())
            .for_each(|d| *d = 0.0);
        s.w_ref
            .iter_mut()
            .filter(|w| !w.is_finite())
            .for_each(|w| *w = 0.0);
        self.last = Some(s);
    }

    fn failures(&self) -> u64 {
        0
    }
}
