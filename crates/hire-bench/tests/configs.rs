//! Every config under configs/ parses; errors name the file and key.

mod common;

use hire_bench::config::{Experiment, TASKS};
use std::path::Path;

#[test]
fn every_config_parses() {
    let exp = Experiment::new(common::configs_dir());
    let files = exp.all_files();
    let mut checked = 0;
    let mut overlays = 0;
    let mut profiles = 0;
    for f in &files {
        let rel = f.strip_prefix(&exp.dir).unwrap();
        let stem = f.file_stem().unwrap().to_string_lossy().to_string();
        let parent = rel.parent().and_then(Path::to_str).unwrap_or("");
        match parent {
            "" if stem == "hire" => {
                let m = exp.method("hire", None).unwrap();
                for t in TASKS {
                    assert!(m.manifold(t).is_some(), "hire has a manifold for {t}");
                }
                assert_eq!(m.part("encoder").unwrap().type_name, "force-perceiver");
                assert_eq!(m.part("resampler").unwrap().type_name, "peak-preserving");
                assert_eq!(m.part("controller").unwrap().type_name, "selection-hybrid");
                assert_eq!(m.part("arbiter").unwrap().type_name, "contact-hysteresis");
                assert_eq!(m.manifold("latch").unwrap().type_name, "rotation");
            }
            "baselines" => {
                let m = exp
                    .method(&stem, None)
                    .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                assert_eq!(m.meta.name, stem);
                assert!(m.meta.reference.is_some(), "{stem} names its paper");
            }
            "ablations" => {
                let m = exp
                    .method("hire", Some(&stem))
                    .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                assert_eq!(m.ablation.as_ref().unwrap().name, stem);
                assert_eq!(m.meta.name, "hire", "an overlay of hire.toml");
            }
            "profiles" => {
                let p = exp
                    .profile(&stem)
                    .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                assert_eq!(p.profile.name, stem);
                for m in &p.matrix.methods {
                    exp.method(m, None).unwrap();
                }
                for a in &p.matrix.ablations {
                    exp.method("hire", Some(a)).unwrap();
                }
                profiles += 1;
            }
            "base" => {
                // Blocks other configs lay underneath: not a method, never loaded alone.
                assert!(
                    ["common", "backbone", "reasoner-only"].contains(&stem.as_str()),
                    "{}",
                    f.display()
                );
            }
            "overlays" => {
                // Sim overlays (evaluation layouts), each outside the training distribution.
                let o = hire_bench::overlay::SimOverlay::load(f)
                    .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                assert!(!o.scene.is_default(), "{}", f.display());
                overlays += 1;
            }
            other => panic!("unexpected config {} in `{other}`", f.display()),
        }
        checked += 1;
    }
    let (methods, ablations) = (exp.methods().unwrap(), exp.ablations().unwrap());
    assert_eq!(
        checked,
        methods.len() + ablations.len() + 3 + profiles + overlays,
        "{files:?}"
    );
}

#[test]
fn the_configs_dir_is_the_list_in_the_papers_order() {
    hire_bench::link_plugins();
    let exp = Experiment::new(common::configs_dir());
    assert_eq!(
        exp.methods().unwrap(),
        [
            "vision-only",
            "naive-force",
            "ta-vla",
            "forcevla",
            "fm-vla",
            "rdp",
            "force-policy",
            "hire"
        ]
    );
    let ablations = exp.ablations().unwrap();
    assert_eq!(
        ablations[..7],
        [
            "shuffled-history",
            "no-forecast",
            "no-manifold",
            "current-wrench",
            "vision-only",
            "no-cce",
            "no-wrench-regulation"
        ]
    );
    // Every method's reasoner type is a registered method: the registry trains it.
    let registered = hire_core::method::MethodPlugin::names();
    for m in exp.methods().unwrap() {
        let cfg = exp.method(&m, None).unwrap();
        let r = &cfg.parts["reasoner"].type_name;
        assert!(
            registered.contains(&r.as_str()),
            "{m}: `{r}` is not registered"
        );
    }
}

