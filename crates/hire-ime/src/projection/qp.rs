//! The Clarabel projection QP.

use super::exact::{effective_mu, exact_projection, friction_axes, safe_norm};
use super::{remember, Tick, TickBounds};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use hire_core::{ImeCommand, Limits, ManifoldConstraints, Projection, ProjectionTick, Projector};
use serde::{Deserialize, Serialize};

/// Weights of the Q-norm and solver settings of [`QpProjector`].
///
/// The constraints couple variables only within δ⊥ (the disc) and within the force (the
/// friction cone), the weights are isotropic inside those groups, and no constraint couples
/// two groups, so the weights do not change the projection: it is the Euclidean projection of
/// each block onto its own set. They define the Q-norm of the design (1 cm, 1 mm, 1 N,
/// 0.1 N·m by default) and are kept for configs; the solver sees each block normalized by its
/// own magnitude instead (see [`QpProjector`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpConfig {
    /// Weight of ρ (1/m² or 1/rad²).
    pub w_rho: f64,
    /// Weight of each δ⊥ component (1/m²).
    pub w_perp: f64,
    /// Weight of each force component (1/N²).
    pub w_force: f64,
    /// Weight of each moment component (1/(N·m)²).
    pub w_moment: f64,
    /// Clarabel gap and feasibility tolerance (1e-6 with iterative refinement off, for the p99 < 50 µs target of docs/architecture.md#performance; `cargo bench -p hire-ime --bench projection` measures it).
    pub tol: f64,
    /// Clarabel iteration cap.
    pub max_iter: u32,
}

impl Default for QpConfig {
    fn default() -> Self {
        QpConfig {
            w_rho: 1e4,
            w_perp: 1e6,
            w_force: 1.0,
            w_moment: 100.0,
            tol: 1e-6,
            max_iter: 50,
        }
    }
}

/// Largest disagreement between an accepted solve and the exact projection, in units of each
/// block's normalization (the larger of its bound and its raw magnitude). At `tol` = 1e-6 the
/// solver's error on the normalized problem is ≈ √(2·tol·(1 + objective)) ≲ 3e-3 (and ≲ 2e-2
/// for `AlmostSolved`), so a larger gap means a wrong solution, never round-off.
pub const MAX_DISAGREEMENT: f64 = 0.05;
/// Smallest normalized bound handed to the solver (an interior-point method needs an interior;
/// the exact projection keeps the true bound).
const MIN_SCALED_BOUND: f64 = 1e-7;

/// Counters of a [`QpProjector`] since construction.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct QpStats {
    /// Projections attempted.
    pub solves: u64,
    /// Solves the solver did not report as `Solved`/`AlmostSolved` (or could not set up, or
    /// returned non-finite numbers).
    pub solver_failures: u64,
    /// Solves reported as solved whose solution disagreed with the exact projection by more
    /// than [`MAX_DISAGREEMENT`]: a bug in one of the two, never expected.
    pub rejected: u64,
    /// Ticks that returned the fallback (`solver_failures + rejected`).
    pub fallbacks: u64,
    /// Largest normalized disagreement of an accepted solve with the exact projection.
    pub max_gap: f64,
}

/// What fixes the structure of the QP (the cache key within one manifold signature).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Structure {
    /// Bit i set: wrench axis i is fixed to zero (zero cone).
    zero_mask: u8,
    /// Whether the friction second-order cone is present.
    friction: bool,
}

/// What a manifold contributes to the structure and values of A.
#[derive(Debug, Clone, PartialEq)]
struct Signature {
    dim: usize,
    /// μ and the axes `(a, b, n)` of a valid friction cone.
    friction: Option<(f64, usize, usize, usize)>,
}

struct Cached {
    structure: Structure,
    solver: DefaultSolver<f64>,
    /// Number of constraint rows.
    rows: usize,
}

/// The per-tick normalization `y = (x − center) / scale` of the variables `x = (ρ, δ⊥, W)`.
///
/// Each block has one scale, the larger of its bound and its raw magnitude (ρ is centred on
/// its interval first): ρ; δ⊥; the force under a friction cone (one scale for the three
/// axes, so the cone is unchanged); every other wrench axis. The blocks are separable, so
/// scaling them differently leaves the projection unchanged, and the solver sees raw values
/// and bounds of magnitude ≤ 1 with at least one of them 1, whatever their physical size.
struct Normalization {
    rho_center: f64,
    scale: Vec<f64>,
}

