//! Latch: expert stages, precision metrics, and the three wrench signatures of paper Fig. 5.

use hire_core::dataset::Episode;
use hire_sim::expert::{ExpertConfig, Fault};
use hire_sim::signatures::{latch_polar_wrench, PolarWrench};
use hire_sim::testing::expert_episode;
use hire_sim::{SimConfig, TaskKind};

fn episode(seed: u64, fault: Option<Fault>) -> Episode {
    run(
        seed,
        &ExpertConfig {
            fault,
            recovery_prob: 0.0,
            ..Default::default()
        },
    )
}

fn run(seed: u64, ecfg: &ExpertConfig) -> Episode {
    expert_episode(TaskKind::Latch, seed, &SimConfig::default(), ecfg).unwrap()
}

fn stage_t(ep: &Episode, name: &str) -> f64 {
    ep.meta
        .stages
        .iter()
        .find(|s| s.name == name)
        .and_then(|s| s.t)
        .unwrap()
        .as_secs_f64()
}

#[test]
fn expert_passes_every_stage_with_sane_metrics() {
    for seed in [11, 12, 13] {
        let ep = episode(seed, None);
        assert!(
            ep.meta.stages.iter().all(|s| s.success),
            "seed {seed}: {:?}",
            ep.meta.stages
        );
        let m = &ep.meta.metrics;
        assert!(m["latch.contact_retention_pct"] > 95.0, "{m:?}");
        assert!(m["latch.normal_force_rmse_n"] < 0.5, "{m:?}");
        assert!(m["latch.radial_rmse_mm"] < 2.0, "{m:?}");
        assert!(m["latch.angular_rmse_deg"] < 3.0, "{m:?}");
        // The handle ends on its stop, on its pivot and upright: after the quarter turn the
        // cross looks as it did (the aliased return-home state relies on it).
        assert!((m["latch.final_angle_deg"] - 90.0).abs() < 0.1, "{m:?}");
        assert!(m["latch.final_drift_mm"] < 0.01, "{m:?}");
        assert!(m["latch.final_tilt_deg"] < 0.01, "{m:?}");
        assert!(m["latch.radial_force_p95_n"].is_finite());
        assert!((m["latch.final_angle_deg"] - 90.0).abs() < 1.0);
        // One contact interval, rotation manifold with its pivot.
        assert_eq!(ep.intervals.len(), 1);
        assert_eq!(ep.intervals[0].manifold, "rotation");
        assert!(ep.intervals[0].manifold_params.contains_key("pivot_x"));
        // Aliased decision points before (label 0) and after (label 1) the turn, both settled
        // (`DECISION_MAX_ANGULAR_SPEED`: the tool yaw, which turned with the handle, has 1 s
        // at the return hover to stop).
        let labels: Vec<usize> = ep
            .reasoner
            .iter()
            .filter_map(|r| r.decision.as_ref().map(|d| d.label))
            .collect();
        assert!(labels.contains(&0), "seed {seed}: {labels:?}");
        assert!(labels.contains(&1), "seed {seed}: {labels:?}");
    }
}

fn window(p: &[PolarWrench], t0: f64, t1: f64) -> Vec<PolarWrench> {
    p.iter()
        .filter(|s| s.t >= t0 && s.t <= t1)
        .cloned()
        .collect()
}

#[test]
fn end_stop_is_tangential_dominant_with_weak_radial() {
    let ep = episode(11, None);
    let p = latch_polar_wrench(&ep);
    let t = stage_t(&ep, "end-stop");
    let w = window(&p, t - 0.05, t + 0.4);
    let peak = w
        .iter()
        .max_by(|a, b| a.tangential.abs().total_cmp(&b.tangential.abs()))
        .unwrap();
    let rot = window(&p, t - 2.0, t - 0.5);
    let mean_tan = rot.iter().map(|s| s.tangential.abs()).sum::<f64>() / rot.len() as f64;
    assert!(
        peak.tangential.abs() > 3.0 * mean_tan,
        "peak {peak:?}, rotation mean {mean_tan}"
    );
    assert!(
        peak.tangential.abs() > 2.0 * peak.radial.abs(),
        "end-stop peak {peak:?}"
    );
}

