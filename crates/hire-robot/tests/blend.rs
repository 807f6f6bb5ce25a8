//! The chunk blender and the step limiter on their own, against values worked out by hand:
//! the RTC cross-fade's freeze and smoothstep, temporal ensembling's weights, ramps and
//! pruning, the hard switch, the layer cap, and the limiter's per-axis step bounds.
//! (Written to kill surviving mutants of `blend.rs`; see docs/testing.md.)

use hire_core::{Action, ActionChunk, Instant, Limits, Pose};
use hire_robot::{Blending, ChunkBlender, StepLimiter};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn at(x: f64, gripper: f64) -> Action {
    Action {
        tcp_target: Isometry3::translation(x, 0.0, 0.0),
        gripper,
    }
}

fn ms(t: u64) -> Instant {
    Instant::from_micros(t * 1000)
}

/// A constant chunk at `x` (gripper `g`) from `t0`, 11 actions 0.1 s apart (1 s long).
fn chunk(t0: Instant, x: f64, g: f64) -> ActionChunk {
    ActionChunk {
        t0,
        dt: 0.1,
        actions: vec![at(x, g); 11],
    }
}

fn x_at(b: &ChunkBlender, t: Instant) -> f64 {
    b.sample(t).unwrap().tcp_target.translation.x
}

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() < 1e-9, "{what}: {a} != {b}");
}

#[test]
fn rtc_keeps_the_running_chunk_for_the_freeze_then_fades_with_a_smoothstep() {
    let mut b = ChunkBlender::new(Blending::Rtc {
        freeze_s: 0.05,
        blend_s: 0.2,
    });
    assert!(
        b.sample(ms(0)).is_none(),
        "an empty blender samples nothing"
    );
    b.reset(at(0.0, 0.2), ms(0));
    assert!(
        b.newest_chunk().is_none(),
        "the newest layer is a fixed hold"
    );
    let c = chunk(ms(100), 1.0, 1.0);
    b.push(c.clone(), ms(100));
    assert_eq!(b.newest_chunk(), Some(&c));
    assert_eq!(b.layers(), 2);
    // (u, smoothstep(u)) with u = (t − 0.1 s − freeze) / blend.
    for (t, w) in [
        (100, 0.0),
        (140, 0.0),
        (200, 0.15625),
        (250, 0.5),
        (300, 0.84375),
        (400, 1.0),
    ] {
        let a = b.sample(ms(t)).unwrap();
        close(a.tcp_target.translation.x, w, &format!("x at {t} ms"));
        close(a.gripper, 0.2 + 0.8 * w, &format!("gripper at {t} ms"));
    }
}

#[test]
fn rtc_prunes_only_layers_below_a_completed_cross_fade() {
    let mut b = ChunkBlender::new(Blending::Rtc {
        freeze_s: 0.05,
        blend_s: 0.2,
    });
    b.reset(at(0.0, 1.0), ms(0));
    b.push(chunk(ms(100), 1.0, 1.0), ms(100));
    b.push(chunk(ms(200), 2.0, 1.0), ms(200));
    // Nothing has finished fading in at 0.2 s: all three layers stay.
    assert_eq!(b.layers(), 3);
    // At 0.36 s the first chunk (0.1 s) has faded in completely: the hold below it goes.
    b.push(chunk(ms(360), 3.0, 1.0), ms(360));
    assert_eq!(b.layers(), 3);
    // The oldest remaining layer is the first chunk: long after every fade, x is the newest.
    close(x_at(&b, ms(1000)), 3.0, "x at 1 s");
    // Between the fades: the chunk at 1 m fully in, the 2 m one at smoothstep(0.75).
    let w2 = 0.75f64 * 0.75 * (3.0 - 1.5);
    let w3 = 0.0; // the 3 m chunk is still frozen at 0.4 s
    close(x_at(&b, ms(400)), 1.0 + (2.0 - 1.0) * w2 + w3, "x at 0.4 s");
}