impl Normalization {
    fn new(x: &ImeCommand, b: &TickBounds, sig: &Signature, st: Structure) -> Self {
        let dim = sig.dim;
        let pick = |s: f64| if s > 0.0 && s.is_finite() { s } else { 1.0 };
        let rho_center = 0.5 * (b.rho_lo + b.rho_hi);
        let half = 0.5 * (b.rho_hi - b.rho_lo);
        let mut scale = Vec::with_capacity(dim + 7);
        scale.push(pick(half.max((x.rho - rho_center).abs())));
        let d = pick(b.r_max.max(safe_norm(x.delta_perp.iter())));
        scale.extend(std::iter::repeat_n(d, dim));
        for i in 0..6 {
            scale.push(pick(b.w_max[i].max(x.w_ref[i].abs())));
        }
        if let (true, Some((_, a, t, n))) = (st.friction, sig.friction) {
            let f = pick(
                [a, t, n]
                    .iter()
                    .fold(0.0f64, |m, &i| m.max(b.w_max[i]).max(x.w_ref[i].abs())),
            );
            for i in [a, t, n] {
                scale[dim + 1 + i] = f;
            }
        }
        Normalization { rho_center, scale }
    }

    /// The normalized variables of a command.
    fn apply(&self, x: &ImeCommand, out: &mut Vec<f64>) {
        out.clear();
        out.push((x.rho - self.rho_center) / self.scale[0]);
        out.extend(
            x.delta_perp
                .iter()
                .zip(&self.scale[1..])
                .map(|(d, s)| d / s),
        );
        let w0 = x.delta_perp.len() + 1;
        out.extend((0..6).map(|i| x.w_ref[i] / self.scale[w0 + i]));
    }
}

/// The IME projection QP (docs/architecture.md#projection), solved with Clarabel and refined to the exact
/// projection (see the module docs for the constraints).
///
/// # How it works
/// 1. The raw command is sanitized and this tick's bounds are computed (module docs).
/// 2. The exact projection is computed block by block ([`exact_projection`]): clamps, a radial
///    shrink and, for the force under a friction cone, a 1-D search with a closed-form
///    disc ∩ rectangle step. A feasible raw command is returned unchanged, bit for bit.
/// 3. Clarabel solves the same QP on the normalized variables (`y = (x − center) / scale`,
///    one scale per block, the larger of its bound and its raw magnitude; objective
///    `½‖y − y_nn‖²`, P = I). Nothing is clipped beforehand. One solver is set up per
///    *structure* (which wrench axes are zero, whether the friction cone is active) and reused
///    on later ticks: only `q` and `b` change, through `update_q`/`update_b` with presolve
///    off. Settings: tolerances `tol`, iterative refinement off, equilibration on.
/// 4. The solve is accepted when the solver reports `Solved` or `AlmostSolved` and its
///    solution is within [`MAX_DISAGREEMENT`] of the exact projection in normalized units (a
///    test relative to each block's scale, so large problems are judged like small ones);
///    the command is then the exact projection.
/// 5. Otherwise the tick *falls back*: the previous command (the hold command before any)
///    keeps its selection and is projected exactly onto this tick's bounds, with the wrench
///    bound of each axis the smaller of this tick's and the previous selection's, so the
///    fallback satisfies every constraint of this tick. Fallbacks are counted ([`QpStats`]).
pub struct QpProjector {
    config: QpConfig,
    signature: Option<Signature>,
    cache: Vec<Cached>,
    last: Option<ImeCommand>,
    stats: QpStats,
    iterations: u64,
    q: Vec<f64>,
    b: Vec<f64>,
    y: Vec<f64>,
    y_exact: Vec<f64>,
}

impl std::fmt::Debug for QpProjector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpProjector")
            .field("config", &self.config)
            .field("cached_structures", &self.cache.len())
            .field("stats", &self.stats)
            .finish()
    }
}