#[test]
fn inner_obstruction_is_radial_dominant() {
    let ep = episode(11, Some(Fault::LatchInwardDrift));
    let p = latch_polar_wrench(&ep);
    let t_end = stage_t(&ep, "end-stop");
    let during = window(&p, 0.0, t_end - 0.1);
    let peak = during
        .iter()
        .max_by(|a, b| a.radial.abs().total_cmp(&b.radial.abs()))
        .unwrap();
    assert!(peak.radial > 2.5, "inward obstruction peak {peak:?}");
    assert!(
        peak.radial.abs() > 1.5 * peak.tangential.abs(),
        "obstruction peak {peak:?}"
    );
}

#[test]
fn outward_contact_loss_is_a_rapid_tangential_decay() {
    let ep = episode(11, Some(Fault::LatchOutwardDrift));
    let p = latch_polar_wrench(&ep);
    // Find the first 10 ms step where |tangential| falls from a pushing level (mean of the
    // previous 100 ms > 0.5 N) to below 30 % of it within 60 ms while still pressing the plate.
    let mut found = None;
    for i in 10..p.len().saturating_sub(6) {
        let before: f64 = p[i - 10..i].iter().map(|s| s.tangential.abs()).sum::<f64>() / 10.0;
        if before < 0.5 || p[i].normal < 2.0 {
            continue;
        }
        if let Some(j) =
            (i..i + 6).find(|&j| p[j].tangential.abs() < 0.3 * before && p[j].normal > 2.0)
        {
            found = Some((p[i].t, p[j].t, before));
            break;
        }
    }
    let (t0, t1, before) = found.expect("no rapid tangential decay under a sustained normal load");
    assert!(t1 - t0 <= 0.06, "decay took {} s from {before} N", t1 - t0);
    // The expert recovers: the end-stop is still reached.
    assert!(
        ep.meta.stages.iter().all(|s| s.success),
        "{:?}",
        ep.meta.stages
    );
}

fn episode_with_detour(seed: u64, prob: f64) -> Episode {
    run(
        seed,
        &ExpertConfig {
            recovery_prob: 0.0,
            approach_offset_prob: prob,
            ..Default::default()
        },
    )
}

#[test]
fn an_approach_detour_is_corrected_at_hover_height_and_labelled_as_the_correction() {
    for seed in [3, 4, 5] {
        let ep = episode_with_detour(seed, 1.0);
        assert!(
            ep.meta.stages.iter().all(|s| s.success),
            "seed {seed}: {:?}",
            ep.meta.stages
        );
        // Where the expert touched down (the first contact interval's entry) and where it
        // first waited at hover height before that.
        let entry = ep.intervals[0].entry.tcp_pose.translation.vector;
        let hover_samples: Vec<_> = ep
            .reasoner
            .iter()
            .filter(|r| r.obs.t < ep.intervals[0].start)
            .filter(|r| (r.obs.tcp_pose.translation.vector.z - 0.035).abs() < 0.002)
            .filter(|r| r.obs.tcp_twist.v.fixed_rows::<3>(0).norm() < 0.005)
            .collect();
        let first = hover_samples.first().expect("a wait at hover height");
        let off = (first.obs.tcp_pose.translation.vector - entry).xy().norm();
        assert!(
            (0.003..0.018).contains(&off),
            "seed {seed}: first hover {off} m from the touch-down"
        );
        // The label there is the correction: its last waypoint is closer to the touch-down
        // point than the robot is, by most of the offset.
        let goal = first.target.end_position().unwrap();
        let left = (goal - entry).xy().norm();
        assert!(
            left < 0.4 * off,
            "seed {seed}: label leaves {left} m of {off} m"
        );
    }
}

#[test]
fn an_episode_without_a_detour_is_the_episode_of_before_the_option() {
    // With probability 0.5 some seeds draw no detour; those must equal the episode with the
    // option off (the detour is drawn after every other draw).
    let mut same = 0;
    for seed in 20..26 {
        let a = episode_with_detour(seed, 0.0);
        let b = episode_with_detour(seed, 0.5);
        if a.wrench == b.wrench {
            assert!(a
                .reasoner
                .iter()
                .zip(&b.reasoner)
                .all(|(x, y)| x.target == y.target));
            same += 1;
        }
    }
    assert!((1..6).contains(&same), "{same} of 6 seeds without a detour");
}

#[test]
fn expert_settings_written_before_the_detour_option_read_as_no_detour() {
    let old: ExpertConfig =
        serde_json::from_str(r#"{"noise": 1.0, "recovery_prob": 0.2, "fault": null}"#).unwrap();
    assert_eq!(old.approach_offset_prob, 0.0);
    assert_eq!(ExpertConfig::default().approach_offset_prob, 0.0);
}
