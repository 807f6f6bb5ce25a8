//! Chart, embed and project on the three interaction manifolds (and the `cartesian`
//! ablation), printing what each step checks.
//!
//! Run: `cargo run -p hire-examples --example manifold_math`

use anyhow::{bail, ensure, Result};
use hire_core::config::PartConfig;
use hire_core::registry::{ControllerPlugin, ManifoldPlugin};
use hire_core::{
    ime_to_hybrid, ContactEntry, Frame, ImeCommand, Instant, Limits, RobotState, Wrench,
    WrenchSample,
};
use hire_ime::{projector_for, QpConfig};
use nalgebra::{DVector, Isometry3, Vector3, Vector6};

fn entry() -> ContactEntry {
    // Tool pointing down (180° about x) 0.2 m above the table, pressing with 3 N.
    let pose = Isometry3::new(
        Vector3::new(0.45, 0.0, 0.2),
        Vector3::new(std::f64::consts::PI, 0.0, 0.0),
    );
    let trace = (0..5)
        .map(|i| WrenchSample {
            t: Instant::from_micros(i * 10_000),
            // The sensed reaction of the table, in the TCP frame (tool z points down).
            wrench: Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, -3.0), Vector3::zeros()),
        })
        .collect();
    ContactEntry {
        t: Instant::ZERO,
        tcp_pose: pose,
        trace,
    }
}

fn main() -> Result<()> {
    hire_ime::link();
    let limits = Limits::default();
    let cases = [
        ("surface", "type = \"surface\""),
        ("insertion", "type = \"insertion\""),
        (
            "rotation",
            "type = \"rotation\"\npivot_offset = [0.03, 0.0, 0.0]",
        ),
        ("cartesian", "type = \"cartesian\""),
    ];
    let entry = entry();
    for (name, toml) in cases {
        let m = ManifoldPlugin::build(&PartConfig::parse(toml)?, &entry)?;
        let c = m.constraints();
        println!(
            "== {name}: transverse dim {}, rho in [{:.3}, {:.3}], monotone {}",
            m.transverse_dim(),
            c.rho_min,
            c.rho_max,
            c.monotone
        );

        // 1. chart(embed(rho, dp)) == (rho, dp) for a point inside the bounds.
        let rho = c.rho_min + 0.3 * (c.rho_max - c.rho_min).min(0.5);
        let dp = DVector::from_element(
            m.transverse_dim(),
            0.4 * c.max_delta_perp / (m.transverse_dim().max(1) as f64).sqrt(),
        );
        let (r2, d2) = m.chart(&m.embed(rho, &dp));
        let err = (r2 - rho).abs() + (d2 - &dp).norm();
        println!(
            "   chart(embed({rho:.4}, {:?})) error {err:.2e}",
            dp.as_slice()
        );
        ensure!(err < 1e-9, "{name}: chart does not invert embed");

        // 2. Project a wild network output (NaN, 1e9, out-of-range) onto the constraints.
        let mut proj = projector_for(m.as_ref(), &QpConfig::default());
        let (rho0, dp0) = m.chart(&entry.tcp_pose);
        proj.begin(&ImeCommand {
            rho: rho0,
            delta_perp: dp0,
            w_ref: Vector6::zeros(),
            s: [false; 6],
        });
        let raw = ImeCommand {
            rho: 1e9,
            delta_perp: DVector::from_element(m.transverse_dim(), f64::NAN),
            w_ref: Vector6::new(1e9, -40.0, 12.0, f64::INFINITY, 0.0, 0.0),
            s: [true, true, true, false, false, false],
        };
        let p = proj.project(&raw, m.as_ref(), &limits, None, 0.02);
        let cmd = &p.command;
        let rate_ok =
            (cmd.rho - rho0).abs() <= c.max_rho_rate.min(limits.max_rho_rate) * 0.02 + 1e-6;
        let dp_ok = cmd.delta_perp.norm()
            <= c.max_delta_perp.max(limits.max_delta_perp)
                * (m.transverse_dim().max(1) as f64).sqrt()
                + 1e-6;
        let w_ok = (0..6).all(|i| {
            cmd.w_ref[i].abs() <= limits.max_wrench[i] + 1e-6 && (cmd.s[i] || cmd.w_ref[i] == 0.0)
        });
        println!(
            "   projected rho {:.5} (rate ok {rate_ok}), |dp| {:.2e} (ok {dp_ok}), W {:?} (ok {w_ok}), fell back {}",
            cmd.rho, cmd.delta_perp.norm(), cmd.w_ref.as_slice().iter().map(|x| (x * 100.0).round() / 100.0).collect::<Vec<_>>(), p.fell_back
        );
        ensure!(
            rate_ok && dp_ok && w_ok,
            "{name}: projection violated a constraint"
        );

        // 3. Embed and run one 1 kHz controller step: the backend command respects Limits.
        let hybrid = ime_to_hybrid(cmd, m.as_ref(), 0.0);
        let mut ctrl =
            ControllerPlugin::build(&PartConfig::parse("type = \"selection-hybrid\"")?, &limits)?;
        let state = RobotState::at_rest(Instant::ZERO, entry.tcp_pose);
        let out = ctrl.step(&hybrid, &state, 1e-3);
        println!("   backend command within limits: {}", limits.admits(&out));
        if !limits.admits(&out) {
            bail!("{name}: controller output exceeds the limits");
        }
    }
    println!("\nall manifold checks passed");
    Ok(())
}
