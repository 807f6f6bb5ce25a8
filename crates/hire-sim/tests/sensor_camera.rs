//! F/T sensor noise and fault injection; camera transparency.

use hire_core::Limits;
use hire_sim::{SensorConfig, SensorFaults, Sim, SimConfig, TaskKind, Truth, View};

fn idle_samples(cfg: SensorConfig, steps: usize) -> (Vec<hire_core::WrenchSample>, [u64; 3]) {
    let mut sim = Sim::new(
        TaskKind::Latch,
        4,
        SimConfig {
            sensor: cfg,
            ..Default::default()
        },
    )
    .unwrap();
    let mut cmd = Limits::default().hold(&sim.home(), 0.0);
    cmd.hold = false;
    let mut out = vec![];
    for _ in 0..steps {
        sim.step(&cmd);
        if let Some(s) = sim.poll_wrench() {
            out.push(s);
        }
    }
    (out, sim.sensor_fault_counts())
}

#[test]
fn noise_has_the_configured_sigma_at_100_hz() {
    let cfg = SensorConfig {
        bias_drift: 0.0,
        ..Default::default()
    };
    let (s, faults) = idle_samples(cfg, 10_000);
    assert_eq!(s.len(), 1000, "100 Hz for 10 s");
    assert_eq!(faults, [0, 0, 0]);
    let fx: Vec<f64> = s.iter().map(|w| w.wrench.force().x).collect();
    let mx: Vec<f64> = s.iter().map(|w| w.wrench.moment().x).collect();
    let sd = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    assert!((sd(&fx) - 0.05).abs() < 0.006, "force σ {}", sd(&fx));
    assert!((sd(&mx) - 0.003).abs() < 0.0005, "moment σ {}", sd(&mx));
}

#[test]
fn faults_are_injected_and_seeded() {
    let cfg = SensorConfig {
        faults: SensorFaults {
            dropout_prob: 0.1,
            stale_prob: 0.1,
            spike_prob: 0.05,
            spike_magnitude: 30.0,
        },
        ..Default::default()
    };
    let (a, fa) = idle_samples(cfg.clone(), 10_000);
    let (b, fb) = idle_samples(cfg, 10_000);
    assert_eq!(a, b, "same seed, same faults");
    assert_eq!(fa, fb);
    // ≈ 10 % dropouts, ≈ 9 % stale, ≈ 4 % spikes of 1000 periods.
    assert!((60..=140).contains(&fa[0]), "{fa:?}");
    assert!((50..=130).contains(&fa[1]), "{fa:?}");
    assert!((15..=70).contains(&fa[2]), "{fa:?}");
    assert_eq!(a.len() as u64, 1000 - fa[0]);
    let stale = a.windows(2).filter(|w| w[0] == w[1]).count() as u64;
    assert_eq!(stale, fa[1], "stale samples repeat the previous one");
    assert!(
        a.iter().any(|s| s.wrench.force_norm() > 20.0),
        "spikes visible"
    );
}

#[test]
fn depth_sees_through_the_transparent_object_but_intensity_does_not() {
    let sim = Sim::new(TaskKind::Transparent, 3, SimConfig::default()).unwrap();
    let Truth::Transparent(t) = sim.truth() else {
        panic!()
    };
    let img = sim.render(View::Global);
    let cam = sim.camera_pose(View::Global);
    let f = (img.height as f64 / 2.0) / (60f64.to_radians() / 2.0).tan();
    // Project the object's centre at mid height into the image.
    let o = t.object.translation.vector + nalgebra::Vector3::new(0.0, 0.0, t.height / 2.0);
    let pc = cam.inverse() * nalgebra::Point3::from(o);
    let u = (f * pc.x / pc.z + img.width as f64 / 2.0) as usize;
    let v = (f * pc.y / pc.z + img.height as f64 / 2.0) as usize;
    let depth = img.get(u, v, 0).unwrap() as f64;
    let inten = img.get(u, v, 1).unwrap();
    // The object's front surface is ≥ 2 cm nearer than its centre; the depth ray passed it.
    assert!(
        depth > pc.z + 0.01,
        "depth {depth} at object, object centre at {}",
        pc.z
    );
    // The silhouette: the object's pixel is lit differently from a bare-table pixel of the
    // same row far to the side.
    let side = img.get(2, v, 1).unwrap();
    assert!(
        (inten - side).abs() > 0.02,
        "silhouette {inten} vs table {side}"
    );
}

/// The measured twist of an arm holding still scatters with the configured σ per axis around
/// the true (near-zero) velocity; without noise it is the body's own velocity.
#[test]
fn the_measured_twist_carries_the_configured_noise() {
    let twist_at_rest = |twist_noise: [f64; 2]| {
        let mut sim = Sim::new(
            TaskKind::Latch,
            4,
            SimConfig {
                sensor: SensorConfig {
                    twist_noise,
                    ..Default::default()
                },
                ..Default::default()
            },
        )
        .unwrap();
        let mut cmd = Limits::default().hold(&sim.home(), 0.0);
        cmd.hold = false;
        (0..2000)
            .map(|_| {
                sim.step(&cmd);
                *sim.robot_state().tcp_twist.as_vector()
            })
            .collect::<Vec<_>>()
    };
    let rms = |v: &[nalgebra::Vector6<f64>], i: usize| {
        (v.iter().map(|t| t[i] * t[i]).sum::<f64>() / v.len() as f64).sqrt()
    };
    let quiet = twist_at_rest([0.0, 0.0]);
    let noisy = twist_at_rest([0.002, 0.01]);
    for i in 0..6 {
        let sigma = if i < 3 { 0.002 } else { 0.01 };
        assert!(
            rms(&quiet, i) < 0.05 * sigma,
            "axis {i}: {}",
            rms(&quiet, i)
        );
        let r = rms(&noisy, i);
        assert!(
            (r - sigma).abs() < 0.15 * sigma,
            "axis {i}: rms {r}, σ {sigma}"
        );
    }
    assert!(SimConfig {
        sensor: SensorConfig {
            twist_noise: [-0.001, 0.0],
            ..Default::default()
        },
        ..Default::default()
    }
    .validate()
    .unwrap_err()
    .to_string()
    .contains("sensor.twist_noise[0]"));
}