#[test]
fn shared_blocks_are_defined_once_and_reach_every_method() {
    let exp = Experiment::new(common::configs_dir());
    let hire = exp.method("hire", None).unwrap();
    for m in exp.methods().unwrap() {
        let cfg = exp.method(&m, None).unwrap();
        assert_eq!(cfg.limits, hire.limits, "{m}: limits");
        assert_eq!(cfg.train.batch_size, hire.train.batch_size, "{m}: budget");
        assert!(
            cfg.doc
                .source_of("policy.limits.max_wrench")
                .ends_with("base/common.toml"),
            "{m}"
        );
        let width = cfg.doc.source_of("policy.reasoner.width");
        assert!(width.ends_with("base/backbone.toml"), "{m}: {width}");
    }
}

#[test]
fn ablations_change_what_they_say() {
    let exp = Experiment::new(common::configs_dir());
    let nm = exp.method("hire", Some("no-manifold")).unwrap();
    assert!(TASKS
        .iter()
        .all(|t| nm.manifold(t).unwrap().type_name == "cartesian"));
    assert!(nm
        .doc
        .source_of("policy.manifold.latch.type")
        .ends_with("no-manifold.toml"));
    assert!(nm
        .doc
        .source_of("policy.reasoner.window_s")
        .ends_with("hire.toml"));
    let sh = exp.method("hire", Some("shuffled-history")).unwrap();
    assert_eq!(sh.part("resampler").unwrap().type_name, "shuffled");
    // No clock: HIRE and every Fig. 3 history condition fill the window before the start.
    let free = Some(toml::Value::String("free-space".into()));
    let hire = exp.method("hire", None).unwrap();
    assert_eq!(
        hire.part("resampler").unwrap().params.get("pre_start"),
        free.as_ref()
    );
    let co = exp.method("hire", Some("clock-only")).unwrap();
    assert_eq!(co.part("resampler").unwrap().type_name, "clock-only");
    for m in [&sh, &co] {
        let inner = m.part("resampler").unwrap().params.get("inner").cloned();
        let pre = inner.as_ref().and_then(|t| t.get("pre_start")).cloned();
        assert_eq!(pre, free, "{:?}", m.part("resampler"));
    }
    let cw = exp.method("hire", Some("current-wrench")).unwrap();
    assert_eq!(cw.part("encoder").unwrap().type_name, "current-wrench");
    let lr = exp.method("hire", Some("learned-release")).unwrap();
    assert_eq!(
        lr.part("executor").unwrap().params.get("release_head"),
        Some(&toml::Value::Boolean(true))
    );
    let entry = exp.method("hire", Some("entry-rho")).unwrap();
    assert_eq!(
        entry.part("executor").unwrap().params.get("rho_reference"),
        Some(&toml::Value::String("entry".into()))
    );
    assert_eq!(
        exp.method("hire", None)
            .unwrap()
            .part("executor")
            .unwrap()
            .params
            .get("release_head"),
        Some(&toml::Value::Boolean(false))
    );
    let quick = exp.profile("quick").unwrap();
    let paper = exp.profile("paper").unwrap();
    assert_eq!(
        (
            paper.profile.demos_per_task,
            paper.profile.rollouts_per_task
        ),
        (300, 30)
    );
    assert_eq!(
        paper.profile.unseen_objects * paper.profile.unseen_rollouts_per_object,
        20
    );
    assert_eq!(paper.matrix.methods.len(), 8);
    // The paper's seven ablations; our variants (`learned-release`, `entry-rho`) run on demand.
    assert_eq!(paper.matrix.ablations.len(), 7);
    assert!(paper
        .matrix
        .ablations
        .iter()
        .all(|a| exp.ablations().unwrap()[..7].contains(a)));
    assert!(quick.profile.demos_per_task < paper.profile.demos_per_task);
}

