//! Config errors name the file, the key path and what was expected; unknown plugin types list
//! the registered ones; overlays and `extends` merge as documented.

use hire_core::config::{ConfigDoc, PartConfig};
use hire_core::registry::{ArbiterPlugin, ResamplerPlugin};
use hire_core::{
    Authority, AuthorityArbiter, Instant, PooledHistory, Resampler, WrenchLog, WrenchSample,
};
use serde::Deserialize;
use std::time::Duration;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TestParams {
    onset_n: f64,
    #[serde(default)]
    hold_ms: u32,
}

struct TestArbiter(TestParams);
impl AuthorityArbiter for TestArbiter {
    fn update(&mut self, s: &WrenchSample) -> Authority {
        if s.wrench.force_norm() > self.0.onset_n {
            Authority::Executor
        } else {
            Authority::Reasoner
        }
    }
    fn authority(&self) -> Authority {
        Authority::Reasoner
    }
    fn request_release(&mut self) {}
    fn reset(&mut self) {}
}

hire_core::register_arbiter!("cfg-test-threshold", "test arbiter", |part| {
    Ok(Box::new(TestArbiter(part.params()?)))
});

struct Null;
impl Resampler for Null {
    fn resample(&self, _: &WrenchLog, _: Instant, _: Duration) -> PooledHistory {
        PooledHistory::empty(0, 25.0)
    }
    fn rate_hz(&self) -> f64 {
        25.0
    }
}
hire_core::register_resampler!("cfg-test-null", "test resampler", |_| Ok(Box::new(Null)));

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn unknown_type_lists_the_registered_choices_and_names_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "policy.toml",
        "[policy.arbiter]\ntype = \"cfg-test-treshold\"\nonset_n = 2.0\n",
    );
    let doc = ConfigDoc::load(&p).unwrap();
    let err = ArbiterPlugin::build(&doc.part("policy.arbiter").unwrap())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("policy.toml"), "{err}");
    assert!(err.contains("policy.arbiter.type"), "{err}");
    assert!(err.contains("`cfg-test-treshold`"), "{err}");
    assert!(
        err.contains("`cfg-test-threshold`"),
        "lists registered names: {err}"
    );
    assert!(err.contains("register_arbiter!"), "says how to fix: {err}");
}

#[test]
fn misspelled_key_names_the_key_and_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "hire.toml",
        "[policy.arbiter]\ntype = \"cfg-test-threshold\"\nonset_nn = 2.0\n",
    );
    let doc = ConfigDoc::load(&p).unwrap();
    let err = ArbiterPlugin::build(&doc.part("policy.arbiter").unwrap())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("hire.toml"), "{err}");
    assert!(err.contains("policy.arbiter"), "{err}");
    assert!(err.contains("onset_nn"), "names the bad key: {err}");
}

#[test]
fn wrong_type_names_the_key_path_and_the_expected_type() {
    let doc = ConfigDoc::from_str(
        "[policy.arbiter]\ntype = \"cfg-test-threshold\"\nonset_n = \"two\"\n",
        "x.toml",
    )
    .unwrap();
    let err = ArbiterPlugin::build(&doc.part("policy.arbiter").unwrap())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("policy.arbiter.onset_n"), "{err}");
    assert!(err.contains("f64") || err.contains("float"), "{err}");
}

#[test]
fn missing_type_and_non_table_parts_are_explained() {
    let doc = ConfigDoc::from_str("[policy.arbiter]\nonset_n = 2.0\nonset_n = 3.0\n", "y.toml");
    // A duplicate key is a TOML syntax error, reported with the file name.
    let err = doc.err().unwrap().to_string();
    assert!(
        err.contains("y.toml") && err.contains("invalid TOML"),
        "{err}"
    );

    let doc = ConfigDoc::from_str(
        "[policy]\nresampler = 3\n[policy.arbiter]\nonset_n = 2.0\n",
        "y.toml",
    )
    .unwrap();
    let e1 = doc.part("policy.arbiter").err().unwrap().to_string();
    assert!(e1.contains("missing `type"), "{e1}");
    let e2 = doc.part("policy.resampler").err().unwrap().to_string();
    assert!(
        e2.contains("expected a table") && e2.contains("integer"),
        "{e2}"
    );
    let e3 = doc.part("policy.controller").err().unwrap().to_string();
    assert!(
        e3.contains("policy.controller") && e3.contains("missing"),
        "{e3}"
    );
}

