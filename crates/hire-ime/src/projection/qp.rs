//! The Clarabel projection QP.

use super::{polish, previous_or_initial, sanitize, TickBounds};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use hire_core::{
    ImeCommand, InteractionManifold, Limits, ManifoldConstraints, Projection, Projector,
};
use nalgebra::{DVector, Vector6};
use serde::{Deserialize, Serialize};

/// Weights of the Q-norm and solver settings of [`QpProjector`].
///
/// The constraints couple variables only within δ⊥ (the disc) and within the force (the
/// friction cone), so only the *ratios inside* those groups change the solution, and they are
/// isotropic here. The group weights set the variable scaling the solver sees: each variable is
/// divided by `1/√w` (1 cm, 1 mm, 1 N, 0.1 N·m by default) so that Clarabel works on numbers of
/// order one.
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

/// How far (scaled units) beyond its bound a raw value may lie before it is clipped; clipping
/// a separable, box- or ball-constrained value this way leaves its projection unchanged.
const PRECLIP: f64 = 10.0;
/// Largest magnitude (scaled units) of a raw force component under a friction cone.
const MAX_SCALED_FORCE: f64 = 1e3;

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
    friction: Option<(f64, usize, [usize; 2])>,
}

struct Cached {
    structure: Structure,
    solver: DefaultSolver<f64>,
    /// Number of constraint rows.
    rows: usize,
}

/// The IME projection QP (docs/architecture.md#projection), solved with Clarabel (see the module docs for the
/// constraints).
///
/// Variables `x = (ρ, δ⊥, W)`, scaled per group by `1/√w` so the objective is
/// `½‖y − y_nn‖²` (P = I). One Clarabel solver is set up per *structure* (which wrench axes are
/// zero, whether the friction cone is active) and reused on later ticks: only `q` (the raw
/// command) and `b` (the tick's bounds) change, through `update_q`/`update_b` with presolve
/// off. Clarabel has no warm start, so reuse saves the setup (allocation, symbolic
/// factorization). Settings: tolerances `tol`, iterative refinement off, equilibration on.
pub struct QpProjector {
    config: QpConfig,
    signature: Option<Signature>,
    cache: Vec<Cached>,
    last: Option<ImeCommand>,
    failures: u64,
    solves: u64,
    iterations: u64,
    q: Vec<f64>,
    b: Vec<f64>,
}