#[test]
fn at_most_sixteen_layers_are_kept() {
    // A cross-fade that never completes keeps every layer; the cap drops the oldest.
    let mut b = ChunkBlender::new(Blending::Rtc {
        freeze_s: 0.0,
        blend_s: 100.0,
    });
    b.reset(at(0.0, 1.0), ms(0));
    for i in 1..=15 {
        b.push(chunk(ms(10 * i), i as f64, 1.0), ms(10 * i));
    }
    assert_eq!(b.layers(), 16);
    b.push(chunk(ms(160), 16.0, 1.0), ms(160));
    assert_eq!(b.layers(), 16);
    // The fixed hold at 0 went first: the oldest layer is now the 1 m chunk, and every newer
    // one has faded in by less than 0.01 % at 0.16 s.
    let x = x_at(&b, ms(160));
    assert!((0.99..1.01).contains(&x), "x right after the push: {x}");
}

#[test]
fn no_blending_switches_hard_and_keeps_only_the_newest_layer() {
    let mut b = ChunkBlender::new(Blending::None);
    b.reset(at(0.0, 0.0), ms(0));
    close(x_at(&b, ms(50)), 0.0, "the hold");
    b.push(chunk(ms(100), 1.0, 1.0), ms(100));
    close(x_at(&b, ms(100)), 1.0, "the first chunk at once");
    assert_eq!(b.layers(), 2);
    b.push(chunk(ms(200), 2.0, 1.0), ms(200));
    assert_eq!(b.layers(), 2, "the previous layer and the newest");
    close(x_at(&b, ms(200)), 2.0, "the second chunk at once");
    b.push(chunk(ms(300), 3.0, 1.0), ms(300));
    assert_eq!(b.layers(), 2, "the previous layer and the newest");
    close(x_at(&b, ms(300)), 3.0, "the newest chunk at once");
    assert_eq!(b.sample(ms(300)).unwrap().gripper, 1.0);
}

#[test]
fn temporal_ensembling_weights_ramps_and_prunes_as_documented() {
    let (decay, ramp_s) = (0.5, 0.2);
    let mut b = ChunkBlender::new(Blending::TemporalEnsemble { decay, ramp_s });
    b.reset(at(0.0, 0.0), ms(0));
    b.push(chunk(ms(100), 1.0, 1.0), ms(100));
    let e = (-decay).exp();
    // The hold ramps out over 0.1–0.3 s while the chunk ramps in, weighted exp(-decay).
    close(x_at(&b, ms(100)), 0.0, "x at 0.1 s");
    // The oldest layer has no ramp-in: at 0.15 s the hold weighs 0.75 (its ramp-out only).
    let (w0, w1) = (0.75, e * 0.25);
    close(x_at(&b, ms(150)), w1 / (w0 + w1), "x at 0.15 s");
    let (w0, w1) = (0.5, e * 0.5);
    close(x_at(&b, ms(200)), w1 / (w0 + w1), "x at 0.2 s");
    close(
        b.sample(ms(200)).unwrap().gripper,
        w1 / (w0 + w1),
        "gripper",
    );
    close(x_at(&b, ms(300)), 1.0, "x at 0.3 s: the hold has ended");
    // The hold is over at 0.35 s: the next push drops it.
    b.push(chunk(ms(350), 2.0, 1.0), ms(350));
    assert_eq!(b.layers(), 2);
    // The 1 m chunk (ends at 1.1 s) with weight 1, the 2 m one ramping in, weight e · ramp.
    let mix = |w0: f64, w1: f64| 1.0 + (2.0 - 1.0) * w1 / (w0 + w1);
    close(x_at(&b, ms(450)), mix(1.0, e * 0.5), "x at 0.45 s");
    // The 1 m chunk ramps out over its last 0.2 s.
    close(x_at(&b, ms(1000)), mix(0.5, e), "x at 1 s");
    close(
        x_at(&b, ms(1100)),
        2.0,
        "x at 1.1 s: the first chunk has ended",
    );
    // A push before the first chunk's end keeps it; one after drops it.
    b.push(chunk(ms(1050), 3.0, 1.0), ms(1050));
    assert_eq!(b.layers(), 3);
    b.push(chunk(ms(1200), 4.0, 1.0), ms(1200));
    assert_eq!(b.layers(), 3, "the 1 m chunk ended at 1.1 s");
}