#[test]
fn ablation_overlay_via_extends_reports_the_overlay_file_for_its_keys() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "hire.toml",
        "[policy.arbiter]\ntype = \"cfg-test-threshold\"\nonset_n = 2.0\nhold_ms = 20\n[policy.resampler]\ntype = \"cfg-test-null\"\n",
    );
    std::fs::create_dir(dir.path().join("ablations")).unwrap();
    let p = write(
        &dir.path().join("ablations"),
        "strict.toml",
        "extends = \"../hire.toml\"\n[policy.arbiter]\nonset_n = \"high\"\n",
    );
    let doc = ConfigDoc::load(&p).unwrap();
    // Inherited key keeps its value; the overlay's key wins.
    assert_eq!(
        doc.get_value("policy.arbiter.hold_ms")
            .and_then(|v| v.as_integer()),
        Some(20)
    );
    assert!(doc
        .source_of("policy.arbiter.hold_ms")
        .ends_with("hire.toml"));
    assert!(doc
        .source_of("policy.arbiter.onset_n")
        .ends_with("strict.toml"));
    // The error for the overlay's bad value names the overlay file.
    let err = ArbiterPlugin::build(&doc.part("policy.arbiter").unwrap())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("strict.toml") && err.contains("policy.arbiter.onset_n"),
        "{err}"
    );
    // The inherited part still builds.
    assert!(ResamplerPlugin::build(&doc.part("policy.resampler").unwrap()).is_ok());
}

#[test]
fn typed_sections_deny_unknown_fields() {
    let doc = ConfigDoc::from_str(
        "[limits]\nmax_wrench = [15.0, 15.0, 15.0, 1.5, 1.5, 1.5]\nmax_twist = [0.25, 0.25, 0.25, 1.0, 1.0, 1.0]\nmax_delta_perp = 0.005\nmax_rho_rate = 0.05\nmax_acc = [2.0, 5.0]\nmax_jerk = 3.0\n",
        "limits.toml",
    )
    .unwrap();
    let err = doc
        .get::<hire_core::Limits>("limits")
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("limits.toml") && err.contains("max_jerk"),
        "{err}"
    );
    let ok = PartConfig::parse("type = \"cfg-test-threshold\"\nonset_n = 1.0").unwrap();
    let p: TestParams = ok.params().unwrap();
    assert_eq!((p.onset_n, p.hold_ms), (1.0, 0));
}

#[test]
fn cli_style_set_overrides_and_names_its_source() {
    let mut doc = ConfigDoc::from_str("[train]\nsteps = 10\n", "base.toml").unwrap();
    doc.set("train.steps", toml::Value::Integer(99), "--set")
        .unwrap();
    assert_eq!(doc.get::<i64>("train.steps").unwrap(), 99);
    assert_eq!(doc.source_of("train.steps"), "--set");
    let err = doc
        .set("train.steps.inner", toml::Value::Integer(1), "--set")
        .err()
        .unwrap();
    assert!(err.to_string().contains("expected a table"), "{err}");
}

#[test]
fn swapping_a_part_type_in_an_overlay_drops_the_old_parameters() {
    let base = ConfigDoc::from_str(
        "[policy.resampler]\ntype = \"peak-preserving\"\nwindow_s = 20.0\n[policy.arbiter]\ntype = \"a\"\nx = 1\n",
        "hire.toml",
    )
    .unwrap();
    let over = ConfigDoc::from_str(
        "[policy.resampler]\ntype = \"shuffled\"\nseed = 3\n[policy.arbiter]\ny = 2\n",
        "shuffled.toml",
    )
    .unwrap();
    let doc = base.overlaid(&over);
    let r = doc.part("policy.resampler").unwrap();
    assert_eq!(r.type_name, "shuffled");
    assert!(r.params.get("window_s").is_none(), "{:?}", r.params);
    assert_eq!(r.params.get("seed").and_then(|v| v.as_integer()), Some(3));
    // Same type (or no type in the overlay): keys merge.
    let a = doc.part("policy.arbiter").unwrap();
    assert_eq!(a.params.len(), 2);
}