#[test]
fn errors_name_the_file_and_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::create_dir_all(d.join("ablations")).unwrap();
    std::fs::create_dir_all(d.join("profiles")).unwrap();
    let hire = std::fs::read_to_string(common::configs_dir().join("hire.toml")).unwrap();
    std::fs::write(d.join("hire.toml"), &hire).unwrap();
    std::fs::create_dir_all(d.join("base")).unwrap();
    for f in ["common.toml", "backbone.toml"] {
        std::fs::copy(
            common::configs_dir().join("base").join(f),
            d.join("base").join(f),
        )
        .unwrap();
    }
    let exp = Experiment::new(d);
    std::fs::write(d.join("ablations/typo.toml"), "extends = \"../hire.toml\"\n[ablation]\nname = \"typo\"\ndisplay = \"x\"\nsummary = \"x\"\n[train]\nbatch_sise = 4\n").unwrap();
    let e = exp.method("hire", Some("typo")).unwrap_err().to_string();
    assert!(
        e.contains("typo.toml") && e.contains("train.batch_sise"),
        "{e}"
    );
    std::fs::write(d.join("ablations/bad-part.toml"), "extends = \"../hire.toml\"\n[ablation]\nname = \"bad-part\"\ndisplay = \"x\"\nsummary = \"x\"\n[policy.planner]\ntype = \"x\"\n").unwrap();
    let e = exp
        .method("hire", Some("bad-part"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad-part.toml") && e.contains("policy.planner"),
        "{e}"
    );
    std::fs::write(d.join("ablations/bad-limits.toml"), "extends = \"../hire.toml\"\n[ablation]\nname = \"bad-limits\"\ndisplay = \"x\"\nsummary = \"x\"\n[policy.limits]\nmax_delta_perp = \"big\"\n").unwrap();
    let e = exp
        .method("hire", Some("bad-limits"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad-limits.toml") && e.contains("policy.limits.max_delta_perp"),
        "{e}"
    );
    std::fs::write(d.join("profiles/p.toml"), "[profile]\nname = \"p\"\ndemos_per_task = 1\nrollouts_per_task = 1\nunseen_objects = 0\nunseen_rollouts_per_object = 0\ntrain_steps = 1\nmax_episode_s = 1.0\nseeds = [0]\n[matrix]\nmethods = []\ntasks = [\"kitchen\"]\n").unwrap();
    let e = exp.profile("p").unwrap_err().to_string();
    assert!(
        e.contains("p.toml") && e.contains("matrix.tasks") && e.contains("kitchen"),
        "{e}"
    );
    let p = "[profile]\nname = \"p\"\ndemos_per_task = 1\nrollouts_per_task = 2\nunseen_objects = 0\nunseen_rollouts_per_object = 0\ntrain_steps = 1\nmax_episode_s = 1.0\nseeds = [0]\n[matrix]\nmethods = []\ntasks = []\n";
    std::fs::write(
        d.join("profiles/p.toml"),
        p.replace("seeds", "decision_episodes = 0\nseeds"),
    )
    .unwrap();
    let e = exp.profile("p").unwrap_err().to_string();
    assert!(
        e.contains("p.toml") && e.contains("profile.decision_episodes"),
        "{e}"
    );
    std::fs::write(
        d.join("profiles/p.toml"),
        p.replace("seeds", "decision_episodes = 7\nseeds"),
    )
    .unwrap();
    assert_eq!(
        exp.profile("p").unwrap().profile.decision_episode_count(),
        7
    );
    std::fs::write(d.join("profiles/p.toml"), p).unwrap();
    assert_eq!(
        exp.profile("p").unwrap().profile.decision_episode_count(),
        2
    );
    let e = exp.method("nope", None).unwrap_err().to_string();
    assert!(e.contains("nope.toml") && e.contains("hire"), "{e}");
    let e = exp.method("rdp", Some("no-cce")).unwrap_err().to_string();
    assert!(e.contains("applies to `hire` only"), "{e}");
}

#[test]
fn registry_parts_name_linked_plugins_with_valid_parameters() {
    hire_bench::link_plugins();
    let exp = Experiment::new(common::configs_dir());
    let mut cfgs = vec![];
    for m in exp.methods().unwrap() {
        cfgs.push(exp.method(&m, None).unwrap());
    }
    for a in exp.ablations().unwrap() {
        cfgs.push(exp.method("hire", Some(&a)).unwrap());
    }
    for c in &cfgs {
        let done = hire_bench::config::check_plugins(c)
            .unwrap_or_else(|e| panic!("{}: {e}", c.doc.name()));
        assert!(
            done.iter().any(|d| d.starts_with("controller = ")),
            "{done:?}"
        );
    }
    let hire = exp.method("hire", None).unwrap();
    assert_eq!(hire_bench::config::check_plugins(&hire).unwrap().len(), 7);
    // A misspelt type is caught with the file, key and the registered names.
    let mut bad = hire.clone();
    bad.parts.get_mut("arbiter").unwrap().type_name = "contact-hysteresys".into();
    let e = hire_bench::config::check_plugins(&bad)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("hire.toml")
            && e.contains("policy.arbiter.type")
            && e.contains("contact-hysteresis"),
        "{e}"
    );
}