impl QpProjector {
    /// A projector with the given weights and settings (non-positive or non-finite weights are
    /// replaced by the defaults).
    pub fn new(config: QpConfig) -> Self {
        let d = QpConfig::default();
        let ok = |x: f64, dflt: f64| if x.is_finite() && x > 0.0 { x } else { dflt };
        let config = QpConfig {
            w_rho: ok(config.w_rho, d.w_rho),
            w_perp: ok(config.w_perp, d.w_perp),
            w_force: ok(config.w_force, d.w_force),
            w_moment: ok(config.w_moment, d.w_moment),
            tol: ok(config.tol, d.tol),
            max_iter: config.max_iter.max(1),
        };
        QpProjector {
            config,
            signature: None,
            cache: Vec::new(),
            last: None,
            stats: QpStats::default(),
            iterations: 0,
            q: Vec::new(),
            b: Vec::new(),
            y: Vec::new(),
            y_exact: Vec::new(),
        }
    }

    /// Solves attempted since construction.
    pub fn solves(&self) -> u64 {
        self.stats.solves
    }

    /// Ticks that returned the fallback since construction (the same as
    /// [`Projector::failures`]).
    pub fn fallbacks(&self) -> u64 {
        self.stats.fallbacks
    }

    /// All counters: solves, solver failures, rejected solves, fallbacks, largest gap.
    pub fn stats(&self) -> QpStats {
        self.stats
    }

    /// Interior-point iterations summed over all solves (telemetry: mean = this / solves).
    pub fn iterations(&self) -> u64 {
        self.iterations
    }

    /// How many distinct QP structures have solvers set up.
    pub fn cached_structures(&self) -> usize {
        self.cache.len()
    }

    /// The last safe (feasible) command, if any.
    pub fn last_safe(&self) -> Option<&ImeCommand> {
        self.last.as_ref()
    }

    fn settings(&self) -> DefaultSettings<f64> {
        let tol = self.config.tol;
        DefaultSettings {
            verbose: false,
            max_iter: self.config.max_iter,
            tol_gap_abs: tol,
            tol_gap_rel: tol,
            tol_feas: tol,
            tol_ktratio: tol,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            iterative_refinement_enable: false,
            ..DefaultSettings::default()
        }
    }

