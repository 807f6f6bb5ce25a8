//! Register a plugin from your own crate, see it in the registry listing that
//! `hire-bench plugins` prints, and select it by name from TOML.
//!
//! Run: `cargo run -p hire-examples --example plugin_registry`

use anyhow::{bail, Context, Result};
use hire_core::config::ConfigDoc;
use hire_core::registry::ArbiterPlugin;
use hire_core::{Authority, AuthorityArbiter, Frame, Instant, Wrench, WrenchSample};
use nalgebra::Vector3;
use serde::Deserialize;

/// Parameters of the user's arbiter (typed, unknown keys rejected).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ThresholdParams {
    /// Onset threshold on ‖F‖ (N).
    onset_n: f64,
}

/// A user's arbiter: executor authority while ‖F‖ exceeds a threshold, no hysteresis.
struct Threshold {
    onset_n: f64,
    authority: Authority,
}

impl AuthorityArbiter for Threshold {
    fn update(&mut self, s: &WrenchSample) -> Authority {
        self.authority = if s.wrench.force_norm() > self.onset_n {
            Authority::Executor
        } else {
            Authority::Reasoner
        };
        self.authority
    }
    fn authority(&self) -> Authority {
        self.authority
    }
    fn request_release(&mut self) {
        self.authority = Authority::Reasoner;
    }
    fn reset(&mut self) {
        self.authority = Authority::Reasoner;
    }
}

hire_core::register_arbiter!(
    "user-threshold",
    "example: executor while |F| > onset_n, no hysteresis",
    |part| {
        let p: ThresholdParams = part.params()?;
        Ok(Box::new(Threshold {
            onset_n: p.onset_n,
            authority: Authority::Reasoner,
        }))
    }
);

const CONFIG: &str = r#"
[policy.arbiter]
type = "user-threshold"
onset_n = 2.5
"#;

fn main() -> Result<()> {
    // 1. The listing, through the same function `hire-bench plugins` uses.
    hire_bench::link_plugins();
    let listing = hire_core::registry::listing();
    print!("{listing}");
    if !listing.contains("user-threshold") {
        bail!("the user plugin is missing from the registry listing");
    }

    // 2. Select it by name from TOML and use it.
    let doc = ConfigDoc::from_str(CONFIG, "example.toml")?;
    let mut arbiter = ArbiterPlugin::build(&doc.part("policy.arbiter")?)
        .context("building the user arbiter from example.toml")?;
    let push = |fz: f64, t: u64| WrenchSample {
        t: Instant::from_micros(t),
        wrench: Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, fz), Vector3::zeros()),
    };
    let a = arbiter.update(&push(1.0, 0));
    let b = arbiter.update(&push(3.0, 10_000));
    println!("\n|F| = 1.0 N -> {a:?}; |F| = 3.0 N -> {b:?}");
    if a != Authority::Reasoner || b != Authority::Executor {
        bail!("the user arbiter did not switch at 2.5 N");
    }

    // 3. A typo in the type name lists the registered choices.
    let bad = ConfigDoc::from_str(
        "[policy.arbiter]\ntype = \"user-treshold\"\nonset_n = 2.5\n",
        "typo.toml",
    )?;
    match ArbiterPlugin::build(&bad.part("policy.arbiter")?) {
        Ok(_) => bail!("a misspelled plugin name was accepted"),
        Err(e) => println!("\nmisspelled type gives:\n  {e}"),
    }
    Ok(())
}