#[test]
fn temporal_ensembling_without_decay_is_the_plain_mean() {
    let mut b = ChunkBlender::new(Blending::TemporalEnsemble {
        decay: 0.0,
        ramp_s: 0.1,
    });
    b.reset(at(0.0, 1.0), ms(0));
    b.push(chunk(ms(0), 1.0, 1.0), ms(0));
    b.push(chunk(ms(0), 2.0, 1.0), ms(0));
    b.push(chunk(ms(0), 6.0, 1.0), ms(0));
    // At 0.5 s the hold has ramped out, the three chunks are fully in with equal weight.
    close(x_at(&b, ms(500)), 3.0, "the mean of 1, 2 and 6");
}

fn limits() -> Limits {
    Limits {
        max_twist: [0.1, 0.2, 0.3, 1.0, 2.0, 3.0],
        ..Limits::default()
    }
}

fn pose(x: f64, y: f64, z: f64, rv: Vector3<f64>) -> Pose {
    Pose::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_scaled_axis(rv),
    )
}

fn step_of(p: &Pose, q: &Pose) -> (Vector3<f64>, Vector3<f64>) {
    (
        q.translation.vector - p.translation.vector,
        (q.rotation * p.rotation.inverse()).scaled_axis(),
    )
}

fn close3(a: Vector3<f64>, b: Vector3<f64>, what: &str) {
    assert!((a - b).norm() < 1e-12, "{what}: {a:?} != {b:?}");
}

#[test]
fn the_limiter_bounds_each_axis_and_keeps_the_direction() {
    let l = limits();
    let dt = 0.01; // caps: 1, 2, 3 mm and 0.01, 0.02, 0.03 rad per step
    let mut s = StepLimiter::default();
    assert!(s.last().is_none());
    let p0 = pose(0.0, 0.0, 0.0, Vector3::zeros());
    // The first call is not bounded.
    let far = pose(0.5, 0.0, 0.0, Vector3::zeros());
    assert_eq!(s.limit(&far, &l, dt), far);
    s.reset(Some(p0));
    assert_eq!(s.last(), Some(&p0));
    // Within the caps: unchanged.
    let near = pose(0.0005, -0.001, 0.002, Vector3::new(0.005, 0.0, -0.02));
    let out = s.limit(&near, &l, dt);
    let (dp, dr) = step_of(&p0, &out);
    close3(dp, near.translation.vector, "a small step");
    close3(dr, Vector3::new(0.005, 0.0, -0.02), "a small turn");
    // 1 cm along x and y: x binds (1 mm cap, factor 0.1), y follows in proportion.
    s.reset(Some(p0));
    let out = s.limit(&pose(0.01, 0.01, 0.0, Vector3::zeros()), &l, dt);
    close3(
        step_of(&p0, &out).0,
        Vector3::new(0.001, 0.001, 0.0),
        "x binds",
    );
    // y alone binds at 2 mm, z alone at 3 mm.
    s.reset(Some(p0));
    let out = s.limit(&pose(0.0, 0.01, 0.001, Vector3::zeros()), &l, dt);
    close3(
        step_of(&p0, &out).0,
        Vector3::new(0.0, 0.002, 0.0002),
        "y binds",
    );
    s.reset(Some(p0));
    let out = s.limit(&pose(0.0, 0.0, -0.01, Vector3::zeros()), &l, dt);
    close3(
        step_of(&p0, &out).0,
        Vector3::new(0.0, 0.0, -0.003),
        "z binds",
    );
    // Rotation: 0.1 rad about x (cap 0.01) and about z (cap 0.03), bounded on their own.
    s.reset(Some(p0));
    let out = s.limit(&pose(0.0, 0.0, 0.0, Vector3::new(0.1, 0.0, 0.0)), &l, dt);
    close3(
        step_of(&p0, &out).1,
        Vector3::new(0.01, 0.0, 0.0),
        "rx binds",
    );
    s.reset(Some(p0));
    let out = s.limit(&pose(0.0, 0.0, 0.0, Vector3::new(0.0, 0.1, 0.1)), &l, dt);
    close3(
        step_of(&p0, &out).1,
        Vector3::new(0.0, 0.02, 0.02),
        "ry binds, rz follows",
    );
    s.reset(Some(p0));
    let out = s.limit(&pose(0.0, 0.0, 0.0, Vector3::new(0.0, 0.0, -0.1)), &l, dt);
    close3(
        step_of(&p0, &out).1,
        Vector3::new(0.0, 0.0, -0.03),
        "rz binds",
    );
    assert_eq!(s.last(), Some(&out), "the last output is kept");
    // The turn is measured from the previous orientation: from 0.5 rad about x, 0.505 rad is
    // within the 0.01 rad cap and reached at once; 0.6 rad is bounded to 0.51 rad.
    let turned = pose(0.0, 0.0, 0.0, Vector3::new(0.5, 0.0, 0.0));
    s.reset(Some(turned));
    let out = s.limit(&pose(0.0, 0.0, 0.0, Vector3::new(0.505, 0.0, 0.0)), &l, dt);
    close3(
        out.rotation.scaled_axis(),
        Vector3::new(0.505, 0.0, 0.0),
        "a small turn from 0.5 rad",
    );
    s.reset(Some(turned));
    let out = s.limit(&pose(0.0, 0.0, 0.0, Vector3::new(0.6, 0.0, 0.0)), &l, dt);
    close3(
        out.rotation.scaled_axis(),
        Vector3::new(0.51, 0.0, 0.0),
        "a bounded turn from 0.5 rad",
    );
}

