//! `vision-only`, `naive-force`, `ta-vla`: config mapping, the TA-VLA projector, gradients.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use hire_baselines::isr_family::{
    ta_vla_config, variant_config, IsrVariant, TaVlaProjector, TaVlaProjectorParams,
};
use hire_baselines::MethodPlugin;
use hire_core::config::{ConfigDoc, PartConfig};
use hire_core::{HistoryEncoder, HistoryTensors};
use hire_isr::model::FlowNoise;
use hire_isr::{synthetic, IsrConfig, IsrDataset, IsrModel};
use std::collections::BTreeMap;

fn parts(file: &str) -> BTreeMap<String, PartConfig> {
    let path = format!(
        "{}/../../configs/baselines/{file}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let doc = ConfigDoc::load(&path).unwrap();
    let mut m = BTreeMap::new();
    m.insert("reasoner".to_string(), doc.part("policy.reasoner").unwrap());
    m
}

#[test]
fn all_five_methods_are_registered_with_summaries() {
    let names = MethodPlugin::names();
    for n in ["vision-only", "naive-force", "ta-vla", "forcevla", "fm-vla"] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
    let list = MethodPlugin::list().unwrap();
    assert!(list.iter().all(|p| !p.summary.is_empty()));
    // Every shipped config passes its method's check.
    for n in ["vision-only", "naive-force", "ta-vla", "forcevla", "fm-vla"] {
        let p = parts(n);
        MethodPlugin::build(&p["reasoner"])
            .unwrap()
            .check(&p)
            .unwrap();
    }
}

#[test]
fn variants_map_like_the_isr_pipeline() {
    let v = variant_config(IsrVariant::VisionOnly, &parts("vision-only"), 3).unwrap();
    assert_eq!(v.encoder.get("type").and_then(|t| t.as_str()), Some("none"));
    assert!(!v.obs.state_wrench);
    assert_eq!(v.forecast.lambda, 0.0);
    assert_eq!(
        (v.window_s, v.seed, v.expert.horizon, v.expert.layers),
        (20.0, 3, 10, 2)
    );
    assert_eq!(
        v.backbone.get("width").and_then(|t| t.as_integer()),
        Some(64)
    );
    let n = variant_config(IsrVariant::NaiveForce, &parts("naive-force"), 3).unwrap();
    assert!(n.obs.state_wrench);
    assert_eq!(n.obs.state_dim(), 19);
    // A typo is an error naming the key.
    let mut bad = parts("vision-only");
    bad.get_mut("reasoner")
        .unwrap()
        .params
        .insert("widht".into(), toml::Value::Integer(3));
    let err = variant_config(IsrVariant::VisionOnly, &bad, 0)
        .err()
        .unwrap();
    assert!(err.to_string().contains("widht"), "{err}");
}

#[test]
fn ta_vla_reads_ten_frames_over_two_seconds() {
    let c = ta_vla_config(&parts("ta-vla"), 0).unwrap();
    assert_eq!(c.num_bins().unwrap(), 10);
    assert_eq!(c.build_resampler().unwrap().rate_hz(), 5.0);
    assert_eq!(c.window_s, 2.0);
    assert_eq!(
        c.encoder.get("type").and_then(|t| t.as_str()),
        Some("ta-vla-projector")
    );
    assert!(c.forecast.lambda > 0.0);
}

#[test]
fn projector_shapes_and_frame_count_check() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let p = TaVlaProjectorParams {
        frames: 10,
        hidden: 16,
        force_scale: 5.0,
        moment_scale: 0.5,
    };
    let enc = TaVlaProjector::new(&p, vb, 32).unwrap();
    let h = |t: usize| HistoryTensors {
        wrench: hire_isr::synthetic::randn(101, 0f32, 1.0, (3, t, 6), &Device::Cpu).unwrap(),
        t_rel: Tensor::zeros((3, t), DType::F32, &Device::Cpu).unwrap(),
        mask: Tensor::ones((3, t), DType::F32, &Device::Cpu).unwrap(),
    };
    assert_eq!(enc.forward(&h(10), true).unwrap().dims(), &[3, 10, 32]);
    assert_eq!(enc.num_tokens(), 10);
    assert!(enc.forward(&h(9), true).is_err());
}

#[test]
fn ta_vla_model_gives_every_parameter_a_gradient() {
    let mut cfg = IsrConfig::tiny();
    cfg.window_s = 2.0;
    cfg.resampler = "type = \"decimate\"\nrate_hz = 5.0".parse().unwrap();
    cfg.encoder = "type = \"ta-vla-projector\"\nframes = 10\nhidden = 16"
        .parse()
        .unwrap();
    let data = IsrDataset::new(synthetic::episodes(6, 0));
    let model = IsrModel::new(&cfg, &data.stats(&cfg), &Device::Cpu).unwrap();
    assert!(model.has_forecast());
    let r = cfg.build_resampler().unwrap();
    let idx: Vec<usize> = (0..data.len()).collect();
    let b = data
        .batch(&idx, &cfg, r.as_ref(), model.norm(), &Device::Cpu)
        .unwrap();
    let n = idx.len();
    let noise = FlowNoise {
        eps: hire_isr::synthetic::randn(102, 0f32, 1.0, (n, cfg.expert.horizon, 7), &Device::Cpu)
            .unwrap(),
        tau: hire_isr::synthetic::uniform(103, 0.01f32, 1.0, n, &Device::Cpu).unwrap(),
    };
    let l = model.loss(&b, &noise).unwrap();
    assert!(l.forecast > 0.0);
    let g = l.total.backward().unwrap();
    let vars = hire_isr::nn::named_vars(model.varmap());
    assert!(vars.iter().any(|(n, _)| n == "encoder.frame_pos"));
    let missing = hire_core::train::without_grad(&g, &vars).unwrap();
    assert!(missing.is_empty(), "{missing:?}");
}