    /// Row layout for a structure: fills `b` for the bounds (normalized by `nz`) and, when
    /// `build`, returns A and the cones.
    fn layout(
        st: Structure,
        sig: &Signature,
        bounds: &TickBounds,
        nz: &Normalization,
        b: &mut Vec<f64>,
        build: bool,
    ) -> Option<(CscMatrix<f64>, Vec<SupportedConeT<f64>>)> {
        let dim = sig.dim;
        let n = dim + 7;
        let w0 = dim + 1;
        let scale = &nz.scale;
        let (mut ri, mut ci, mut vi) = (Vec::new(), Vec::new(), Vec::new());
        let mut cones = Vec::new();
        b.clear();
        let mut row = 0usize;
        let mut push = |r: usize, c: usize, v: f64| {
            if build {
                ri.push(r);
                ci.push(c);
                vi.push(v);
            }
        };
        // 1. Zero cone: W_i = 0 on unselected axes.
        let zeros: Vec<usize> = (0..6).filter(|i| st.zero_mask & (1 << i) != 0).collect();
        for &i in &zeros {
            push(row, w0 + i, 1.0);
            b.push(0.0);
            row += 1;
        }
        if !zeros.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(zeros.len()));
        }
        // 2. Nonnegative: the ρ interval, centred (`|y_ρ| ≤ half-width`), and the wrench box
        //    on the free axes.
        let half = (0.5 * (bounds.rho_hi - bounds.rho_lo) / scale[0]).max(MIN_SCALED_BOUND);
        push(row, 0, 1.0);
        b.push(half);
        push(row + 1, 0, -1.0);
        b.push(half);
        row += 2;
        let mut nonneg = 2;
        for i in (0..6).filter(|i| st.zero_mask & (1 << i) == 0) {
            let bound = (bounds.w_max[i] / scale[w0 + i]).max(MIN_SCALED_BOUND);
            push(row, w0 + i, 1.0);
            b.push(bound);
            push(row + 1, w0 + i, -1.0);
            b.push(bound);
            row += 2;
            nonneg += 2;
        }
        cones.push(SupportedConeT::NonnegativeConeT(nonneg));
        // 3. Second-order cone ‖δ⊥‖ ≤ r_max.
        if dim > 0 {
            b.push((bounds.r_max / scale[1]).max(MIN_SCALED_BOUND));
            row += 1;
            for j in 0..dim {
                push(row, 1 + j, -1.0);
                b.push(0.0);
                row += 1;
            }
            cones.push(SupportedConeT::SecondOrderConeT(dim + 1));
        }
        // 4. Friction cone ‖(W_a, W_b)‖ ≤ μ W_n (the forces share one scale, so μ is
        //    unchanged).
        if st.friction {
            if let Some((mu, a, t, nax)) = sig.friction {
                push(row, w0 + nax, -mu);
                push(row + 1, w0 + a, -1.0);
                push(row + 2, w0 + t, -1.0);
                b.extend([0.0, 0.0, 0.0]);
                row += 3;
                cones.push(SupportedConeT::SecondOrderConeT(3));
            }
        }
        build.then(|| (CscMatrix::new_from_triplets(row, n, ri, ci, vi), cones))
    }

    /// The structure of this tick's QP and the manifold's signature (the solver cache is
    /// reset on a new signature).
    fn structure(
        &mut self,
        c: &ManifoldConstraints,
        bounds: &TickBounds,
        dim: usize,
    ) -> (Structure, Signature) {
        let friction_sig = c
            .friction
            .as_ref()
            .and_then(|f| friction_axes(f).map(|(a, t, n)| (effective_mu(f.mu), a, t, n)));
        let sig = Signature {
            dim,
            friction: friction_sig,
        };
        if self.signature.as_ref() != Some(&sig) {
            self.cache.clear();
            self.signature = Some(sig.clone());
        }
        let mut zero_mask = 0u8;
        for i in 0..6 {
            if bounds.w_max[i].is_nan() || bounds.w_max[i] <= 0.0 {
                zero_mask |= 1 << i;
            }
        }
        let mut friction = false;
        if c.friction.is_some() {
            match friction_sig {
                // No normal force or μ = 0: the cone leaves no tangential force either.
                Some((mu, _, _, n)) if zero_mask & (1 << n) == 0 && mu > 0.0 => friction = true,
                Some((_, a, t, _)) => zero_mask |= (1 << a) | (1 << t),
                // Invalid axes: no force at all (as the exact projection does).
                None => zero_mask |= 0b111,
            }
        }
        let st = Structure {
            zero_mask,
            friction,
        };
        (st, sig)
    }

    /// Solve the normalized QP; `true` when the solver reports `Solved`/`AlmostSolved` with
    /// a finite solution, which is then in `self.y` (normalized).
    fn solve(
        &mut self,
        x: &ImeCommand,
        (st, sig): (Structure, &Signature),
        bounds: &TickBounds,
        nz: &Normalization,
    ) -> bool {
        let n = sig.dim + 7;
        // q = −y_nn (zero-cone axes are fixed; their entry only shifts the objective).
        let mut q = std::mem::take(&mut self.q);
        nz.apply(x, &mut q);
        for (i, v) in q.iter_mut().enumerate() {
            let fixed = i > sig.dim && st.zero_mask & (1 << (i - sig.dim - 1)) != 0;
            *v = if fixed { 0.0 } else { -*v };
        }
        let mut b = std::mem::take(&mut self.b);
        let found = self.cache.iter().position(|c| c.structure == st);
        let idx = match found {
            Some(i) => {
                Self::layout(st, sig, bounds, nz, &mut b, false);
                Some(i)
            }
            None => Self::layout(st, sig, bounds, nz, &mut b, true).and_then(|(a, cones)| {
                let p = CscMatrix::identity(n);
                let zeros_q = vec![0.0; n];
                let solver =
                    DefaultSolver::new(&p, &zeros_q, &a, &b, &cones, self.settings()).ok()?;
                self.cache.push(Cached {
                    structure: st,
                    solver,
                    rows: b.len(),
                });
                Some(self.cache.len() - 1)
            }),
        };
        let solved = match idx {
            Some(idx) => {
                let cached = &mut self.cache[idx];
                let ok = b.len() == cached.rows
                    && q.iter().chain(&b).all(|v| v.is_finite())
                    && cached.solver.update_q(&q).is_ok()
                    && cached.solver.update_b(&b).is_ok();
                if ok {
                    cached.solver.solve();
                    let sol = &cached.solver.solution;
                    self.iterations += u64::from(sol.iterations);
                    let solved = matches!(
                        sol.status,
                        SolverStatus::Solved | SolverStatus::AlmostSolved
                    );
                    let good = solved && sol.x.len() == n && sol.x.iter().all(|v| v.is_finite());
                    if good {
                        self.y.clear();
                        self.y.extend_from_slice(&sol.x);
                    }
                    good
                } else {
                    false
                }
            }
            None => false,
        };
        self.q = q;
        self.b = b;
        solved
    }
}

