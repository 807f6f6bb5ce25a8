//! HIRE's method, as the configs drive it: the typed `[policy.executor]` settings of
//! `configs/hire.toml` and its overlays, and errors that name the key.

mod common;

use hire_bench::config::Experiment;
use hire_ime::method::{CceMode, ImeParams, ProjectionMode};
use hire_ime::network::RhoReference;

fn exp() -> Experiment {
    Experiment::new(common::configs_dir())
}

fn ime(ablation: Option<&str>) -> ImeParams {
    let m = exp().method("hire", ablation).unwrap();
    ImeParams::from_parts(&m.parts).unwrap().unwrap()
}

fn err_with(key: &str, value: toml::Value) -> String {
    let mut m = exp().method("hire", None).unwrap();
    m.parts
        .get_mut("executor")
        .unwrap()
        .params
        .insert(key.into(), value);
    ImeParams::from_parts(&m.parts).unwrap_err().to_string()
}

#[test]
fn executor_ablations_come_from_the_config() {
    let hire = ime(None).ablation();
    assert!(!hire.no_cce && !hire.no_wrench_regulation);
    assert!(
        ime(Some("no-wrench-regulation"))
            .ablation()
            .no_wrench_regulation
    );
    let no_cce = ime(Some("no-cce"));
    assert_eq!(no_cce.cce, CceMode::Zero);
    assert!(no_cce.ablation().no_cce && !no_cce.ablation().no_wrench_regulation);
    assert_eq!(
        ime(Some("no-manifold")).projection,
        ProjectionMode::BoxClamp
    );
    assert_eq!(ime(None).projection, ProjectionMode::ManifoldQp);
}

#[test]
fn cce_delays_come_from_the_config_and_bad_ones_name_the_key() {
    assert!(
        !ime(None).cce_delays_s.is_empty(),
        "configs/hire.toml sets cce_delays_s"
    );
    let e = err_with(
        "cce_delays_s",
        toml::Value::Array(vec![toml::Value::Float(1.0), toml::Value::Float(-2.0)]),
    );
    assert!(e.contains("cce_delays_s") && e.contains("-2"), "{e}");
    assert!(e.contains("hire.toml"), "names the file: {e}");
    let e = err_with("transition_boost", toml::Value::Float(-1.0));
    assert!(e.contains("transition_boost") && e.contains("≥ 0"), "{e}");
    let e = err_with("rho_scale", toml::Value::Float(0.0));
    assert!(e.contains("rho_scale") && e.contains("RMS"), "{e}");
    let e = err_with("loss_release", toml::Value::Float(f64::NAN));
    assert!(e.contains("loss_release"), "{e}");
}

#[test]
fn enum_settings_deserialize_themselves_and_unknown_values_name_the_key() {
    let p = ime(None);
    let cfg = p.net_config(1, 128);
    assert!(!cfg.release_head && cfg.rho_reference == RhoReference::Current);
    let on = ime(Some("learned-release")).net_config(1, 128);
    assert!(on.release_head && on.release_window_s > 0.0);
    assert_eq!(
        ime(Some("entry-rho")).net_config(1, 128).rho_reference,
        RhoReference::Entry
    );
    for (key, bad, want) in [
        ("rho_reference", "now", "current"),
        ("cce", "frozen", "latched"),
        ("projection", "clip", "box-clamp"),
        ("visual", "vit", "small-cnn"),
    ] {
        let e = err_with(key, toml::Value::String(bad.into()));
        assert!(e.contains(key) && e.contains(want), "{key}: {e}");
    }
    let e = err_with("typo_key", toml::Value::Boolean(true));
    assert!(e.contains("typo_key"), "{e}");
}

#[test]
fn release_settings_are_checked_only_where_the_head_is_on() {
    let mut m = exp().method("hire", None).unwrap();
    let part = m.parts.get_mut("executor").unwrap();
    part.params
        .insert("release_window_s".into(), toml::Value::Float(0.0));
    assert!(ImeParams::from_parts(&m.parts).is_ok());
    let part = m.parts.get_mut("executor").unwrap();
    part.params
        .insert("release_head".into(), toml::Value::Boolean(true));
    let e = ImeParams::from_parts(&m.parts).unwrap_err().to_string();
    assert!(
        e.contains("release_window_s") && e.contains("hire.toml"),
        "{e}"
    );
}

#[test]
fn hire_is_found_by_the_registry_and_checks_its_whole_config() {
    hire_bench::link_plugins();
    let m = exp().method("hire", None).unwrap();
    hire_bench::method::check(&m).unwrap();
    let mut bad = m.clone();
    bad.parts.get_mut("executor").unwrap().type_name = "rdp-fast".into();
    let e = hire_bench::method::check(&bad).unwrap_err().to_string();
    assert!(e.contains("rdp-fast") && e.contains("ime"), "{e}");
    let mut bad = m.clone();
    bad.parts
        .get_mut("reasoner")
        .unwrap()
        .params
        .insert("widht".into(), toml::Value::Integer(3));
    let e = hire_bench::method::check(&bad).unwrap_err().to_string();
    assert!(e.contains("widht"), "{e}");
}
