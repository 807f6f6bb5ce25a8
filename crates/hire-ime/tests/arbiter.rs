//! The contact-hysteresis arbiter: timing, release requests, no chattering, parameter
//! validation, thresholds exactly met, a clock that goes back, reset. (The later tests were
//! written to kill surviving mutants of `arbiter.rs`; see docs/testing.md.)

use hire_core::config::PartConfig;
use hire_core::registry::ArbiterPlugin;
use hire_core::{Authority, AuthorityArbiter, Frame, Instant, Wrench, WrenchSample};
use hire_ime::arbiter::{ContactHysteresis, HysteresisParams};
use nalgebra::Vector3;
use proptest::prelude::*;

fn sample(ms: u64, f: f64) -> WrenchSample {
    WrenchSample {
        t: Instant::from_micros(ms * 1000),
        wrench: Wrench::new(Frame::Tcp, Vector3::new(0.3 * f, 0.0, f), Vector3::zeros()),
    }
}

fn arbiter() -> ContactHysteresis {
    ContactHysteresis::new(HysteresisParams::default()).unwrap()
}

/// Feed a 100 Hz force-norm signal; returns the times (ms) of each authority change.
fn switches(a: &mut ContactHysteresis, forces: &[f64]) -> Vec<(u64, Authority)> {
    let mut out = Vec::new();
    let mut prev = a.authority();
    for (i, &f) in forces.iter().enumerate() {
        let t = 10 * i as u64;
        // `sample` scales so that the force norm is |f|·√1.09; undo that.
        let now = a.update(&sample(t, f / 1.09f64.sqrt()));
        if now != prev {
            out.push((t, now));
            prev = now;
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// A force oscillating around one threshold with noise smaller than the hysteresis band
    /// switches at most once.
    #[test]
    fn no_chattering_around_one_threshold(
        around_onset in any::<bool>(), amp in 0.0f64..0.55, noise in proptest::collection::vec(-1.0f64..1.0, 50..400),
        freq in 0.5f64..20.0, start_in_contact in any::<bool>(),
    ) {
        let p = HysteresisParams::default();
        let centre = if around_onset { p.onset_n } else { p.release_n };
        let t0 = if start_in_contact { 5 } else { 0 };
        let forces: Vec<f64> = noise.iter().enumerate().map(|(i, n)| {
            let t = (t0 + i) as f64 * 0.01;
            (centre + amp * (0.5 * (std::f64::consts::TAU * freq * t).sin() + 0.5 * n)).max(0.0)
        }).collect();
        // Optionally establish contact first (5 samples at 5 N).
        let signal = if start_in_contact { [vec![5.0; 5], forces].concat() } else { forces };
        let mut a = arbiter();
        let sw = switches(&mut a, &signal);
        if start_in_contact {
            prop_assert_eq!(sw.first().map(|s| s.1), Some(Authority::Executor));
        }
        let after: Vec<_> = sw.iter().filter(|(t, _)| *t >= 10 * t0 as u64).collect();
        prop_assert!(after.len() <= 1, "chattered: {:?}", sw);
    }

    /// Under any signal, consecutive switches are at least min(onset, release) apart, and a
    /// switch to the executor is preceded by onset_ms above onset_n.
    #[test]
    fn switches_need_sustained_evidence(forces in proptest::collection::vec(0.0f64..4.0, 10..500)) {
        let p = HysteresisParams::default();
        let mut a = arbiter();
        let sw = switches(&mut a, &forces);
        for w in sw.windows(2) {
            prop_assert!(w[1].0 - w[0].0 >= p.onset_ms.min(p.release_ms) as u64, "{:?}", sw);
        }
        for (t, to) in &sw {
            let i = (*t / 10) as usize;
            let n = match to {
                Authority::Executor => (p.onset_ms / 10.0) as usize,
                Authority::Reasoner => (p.release_ms / 10.0) as usize,
            };
            prop_assert!(i >= n);
            for f in &forces[i - n..=i] {
                match to {
                    Authority::Executor => prop_assert!(*f > p.onset_n),
                    Authority::Reasoner => prop_assert!(*f < p.release_n),
                }
            }
        }
    }
}

#[test]
fn onset_and_release_timing() {
    let mut a = arbiter();
    assert_eq!(a.update(&sample(0, 2.5)), Authority::Reasoner);
    assert_eq!(a.update(&sample(10, 2.5)), Authority::Reasoner);
    assert_eq!(
        a.update(&sample(20, 2.5)),
        Authority::Executor,
        "20 ms above 2 N"
    );
    // Release needs 150 ms below 0.8 N; a blip above resets the run.
    let mut t = 30;
    for _ in 0..10 {
        assert_eq!(a.update(&sample(t, 0.1)), Authority::Executor);
        t += 10;
    }
    a.update(&sample(t, 1.0));
    t += 10;
    for _ in 0..15 {
        assert_eq!(a.update(&sample(t, 0.1)), Authority::Executor);
        t += 10;
    }
    assert_eq!(
        a.update(&sample(t, 0.1)),
        Authority::Reasoner,
        "150 ms below 0.8 N"
    );
    assert_eq!(a.transitions(), 2);
}

#[test]
fn requested_release_needs_fresh_onset() {
    let mut a = arbiter();
    for i in 0..3 {
        a.update(&sample(10 * i, 5.0));
    }
    assert_eq!(a.authority(), Authority::Executor);
    a.request_release();
    assert_eq!(
        a.update(&sample(30, 5.0)),
        Authority::Reasoner,
        "released at the next update"
    );
    // Still pressing: no re-grant without the contact first breaking.
    for i in 4..40 {
        assert_eq!(a.update(&sample(10 * i, 5.0)), Authority::Reasoner);
    }
    a.update(&sample(400, 0.1));
    a.update(&sample(410, 5.0));
    a.update(&sample(420, 5.0));
    assert_eq!(
        a.update(&sample(430, 5.0)),
        Authority::Executor,
        "fresh onset after a break"
    );
}

#[test]
fn broken_samples_are_no_evidence() {
    let mut a = arbiter();
    a.update(&sample(0, 5.0));
    a.update(&sample(10, f64::NAN));
    assert_eq!(
        a.update(&sample(20, 5.0)),
        Authority::Reasoner,
        "the NaN broke the run"
    );
    assert_eq!(a.update(&sample(40, 5.0)), Authority::Executor);
}

#[test]
fn arbiters_build_from_the_registry() {
    let part =
        PartConfig::parse("type = \"contact-hysteresis\"\nonset_n = 3.0\nrelease_n = 1.0").unwrap();
    let mut a = ArbiterPlugin::build(&part).unwrap();
    for i in 0..3 {
        a.update(&sample(10 * i, 2.5 / 1.09f64.sqrt()));
    }
    assert_eq!(
        a.authority(),
        Authority::Reasoner,
        "2.5 N is below the configured 3 N onset"
    );
    let bad =
        PartConfig::parse("type = \"contact-hysteresis\"\nonset_n = 1.0\nrelease_n = 2.0").unwrap();
    assert!(ArbiterPlugin::build(&bad)
        .err()
        .unwrap()
        .to_string()
        .contains("release_n"));
    for name in ["always-reasoner", "always-both"] {
        let mut a =
            ArbiterPlugin::build(&PartConfig::parse(&format!("type = \"{name}\"")).unwrap())
                .unwrap();
        assert_eq!(a.update(&sample(0, 10.0)), Authority::Reasoner);
    }
}

#[test]
fn every_invalid_parameter_is_refused_and_the_edges_are_accepted() {
    let d = HysteresisParams::default;
    let with = |f: &dyn Fn(&mut HysteresisParams)| {
        let mut p = d();
        f(&mut p);
        p
    };
    let refused = [
        ("onset_n = inf", with(&|p| p.onset_n = f64::INFINITY)),
        ("onset_n = NaN", with(&|p| p.onset_n = f64::NAN)),
        ("release_n = 0", with(&|p| p.release_n = 0.0)),
        ("release_n = -0.5", with(&|p| p.release_n = -0.5)),
        ("release_n = inf", with(&|p| p.release_n = f64::INFINITY)),
        (
            "release_n = onset_n",
            with(&|p| {
                p.release_n = 2.0;
                p.onset_n = 2.0
            }),
        ),
        ("onset_ms = inf", with(&|p| p.onset_ms = f64::INFINITY)),
        ("onset_ms = -1", with(&|p| p.onset_ms = -1.0)),
        ("release_ms = inf", with(&|p| p.release_ms = f64::INFINITY)),
        ("release_ms = NaN", with(&|p| p.release_ms = f64::NAN)),
        ("release_ms = -1", with(&|p| p.release_ms = -1.0)),
    ];
    for (what, p) in refused {
        let e = ContactHysteresis::new(p).err();
        assert!(e.is_some(), "{what} was accepted");
        assert!(
            e.unwrap().to_string().contains("contact-hysteresis."),
            "{what}: the error names the key"
        );
    }
    let accepted = [
        (
            "zero durations",
            with(&|p| {
                p.onset_ms = 0.0;
                p.release_ms = 0.0
            }),
        ),
        (
            "release_n just below onset_n",
            with(&|p| {
                p.release_n = 1.999;
                p.onset_n = 2.0
            }),
        ),
    ];
    for (what, p) in accepted {
        assert!(ContactHysteresis::new(p).is_ok(), "{what} was refused");
    }
}

/// A sample whose force norm is exactly `f` (along z only).
fn exact(ms: u64, f: f64) -> WrenchSample {
    WrenchSample {
        t: Instant::from_micros(ms * 1000),
        wrench: Wrench::new(Frame::Tcp, Vector3::new(0.0, 0.0, f), Vector3::zeros()),
    }
}

#[test]
fn a_clock_that_goes_back_restarts_the_run_and_a_repeated_time_does_not() {
    // Clock back: the run above onset restarts from the next sample.
    let mut a = arbiter();
    a.update(&exact(0, 5.0));
    a.update(&exact(10, 5.0));
    assert_eq!(a.update(&exact(5, 5.0)), Authority::Reasoner);
    assert_eq!(
        a.update(&exact(20, 5.0)),
        Authority::Reasoner,
        "the clock went back at 5 ms: the run restarted"
    );
    assert_eq!(a.update(&exact(30, 5.0)), Authority::Reasoner);
    assert_eq!(a.update(&exact(40, 5.0)), Authority::Executor);
    // A repeated timestamp is evidence like any other sample: the run goes on.
    let mut a = arbiter();
    a.update(&exact(0, 5.0));
    a.update(&exact(10, 5.0));
    assert_eq!(a.update(&exact(10, 5.0)), Authority::Reasoner);
    assert_eq!(
        a.update(&exact(20, 5.0)),
        Authority::Executor,
        "20 ms above onset despite the repeated sample"
    );
}

#[test]
fn only_a_force_strictly_below_release_re_arms_after_an_asked_for_release() {
    let p = HysteresisParams {
        onset_n: 2.0,
        onset_ms: 20.0,
        release_n: 1.0,
        release_ms: 150.0,
    };
    let mut a = ContactHysteresis::new(p).unwrap();
    for i in 0..3 {
        a.update(&exact(10 * i, 5.0));
    }
    assert_eq!(a.authority(), Authority::Executor);
    a.request_release();
    assert_eq!(a.update(&exact(30, 5.0)), Authority::Reasoner);
    // Exactly at release_n: contact is not broken, onset stays disarmed.
    a.update(&exact(40, 1.0));
    for i in 5..10 {
        assert_eq!(
            a.update(&exact(10 * i, 5.0)),
            Authority::Reasoner,
            "no fresh onset after a force exactly at release_n"
        );
    }
    // Just below: re-armed.
    a.update(&exact(100, 0.999));
    for i in 11..13 {
        a.update(&exact(10 * i, 5.0));
    }
    assert_eq!(a.update(&exact(130, 5.0)), Authority::Executor);
}

#[test]
fn a_force_exactly_at_a_threshold_is_no_evidence() {
    let p = HysteresisParams {
        onset_n: 2.0,
        onset_ms: 20.0,
        release_n: 1.0,
        release_ms: 50.0,
    };
    let mut a = ContactHysteresis::new(p).unwrap();
    for i in 0..10 {
        assert_eq!(
            a.update(&exact(10 * i, 2.0)),
            Authority::Reasoner,
            "exactly onset_n is not above it"
        );
    }
    for i in 10..13 {
        a.update(&exact(10 * i, 2.001));
    }
    assert_eq!(a.authority(), Authority::Executor);
    for i in 13..30 {
        assert_eq!(
            a.update(&exact(10 * i, 1.0)),
            Authority::Executor,
            "exactly release_n is not below it"
        );
    }
    for i in 30..35 {
        a.update(&exact(10 * i, 0.999));
    }
    assert_eq!(a.update(&exact(350, 0.999)), Authority::Reasoner);
}

#[test]
fn reset_forgets_authority_runs_clock_and_requests() {
    let mut a = arbiter();
    for i in 0..3 {
        a.update(&exact(10 * i, 5.0));
    }
    assert_eq!(a.authority(), Authority::Executor);
    a.request_release();
    a.update(&exact(30, 5.0));
    a.update(&exact(40, 5.0));
    assert_eq!(a.transitions(), 2);
    // Released and disarmed, with a release request pending and a clock at 1 s.
    a.update(&exact(1000, 5.0));
    a.request_release();
    a.reset();
    assert_eq!(a.authority(), Authority::Reasoner);
    assert_eq!(a.transitions(), 0);
    // A new episode's clock starts at 0 again, onset is armed, the old request is gone.
    assert_eq!(a.update(&exact(0, 5.0)), Authority::Reasoner);
    a.update(&exact(10, 5.0));
    assert_eq!(
        a.update(&exact(20, 5.0)),
        Authority::Executor,
        "a fresh onset right after reset"
    );
    assert_eq!(
        a.update(&exact(30, 5.0)),
        Authority::Executor,
        "no release request survived the reset"
    );
    assert_eq!(a.transitions(), 1);
}