impl Projector for QpProjector {
    fn project_tick(&mut self, raw: &ImeCommand, tick: &ProjectionTick<'_>) -> Projection {
        let Tick {
            c,
            dim,
            prev,
            x,
            bounds,
        } = Tick::new(self.last.as_ref(), raw, tick);
        self.stats.solves += 1;
        let exact = exact_projection(&x, &bounds, &c, false);
        let (st, sig) = self.structure(&c, &bounds, dim);
        let nz = Normalization::new(&x, &bounds, &sig, st);
        let accepted = if self.solve(&x, (st, &sig), &bounds, &nz) {
            let mut ye = std::mem::take(&mut self.y_exact);
            nz.apply(&exact, &mut ye);
            let gap = self
                .y
                .iter()
                .zip(&ye)
                .fold(0.0f64, |g, (a, e)| g.max((a - e).abs()));
            self.y_exact = ye;
            if gap <= MAX_DISAGREEMENT {
                self.stats.max_gap = self.stats.max_gap.max(gap);
                true
            } else {
                self.stats.rejected += 1;
                false
            }
        } else {
            self.stats.solver_failures += 1;
            false
        };
        if accepted {
            return remember(&mut self.last, exact, false);
        }
        self.stats.fallbacks += 1;
        let out = fallback(&prev, &x.s, &c, tick.limits, tick.dt);
        remember(&mut self.last, out, true)
    }

    fn begin(&mut self, start: &ImeCommand) {
        let mut s = start.clone();
        let clean = |v: f64| if v.is_finite() { v } else { 0.0 };
        s.rho = clean(s.rho);
        s.delta_perp.iter_mut().for_each(|d| *d = clean(*d));
        s.w_ref.iter_mut().for_each(|w| *w = clean(*w));
        for i in 0..6 {
            if !s.s[i] {
                s.w_ref[i] = 0.0;
            }
        }
        self.last = Some(s);
    }

    fn failures(&self) -> u64 {
        self.stats.fallbacks
    }
}

/// The fallback of a tick: the previous command `prev`, with its own selection, projected
/// exactly onto this tick's bounds, where an axis may carry wrench only if both the previous
/// and this tick's selection `s` select it. It satisfies every constraint of this tick.
pub(crate) fn fallback(
    prev: &ImeCommand,
    s: &[bool; 6],
    c: &ManifoldConstraints,
    limits: &Limits,
    dt: f64,
) -> ImeCommand {
    let both: [bool; 6] = std::array::from_fn(|i| prev.s[i] && s[i]);
    let b = TickBounds::new(c, limits, prev.rho, None, &both, dt);
    exact_projection(prev, &b, c, false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DVector, Vector6};

    #[test]
    fn normalization_centres_rho_and_divides_each_block_by_its_scale() {
        // ρ, two δ⊥ entries, six wrench axes; values chosen so that `%`, `*` or a sign
        // change in any block gives another number.
        let nz = Normalization {
            rho_center: 0.5,
            scale: vec![2.0, 4.0, 8.0, 0.5, 2.0, 4.0, 5.0, 8.0, 10.0],
        };
        let x = ImeCommand {
            rho: 1.5,
            delta_perp: DVector::from_vec(vec![1.0, -2.0]),
            w_ref: Vector6::new(1.0, 3.0, -2.0, 1.0, 4.0, -5.0),
            s: [true; 6],
        };
        let mut out = vec![7.0];
        nz.apply(&x, &mut out);
        assert_eq!(out, vec![0.5, 0.25, -0.25, 2.0, 1.5, -0.5, 0.2, 0.5, -0.5]);
    }
}
