//! The spatial-softmax keypoint tokens: the views are rebuilt exactly from their patches, a
//! missing view masks its token, every stem parameter gets a gradient, and the keypoints learn
//! where a blob is.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use hire_core::{Frame, Image, Instant, Observation, Pose, Twist, Wrench};
use hire_isr::backbone::{ObsConfig, ObsEncoding, PrefixInputs};
use hire_isr::keypoints::KeypointStem;
use rand::{Rng, SeedableRng};

const S: usize = 24;

fn cfg(keypoints: usize) -> ObsConfig {
    ObsConfig {
        views: vec!["global".into(), "wrist".into()],
        image_size: S,
        channels: 2,
        patch: 12,
        keypoints,
        ..ObsConfig::default()
    }
}

/// A view whose channel 0 is a bright 3 × 3 blob at pixel (`x`, `y`) on a dim background and
/// channel 1 a ramp (so the two channels differ).
fn blob(name: &str, x: usize, y: usize) -> Image {
    let mut img = Image::zeros(name, S, S, 2);
    for py in 0..S {
        for px in 0..S {
            let i = (py * S + px) * 2;
            let near = px.abs_diff(x) <= 1 && py.abs_diff(y) <= 1;
            img.data[i] = if near { 1.0 } else { 0.05 };
            img.data[i + 1] = (px + py) as f32 / (2 * S) as f32;
        }
    }
    img
}

fn observation(views: Vec<Image>) -> Observation {
    Observation {
        t: Instant::from_micros(0),
        views,
        instruction: "find the blob".into(),
        tcp_pose: Pose::identity(),
        tcp_twist: Twist::zero(Frame::World),
        gripper: 1.0,
        wrench: Wrench::zero(Frame::Tcp),
    }
}

fn inputs(obs: &[Observation], cfg: &ObsConfig) -> PrefixInputs {
    let enc: Vec<ObsEncoding> = obs
        .iter()
        .map(|o| ObsEncoding::from_observation(o, cfg).unwrap())
        .collect();
    let refs: Vec<&ObsEncoding> = enc.iter().collect();
    PrefixInputs::from_encodings(&refs, &Device::Cpu).unwrap()
}

fn stem(cfg: &ObsConfig, vm: &VarMap) -> KeypointStem {
    KeypointStem::new(
        cfg,
        16,
        VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu),
    )
    .unwrap()
}

#[test]
fn the_views_are_rebuilt_exactly_from_their_patches() {
    let c = cfg(4);
    let views = vec![blob("global", 3, 17), blob("wrist", 20, 5)];
    let inp = inputs(&[observation(views.clone())], &c);
    let imgs = stem(&c, &VarMap::new()).images(&inp.patches).unwrap();
    assert_eq!(imgs.dims(), &[2, 2, S, S]);
    let flat: Vec<f32> = imgs.flatten_all().unwrap().to_vec1().unwrap();
    for (vi, img) in views.iter().enumerate() {
        for ch in 0..2 {
            for y in 0..S {
                for x in 0..S {
                    let want = img.data[(y * S + x) * 2 + ch];
                    let have = flat[((vi * 2 + ch) * S + y) * S + x];
                    assert_eq!(have, want, "view {vi} channel {ch} pixel ({x}, {y})");
                }
            }
        }
    }
}

#[test]
fn a_missing_view_masks_its_token_and_the_keypoints_lie_in_the_image() {
    let c = cfg(4);
    let vm = VarMap::new();
    let s = stem(&c, &vm);
    let inp = inputs(
        &[
            observation(vec![blob("global", 3, 3), blob("wrist", 9, 9)]),
            observation(vec![blob("wrist", 20, 20)]),
        ],
        &c,
    );
    let (tok, mask) = s.tokens(&inp.patches, &inp.patch_mask).unwrap();
    assert_eq!(tok.dims(), &[2, 2, 16]);
    assert_eq!(
        mask.to_vec2::<f32>().unwrap(),
        vec![vec![1.0, 1.0], vec![0.0, 1.0]]
    );
    let kp: Vec<f32> = s
        .keypoints(&s.images(&inp.patches).unwrap())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(kp.len(), 2 * 2 * 4 * 2);
    assert!(kp.iter().all(|v| v.abs() <= 1.0), "{kp:?}");
}

#[test]
fn every_stem_parameter_gets_a_gradient() {
    let c = cfg(3);
    let vm = VarMap::new();
    let s = stem(&c, &vm);
    let inp = inputs(
        &[observation(vec![
            blob("global", 4, 7),
            blob("wrist", 15, 2),
        ])],
        &c,
    );
    let (tok, _) = s.tokens(&inp.patches, &inp.patch_mask).unwrap();
    let grads = tok.sqr().unwrap().sum_all().unwrap().backward().unwrap();
    let vars = vm.data().lock().unwrap();
    assert_eq!(vars.len(), 9, "{:?}", vars.keys().collect::<Vec<_>>());
    for (name, v) in vars.iter() {
        let g = hire_isr::train::grad_norm(&grads, &[(name.clone(), v.clone())]).unwrap();
        assert!(g > 0.0, "no gradient for {name}");
    }
}

/// Regressing a blob's position from the keypoints (one view, a linear read-out) learns in a
/// few hundred steps to well under the constant predictor's error.
#[test]
fn the_keypoints_learn_where_a_blob_is() {
    let c = ObsConfig {
        views: vec!["global".into()],
        ..cfg(8)
    };
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let s = KeypointStem::new(&c, 16, vb.pp("stem")).unwrap();
    let head = candle_nn::linear(16, 2, vb.pp("head")).unwrap();
    let mut opt = candle_nn::AdamW::new(
        vm.all_vars(),
        candle_nn::ParamsAdamW {
            lr: 3e-3,
            weight_decay: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut batch = |n: usize| {
        let mut obs = Vec::new();
        let mut xy = Vec::new();
        for _ in 0..n {
            let (x, y) = (rng.random_range(2..S - 2), rng.random_range(2..S - 2));
            obs.push(observation(vec![blob("global", x, y)]));
            xy.extend([x as f32 / S as f32 - 0.5, y as f32 / S as f32 - 0.5]);
        }
        let inp = inputs(&obs, &c);
        (inp, Tensor::from_vec(xy, (n, 2), &Device::Cpu).unwrap())
    };
    let predict = |inp: &PrefixInputs| {
        let (tok, _) = s.tokens(&inp.patches, &inp.patch_mask).unwrap();
        head.forward(&tok.squeeze(1).unwrap()).unwrap()
    };
    for _ in 0..300 {
        let (inp, want) = batch(16);
        let loss = (predict(&inp) - want)
            .unwrap()
            .sqr()
            .unwrap()
            .mean_all()
            .unwrap();
        opt.backward_step(&loss).unwrap();
    }
    let (inp, want) = batch(64);
    let rmse = |d: Tensor| -> f32 {
        d.sqr()
            .unwrap()
            .mean_all()
            .unwrap()
            .sqrt()
            .unwrap()
            .to_scalar()
            .unwrap()
    };
    let learned = rmse((predict(&inp) - &want).unwrap());
    let constant = rmse(want.broadcast_sub(&want.mean_keepdim(0).unwrap()).unwrap());
    assert!(
        learned < 0.15 * constant,
        "blob position RMSE {learned} against the constant predictor's {constant}"
    );
}