#[test]
fn the_limiter_walks_from_its_last_output_and_passes_non_finite_targets() {
    let l = limits();
    let dt = 0.01;
    let mut s = StepLimiter::default();
    s.reset(Some(pose(0.0, 0.0, 0.0, Vector3::zeros())));
    let target = pose(0.01, 0.0, 0.0, Vector3::zeros());
    let mut xs = Vec::new();
    for _ in 0..12 {
        xs.push(s.limit(&target, &l, dt).translation.x);
    }
    for (i, x) in xs.iter().enumerate() {
        let expect = (0.001 * (i + 1) as f64).min(0.01);
        assert!((x - expect).abs() < 1e-12, "step {i}: {x} != {expect}");
    }
    // A NaN target comes back unchanged (for the clamp to hold on) and does not move the
    // limiter's state.
    let mut bad = target;
    bad.translation.y = f64::NAN;
    assert!(s.limit(&bad, &l, dt).translation.y.is_nan());
    let mut bad_r = target;
    bad_r.rotation =
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    assert!(s.limit(&bad_r, &l, dt).rotation.w.is_nan());
    assert!((s.last().unwrap().translation.x - 0.01).abs() < 1e-12);
    assert!(s.last().unwrap().translation.y.is_finite());
    assert!(s
        .last()
        .unwrap()
        .rotation
        .coords
        .iter()
        .all(|x| x.is_finite()));
    // The next finite target is bounded from the last finite output.
    let next = s.limit(&pose(0.0, 0.0, 0.0, Vector3::new(0.0, 0.0, 0.1)), &l, dt);
    close3(
        step_of(&pose(0.0, 0.0, 0.0, Vector3::zeros()), &next).1,
        Vector3::new(0.0, 0.0, 0.03),
        "the turn after a NaN target",
    );
    // reset(None): the next target is taken as it is.
    s.reset(None);
    let far = pose(1.0, 1.0, 1.0, Vector3::new(1.0, 0.0, 0.0));
    assert_eq!(s.limit(&far, &l, dt), far);
}

#[test]
fn temporal_ensembling_drops_a_layer_whose_end_is_now() {
    let mut b = ChunkBlender::new(Blending::TemporalEnsemble {
        decay: 0.5,
        ramp_s: 0.25,
    });
    b.reset(at(0.0, 1.0), ms(0));
    b.push(chunk(ms(100), 1.0, 1.0), ms(100));
    // The hold has ramped out at 0.1 s + 0.25 s: a push at exactly 0.35 s drops it.
    b.push(chunk(ms(350), 2.0, 1.0), ms(350));
    assert_eq!(b.layers(), 2);
    // The first chunk ends at 1.1 s: a push then drops it too.
    b.push(chunk(ms(1100), 3.0, 1.0), ms(1100));
    assert_eq!(b.layers(), 2);
}