impl std::fmt::Debug for QpProjector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpProjector")
            .field("config", &self.config)
            .field("cached_structures", &self.cache.len())
            .field("solves", &self.solves)
            .field("failures", &self.failures)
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
            failures: 0,
            solves: 0,
            iterations: 0,
            q: Vec::new(),
            b: Vec::new(),
        }
    }

    /// Solves attempted since construction.
    pub fn solves(&self) -> u64 {
        self.solves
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

    fn scales(&self, dim: usize) -> Vec<f64> {
        let c = &self.config;
        let mut s = Vec::with_capacity(dim + 7);
        s.push(1.0 / c.w_rho.sqrt());
        s.extend(std::iter::repeat_n(1.0 / c.w_perp.sqrt(), dim));
        s.extend(std::iter::repeat_n(1.0 / c.w_force.sqrt(), 3));
        s.extend(std::iter::repeat_n(1.0 / c.w_moment.sqrt(), 3));
        s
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

    /// Row layout for a structure: fills `b` for the bounds and, when `build`, returns A and
    /// the cones.
    #[allow(clippy::too_many_arguments)]
    fn layout(
        st: Structure,
        sig: &Signature,
        bounds: &TickBounds,
        scale: &[f64],
        b: &mut Vec<f64>,
        build: bool,
    ) -> Option<(CscMatrix<f64>, Vec<SupportedConeT<f64>>)> {
        let dim = sig.dim;
        let n = dim + 7;
        let w0 = dim + 1;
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
        // 2. Nonnegative: ρ interval (widened by 1e-7 scaled units when degenerate; the polish
        //    step restores the exact bounds) and the wrench box on the free axes.
        let (mut lo, mut hi) = (bounds.rho_lo / scale[0], bounds.rho_hi / scale[0]);
        if hi - lo < 1e-6 {
            lo -= 1e-7;
            hi += 1e-7;
        }
        push(row, 0, 1.0);
        b.push(hi);
        push(row + 1, 0, -1.0);
        b.push(-lo);
        row += 2;
        let mut nonneg = 2;
        for i in (0..6).filter(|i| st.zero_mask & (1 << i) == 0) {
            let bound = (bounds.w_max[i] / scale[w0 + i]).max(1e-7);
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
            b.push((bounds.r_max / scale[1]).max(1e-7));
            row += 1;
            for j in 0..dim {
                push(row, 1 + j, -1.0);
                b.push(0.0);
                row += 1;
            }
            cones.push(SupportedConeT::SecondOrderConeT(dim + 1));
        }
        // 4. Friction cone ‖(W_a, W_b)‖ ≤ μ W_n (forces share one scale, so μ is unchanged).
        if st.friction {
            if let Some((mu, nax, [a, t])) = sig.friction {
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

    fn solve(
        &mut self,
        x: &ImeCommand,
        manifold_c: &ManifoldConstraints,
        bounds: &TickBounds,
        dim: usize,
    ) -> Option<ImeCommand> {
        let sig = Signature {
            dim,
            friction: manifold_c
                .friction
                .map(|f| (f.mu, f.normal_axis, f.tangential_axes)),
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
        if let Some((_, nax, [a, t])) = sig.friction {
            if zero_mask & (1 << nax) != 0 {
                // No normal force: the cone leaves no tangential force either.
                zero_mask |= (1 << a) | (1 << t);
            } else {
                friction = true;
            }
        }
        let st = Structure {
            zero_mask,
            friction,
        };
        let scale = self.scales(dim);
        let n = dim + 7;
        // q = -y_nn, with the raw command scaled and pre-clipped: ρ, δ⊥ (radially) and
        // box-only wrench axes to `PRECLIP` beyond their bounds, which leaves the projection
        // unchanged; forces under a friction cone to ±`MAX_SCALED_FORCE` (1000 N by default).
        self.q.clear();
        let (lo, hi) = (bounds.rho_lo / scale[0], bounds.rho_hi / scale[0]);
        self.q
            .push(-(x.rho / scale[0]).clamp(lo - PRECLIP, hi + PRECLIP));
        let dn = x.delta_perp.norm() / scale[1];
        let dcap = bounds.r_max / scale[1] + PRECLIP;
        let shrink = if dn > dcap { dcap / dn } else { 1.0 };
        self.q
            .extend(x.delta_perp.iter().map(|d| -(d / scale[1]) * shrink));
        for i in 0..6 {
            let v = if st.zero_mask & (1 << i) != 0 {
                0.0
            } else {
                let bnd = bounds.w_max[i] / scale[dim + 1 + i];
                let cap = if st.friction && i < 3 {
                    MAX_SCALED_FORCE
                } else {
                    bnd + PRECLIP
                };
                (x.w_ref[i] / scale[dim + 1 + i]).clamp(-cap, cap)
            };
            self.q.push(-v);
        }
        let mut b = std::mem::take(&mut self.b);
        let idx = match self.cache.iter().position(|c| c.structure == st) {
            Some(i) => {
                Self::layout(st, &sig, bounds, &scale, &mut b, false);
                i
            }
            None => {
                let (a, cones) = Self::layout(st, &sig, bounds, &scale, &mut b, true)?;
                let p = CscMatrix::identity(n);
                let zeros_q = vec![0.0; n];
                let solver =
                    DefaultSolver::new(&p, &zeros_q, &a, &b, &cones, self.settings()).ok()?;
                self.cache.push(Cached {
                    structure: st,
                    solver,
                    rows: b.len(),
                });
                self.cache.len() - 1
            }
        };
        let cached = &mut self.cache[idx];
        let ok = b.len() == cached.rows
            && cached.solver.update_q(&self.q).is_ok()
            && cached.solver.update_b(&b).is_ok();
        self.b = b;
        if !ok {
            return None;
        }
        cached.solver.solve();
        let sol = &cached.solver.solution;
        self.iterations += u64::from(sol.iterations);
        if !matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) || sol.x.len() != n
            || !sol.x.iter().all(|v| v.is_finite())
        {
            return None;
        }
        let y = &sol.x;
        let mut w = Vector6::zeros();
        for i in 0..6 {
            w[i] = y[dim + 1 + i] * scale[dim + 1 + i];
        }
        Some(ImeCommand {
            rho: y[0] * scale[0],
            delta_perp: DVector::from_fn(dim, |j, _| y[1 + j] * scale[1 + j]),
            w_ref: w,
            s: x.s,
        })
    }
}

/// Largest disagreement (scaled units) between the solver's solution and its refinement before
/// the solve counts as failed: a wrong solution, never solver round-off (≈ 1e-3).
const MAX_DISAGREEMENT: f64 = 0.05;

/// Active-set refinement of the solver's solution `sol` for the sanitized raw command `x`.
///
/// With the block-isotropic Q, the blocks ρ, δ⊥ and every wrench axis outside the friction
/// cone are separable, and their exact projections are a clamp, a radial shrink and a clamp;
/// the interior-point solution approaches them only to ≈ √(2·tol) (and slowly where a bound is
/// touched with a zero multiplier). The refinement takes those exact values, keeps the
/// solver's solution for the coupled friction block (the raw block itself when it is already
/// feasible, so feasible points are returned unchanged), and clamps everything onto the
/// constraints ([`polish`]). Returns the refined command and the largest scaled difference to
/// the solver's solution, a check on the solve.
fn refine(
    sol: &ImeCommand,
    x: &ImeCommand,
    b: &TickBounds,
    c: &ManifoldConstraints,
    scale: &[f64],
) -> (ImeCommand, f64) {
    let mut exact = x.clone();
    polish(&mut exact, b, c, false);
    if let Some(f) = &c.friction {
        let axes = [f.normal_axis, f.tangential_axes[0], f.tangential_axes[1]];
        let raw_feasible = axes.iter().all(|&i| exact.w_ref[i] == x.w_ref[i]);
        if !raw_feasible {
            for &i in &axes {
                exact.w_ref[i] = sol.w_ref[i];
            }
            polish(&mut exact, b, c, false);
        }
    }
    let dim = exact.delta_perp.len();
    let mut gap = ((exact.rho - sol.rho) / scale[0]).abs();
    for j in 0..dim {
        gap = gap.max(((exact.delta_perp[j] - sol.delta_perp[j]) / scale[1 + j]).abs());
    }
    for i in 0..6 {
        gap = gap.max(((exact.w_ref[i] - sol.w_ref[i]) / scale[dim + 1 + i]).abs());
    }
    (exact, gap)
}

impl Projector for QpProjector {
    fn project(
        &mut self,
        raw: &ImeCommand,
        manifold: &dyn InteractionManifold,
        limits: &Limits,
        dt: f64,
    ) -> Projection {
        let c = manifold.constraints();
        let dim = manifold.transverse_dim();
        let prev = previous_or_initial(self.last.as_ref(), &c, dim);
        let x = sanitize(raw, &prev, dim);
        let bounds = TickBounds::new(&c, limits, prev.rho, &x.s, dt);
        self.solves += 1;
        let refined = self
            .solve(&x, &c, &bounds, dim)
            .map(|sol| refine(&sol, &x, &bounds, &c, &self.scales(dim)))
            .filter(|(_, gap)| *gap <= MAX_DISAGREEMENT);
        match refined {
            Some((out, _)) => {
                self.last = Some(out.clone());
                Projection {
                    command: out,
                    fell_back: false,
                }
            }
            None => {
                self.failures += 1;
                self.last = Some(prev.clone());
                Projection {
                    command: prev,
                    fell_back: true,
                }
            }
        }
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
        self.failures
    }
}
