//! Encoder units: normalization, time encoding, causal conv, Force Perceiver masks and shapes,
//! registry.

use candle_core::{DType, Device, IndexOp, Module, Tensor};
use candle_nn::{VarBuilder, VarMap};
use hire_core::config::PartConfig;
use hire_core::registry::{EncoderCtx, HistoryEncoderPlugin};
use hire_core::testing::max_abs_diff;
use hire_core::{HistoryEncoder, HistoryTensors};
use hire_isr::encoder::{CausalConv, ForcePerceiver, ForcePerceiverParams, WrenchNorm};
use hire_isr::nn::{seeded_init, sinusoidal};

fn small() -> ForcePerceiverParams {
    ForcePerceiverParams {
        num_queries: 4,
        dim: 16,
        heads: 2,
        layers: 2,
        conv_channels: 16,
        ffn_mult: 2,
        ..Default::default()
    }
}

fn history(b: usize, t: usize, valid_from: usize, seed: f32) -> HistoryTensors {
    let d = Device::Cpu;
    let w: Vec<f32> = (0..b * t * 6)
        .map(|i| ((i as f32 * 0.37 + seed).sin()) * 3.0)
        .collect();
    let tr: Vec<f32> = (0..b * t)
        .map(|i| -((t - 1 - i % t) as f32) * 0.04)
        .collect();
    let m: Vec<f32> = (0..b * t)
        .map(|i| if i % t >= valid_from { 1.0 } else { 0.0 })
        .collect();
    HistoryTensors {
        wrench: Tensor::from_vec(w, (b, t, 6), &d).unwrap(),
        t_rel: Tensor::from_vec(tr, (b, t), &d).unwrap(),
        mask: Tensor::from_vec(m, (b, t), &d).unwrap(),
    }
}

fn perceiver(p: &ForcePerceiverParams, out: usize) -> (VarMap, ForcePerceiver) {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let enc = ForcePerceiver::new(p, vb, out).unwrap();
    seeded_init(&vm, 1).unwrap();
    (vm, enc)
}

#[test]
fn force_and_moment_scales_are_separate() {
    let n = WrenchNorm::new(10.0, 0.5, &Device::Cpu).unwrap();
    let w = Tensor::new(&[[10.0f32, 20.0, -5.0, 0.5, 1.0, -0.25]], &Device::Cpu).unwrap();
    let y: Vec<f32> = n
        .forward(&w)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(y, vec![1.0, 2.0, -0.5, 1.0, 2.0, -0.5]);
}

#[test]
fn time_encoding_is_log_spaced_sin_cos() {
    let t = Tensor::new(&[0.0f32, -1.0], &Device::Cpu).unwrap();
    let e = sinusoidal(&t, 8, 0.2, 40.0).unwrap();
    assert_eq!(e.dims(), &[2, 16]);
    let v: Vec<Vec<f32>> = e.to_vec2().unwrap();
    // at t = 0: sin = 0, cos = 1
    assert!(
        v[0][..8].iter().all(|x| x.abs() < 1e-6)
            && v[0][8..].iter().all(|x| (x - 1.0).abs() < 1e-6)
    );
    // at t = -1 s, the slowest frequency (period 40 s): sin(-2π/40)
    let expect = (-2.0 * std::f32::consts::PI / 40.0).sin();
    assert!((v[1][7] - expect).abs() < 1e-5, "{} vs {expect}", v[1][7]);
    // the fastest (period 0.2 s): sin(-2π · 5) = 0
    assert!(v[1][0].abs() < 1e-4);
}

#[test]
fn causal_conv_output_at_i_ignores_later_bins() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let conv = CausalConv::new(3, 4, 5, vb).unwrap();
    seeded_init(&vm, 2).unwrap();
    let x: Vec<f32> = (0..20 * 3).map(|i| (i as f32 * 0.7).cos()).collect();
    let mut x2 = x.clone();
    for v in x2.iter_mut().skip(11 * 3) {
        *v += 5.0; // change bins > 10
    }
    let a = conv
        .forward(&Tensor::from_vec(x, (1, 20, 3), &Device::Cpu).unwrap())
        .unwrap();
    let b = conv
        .forward(&Tensor::from_vec(x2, (1, 20, 3), &Device::Cpu).unwrap())
        .unwrap();
    assert_eq!(a.dims(), &[1, 20, 4]);
    let a: Vec<Vec<f32>> = a.i(0).unwrap().to_vec2().unwrap();
    let b: Vec<Vec<f32>> = b.i(0).unwrap().to_vec2().unwrap();
    assert_eq!(a[..=10], b[..=10], "bins ≤ 10 unchanged");
    assert_ne!(a[11], b[11], "bin 11 sees its own input");
}

#[test]
fn padded_bins_get_zero_attention_and_do_not_matter() {
    let (_vm, enc) = perceiver(&small(), 24);
    let h = history(2, 30, 12, 0.0);
    let (tokens, ws) = enc.forward_with_attention(&h).unwrap();
    assert_eq!(tokens.dims(), &[2, 4, 24]);
    assert!(max_abs_diff(&tokens, &enc.forward(&h, false).unwrap()) < 1e-5);
    assert_eq!(ws.len(), 2);
    for w in &ws {
        assert_eq!(w.dims(), &[2, 2, 4, 30]);
        let pad = w
            .narrow(3, 0, 12)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(pad, 0.0, "padded bins get exactly zero weight");
        let rows: Vec<f32> = w.sum(3).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert!(
            rows.iter().all(|s| (s - 1.0).abs() < 1e-5),
            "weights over valid bins sum to 1"
        );
    }
    // changing the padded bins' values changes nothing
    let mut h2 = history(2, 30, 12, 9.0);
    h2.wrench = Tensor::cat(
        &[
            h2.wrench.narrow(1, 0, 12).unwrap(),
            h.wrench.narrow(1, 12, 18).unwrap(),
        ],
        1,
    )
    .unwrap();
    let t2 = enc.forward(&h2, false).unwrap();
    let diff = max_abs_diff(&enc.forward(&h, false).unwrap(), &t2);
    assert_eq!(diff, 0.0);
    // ... while changing a valid bin does
    let h3 = history(2, 30, 12, 0.5);
    let t3 = enc.forward(&h3, false).unwrap();
    let t1 = enc.forward(&h, false).unwrap();
    assert!(max_abs_diff(&t1, &t3) > 1e-4);
}

#[test]
fn all_padding_attends_to_nothing() {
    let (_vm, enc) = perceiver(&small(), 8);
    let h = history(1, 10, 10, 0.0); // no valid bin
    let (t, ws) = enc.forward_with_attention(&h).unwrap();
    assert!(ws.iter().all(|w| w
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
        == 0.0));
    assert!(t
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .iter()
        .all(|x| x.is_finite()));
}

#[test]
fn default_size_shapes() {
    let p = ForcePerceiverParams::default();
    assert_eq!(
        (p.num_queries, p.dim, p.heads, p.layers, p.ffn_mult),
        (8, 64, 4, 2, 4)
    );
    let (_vm, enc) = perceiver(&p, 128);
    let h = history(1, 500, 100, 0.0);
    let (t, ws) = enc.forward_with_attention(&h).unwrap();
    assert_eq!(t.dims(), &[1, 8, 128]);
    assert_eq!(enc.features(&h).unwrap().dims(), &[1, 500, 64]);
    assert_eq!(ws[0].dims(), &[1, 4, 8, 500]);
}

#[test]
fn registry_builds_all_three_encoders() {
    let h = history(3, 20, 0, 0.0);
    for (name, k) in [("force-perceiver", 8), ("current-wrench", 1), ("none", 0)] {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let part = PartConfig::parse(&format!("type = \"{name}\"")).unwrap();
        let enc = HistoryEncoderPlugin::build(
            &part,
            &EncoderCtx {
                vb,
                out_dim: 32,
                scales: Default::default(),
            },
        )
        .unwrap();
        assert_eq!(enc.num_tokens(), k);
        assert_eq!(
            enc.forward(&h, false).unwrap().dims(),
            &[3, k, 32],
            "{name}"
        );
    }
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let part = PartConfig::parse("type = \"force-perceiver\"\ndim = 30\nheads = 4").unwrap();
    let err = HistoryEncoderPlugin::build(
        &part,
        &EncoderCtx {
            vb,
            out_dim: 32,
            scales: Default::default(),
        },
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("divisible"), "{err}");
}

#[test]
fn current_wrench_reads_only_the_newest_bin() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let enc = HistoryEncoderPlugin::build(
        &PartConfig::parse("type = \"current-wrench\"").unwrap(),
        &EncoderCtx {
            vb,
            out_dim: 16,
            scales: Default::default(),
        },
    )
    .unwrap();
    let a = history(1, 20, 0, 0.0);
    let mut b = history(1, 20, 0, 3.0);
    b.wrench = Tensor::cat(
        &[
            b.wrench.narrow(1, 0, 19).unwrap(),
            a.wrench.narrow(1, 19, 1).unwrap(),
        ],
        1,
    )
    .unwrap();
    let ya = enc.forward(&a, false).unwrap();
    let yb = enc.forward(&b, false).unwrap();
    assert_eq!(max_abs_diff(&ya, &yb), 0.0);
}

#[test]
fn fused_kernels_match_primitive_ops_with_gradients() {
    use candle_core::{Var, D};
    let d = Device::Cpu;
    let x = Var::from_tensor(&hire_isr::synthetic::randn(101, 0f32, 2.0, (3, 5, 16), &d).unwrap())
        .unwrap();
    let w = hire_isr::synthetic::randn(102, 0f32, 1.0, (3, 5, 16), &d).unwrap();
    type F = fn(&Tensor) -> candle_core::Result<Tensor>;
    let pairs: [(&str, F, F); 3] = [
        (
            "ln",
            |x| hire_isr::fused::layer_norm_core(x, 1e-5),
            |x| {
                let xc = x.broadcast_sub(&x.mean_keepdim(D::Minus1)?)?;
                xc.broadcast_div(&(xc.sqr()?.mean_keepdim(D::Minus1)? + 1e-5)?.sqrt()?)
            },
        ),
        ("gelu", hire_isr::fused::gelu, |x| {
            x * candle_nn::ops::sigmoid(&(x * 1.702)?)?
        }),
        ("softmax", hire_isr::fused::softmax, |x| {
            candle_nn::ops::softmax(x, D::Minus1)
        }),
    ];
    for (name, fused, prim) in pairs {
        let a = fused(x.as_tensor()).unwrap();
        let b = prim(x.as_tensor()).unwrap();
        let e = max_abs_diff(&a, &b);
        assert!(e < 1e-5, "{name} forward differs by {e}");
        let ga = probed_grads(&a, &w);
        let gb = probed_grads(&b, &w);
        let (ga, gb) = (
            ga.get(x.as_tensor()).unwrap(),
            gb.get(x.as_tensor()).unwrap(),
        );
        let e = max_abs_diff(ga, gb);
        assert!(e < 1e-4, "{name} gradient differs by {e}");
    }
}

#[test]
fn causal_taps_kernel_matches_pad_and_cat_with_gradients() {
    use candle_core::{Var, D};
    let d = Device::Cpu;
    let x = Var::from_tensor(&hire_isr::synthetic::randn(103, 0f32, 1.0, (2, 7, 3), &d).unwrap())
        .unwrap();
    let fused = hire_isr::fused::causal_taps(x.as_tensor(), 4).unwrap();
    let xp = x.as_tensor().pad_with_zeros(1, 3, 0).unwrap();
    let taps: Vec<Tensor> = (0..4).map(|j| xp.narrow(1, j, 7).unwrap()).collect();
    let prim = Tensor::cat(&taps, D::Minus1).unwrap();
    assert_eq!(fused.dims(), &[2, 7, 12]);
    assert_eq!(max_abs_diff(&fused, &prim), 0.0);
    let w = hire_isr::synthetic::randn(104, 0f32, 1.0, (2, 7, 12), &d).unwrap();
    let ga = probed_grads(&fused, &w);
    let gb = probed_grads(&prim, &w);
    let e = max_abs_diff(
        ga.get(x.as_tensor()).unwrap(),
        gb.get(x.as_tensor()).unwrap(),
    );
    assert!(e < 1e-6, "gradient differs by {e}");
}

/// The gradients of `Σ y ⊙ probe` (a random projection of `y`'s gradient).
fn probed_grads(y: &Tensor, probe: &Tensor) -> candle_core::backprop::GradStore {
    (y * probe).unwrap().sum_all().unwrap().backward().unwrap()
}

/// The largest difference between two gradient stores' gradients of `x`.
fn grad_diff(
    ga: &candle_core::backprop::GradStore,
    gb: &candle_core::backprop::GradStore,
    x: &Tensor,
) -> f32 {
    max_abs_diff(ga.get(x).unwrap(), gb.get(x).unwrap())
}

#[test]
fn fused_linear_and_conv_match_primitive_ops_with_gradients() {
    use candle_core::{Var, D};
    let d = Device::Cpu;
    let rn = |seed, shape: &[usize]| {
        Var::from_tensor(&hire_isr::synthetic::randn(seed, 0f32, 1.0, shape, &d).unwrap()).unwrap()
    };
    let (b, t, c, k, n) = (2, 9, 3, 4, 5);
    let x = rn(110, &[b, t, c]);
    let mut mask = vec![1f32; b * t];
    mask[0] = 0.0;
    mask[b * t - 2] = 0.0;
    let mask = Tensor::from_vec(mask, (b, t), &d).unwrap();
    let wl = rn(111, &[c, n]);
    let bl = rn(112, &[n]);
    let wc = rn(113, &[k * c, n]);
    let bc = rn(114, &[n]);
    let probe = hire_isr::synthetic::randn(115, 0f32, 1.0, (b, t, n), &d).unwrap();
    type F<'a> = Box<dyn Fn(bool) -> Tensor + 'a>;
    let cases: [(&str, F<'_>, &Var, &Var); 3] = [
        (
            "linear",
            Box::new(|fused| {
                if fused {
                    hire_isr::fused::linear(x.as_tensor(), wl.as_tensor(), bl.as_tensor()).unwrap()
                } else {
                    x.as_tensor()
                        .reshape((b * t, c))
                        .unwrap()
                        .matmul(wl.as_tensor())
                        .unwrap()
                        .broadcast_add(bl.as_tensor())
                        .unwrap()
                        .reshape((b, t, n))
                        .unwrap()
                }
            }),
            &wl,
            &bl,
        ),
        (
            "linear + gelu",
            Box::new(|fused| {
                if fused {
                    hire_isr::fused::linear_gelu(x.as_tensor(), wl.as_tensor(), bl.as_tensor())
                        .unwrap()
                } else {
                    let y = x
                        .as_tensor()
                        .broadcast_matmul(wl.as_tensor())
                        .unwrap()
                        .broadcast_add(bl.as_tensor())
                        .unwrap();
                    (&y * candle_nn::ops::sigmoid(&(&y * 1.702).unwrap()).unwrap()).unwrap()
                }
            }),
            &wl,
            &bl,
        ),
        (
            "causal conv + gelu + mask",
            Box::new(|fused| {
                if fused {
                    hire_isr::fused::causal_conv_gelu(
                        x.as_tensor(),
                        wc.as_tensor(),
                        bc.as_tensor(),
                        k,
                        &mask,
                    )
                    .unwrap()
                } else {
                    let xp = x.as_tensor().pad_with_zeros(1, k - 1, 0).unwrap();
                    let taps: Vec<Tensor> = (0..k).map(|j| xp.narrow(1, j, t).unwrap()).collect();
                    let y = Tensor::cat(&taps, D::Minus1)
                        .unwrap()
                        .reshape((b * t, k * c))
                        .unwrap()
                        .matmul(wc.as_tensor())
                        .unwrap()
                        .broadcast_add(bc.as_tensor())
                        .unwrap()
                        .reshape((b, t, n))
                        .unwrap();
                    (&y * candle_nn::ops::sigmoid(&(&y * 1.702).unwrap()).unwrap())
                        .unwrap()
                        .broadcast_mul(&mask.unsqueeze(2).unwrap())
                        .unwrap()
                }
            }),
            &wc,
            &bc,
        ),
    ];
    for (name, f, w, bias) in cases {
        let (ya, yb) = (f(true), f(false));
        assert_eq!(ya.dims(), yb.dims(), "{name}");
        let e = max_abs_diff(&ya, &yb);
        assert!(e < 1e-5, "{name} forward differs by {e}");
        let ga = probed_grads(&ya, &probe);
        let gb = probed_grads(&yb, &probe);
        for (what, v) in [("input", &x), ("weight", w), ("bias", bias)] {
            let (a, b) = (
                ga.get(v.as_tensor()).unwrap(),
                gb.get(v.as_tensor()).unwrap(),
            );
            assert!(
                a.abs()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    > 0.0,
                "{name}: no {what} gradient"
            );
            let e = max_abs_diff(a, b);
            assert!(e < 1e-4, "{name} {what} gradient differs by {e}");
        }
    }
    // An input that needs no gradient gets none (its product is skipped).
    let data = x.as_tensor().detach();
    let y = hire_isr::fused::linear(&data, wl.as_tensor(), bl.as_tensor()).unwrap();
    let g = y.sum_all().unwrap().backward().unwrap();
    assert!(g.get(&data).is_none() && g.get(wl.as_tensor()).is_some());
}

#[test]
fn fused_attention_matches_primitive_ops_with_gradients() {
    use candle_core::Var;
    use hire_isr::nn::{attention, split_heads, split_heads_t, KeyMask};
    let d = Device::Cpu;
    let rn = |seed, shape: &[usize]| {
        Var::from_tensor(&hire_isr::synthetic::randn(seed, 0f32, 1.0, shape, &d).unwrap()).unwrap()
    };
    let (b, n, m, dim, heads) = (3, 4, 7, 8, 2);
    let (q, k, v) = (
        rn(120, &[b, n, dim]),
        rn(121, &[b, m, dim]),
        rn(122, &[b, m, dim]),
    );
    // Row 0: two padded keys; row 1: all valid; row 2: no valid key (zero output).
    let mut mv = vec![1f32; b * m];
    mv[1] = 0.0;
    mv[5] = 0.0;
    mv[2 * m..].iter_mut().for_each(|x| *x = 0.0);
    let mask = Tensor::from_vec(mv, (b, m), &d).unwrap();
    let probe = hire_isr::synthetic::randn(123, 0f32, 1.0, (b, n, dim), &d).unwrap();
    let fused = hire_isr::fused::attention(
        q.as_tensor(),
        k.as_tensor(),
        v.as_tensor(),
        Some(&mask),
        heads,
    )
    .unwrap();
    let (y, _) = attention(
        &split_heads(q.as_tensor(), heads).unwrap(),
        &split_heads_t(k.as_tensor(), heads).unwrap(),
        &split_heads(v.as_tensor(), heads).unwrap(),
        Some(&KeyMask::new(&mask).unwrap()),
    )
    .unwrap();
    let prim = y.transpose(1, 2).unwrap().reshape((b, n, dim)).unwrap();
    assert!(max_abs_diff(&fused, &prim) < 1e-5);
    assert_eq!(
        fused
            .narrow(0, 2, 1)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap(),
        0.0,
        "a query with no valid key attends to nothing"
    );
    let ga = probed_grads(&fused, &probe);
    let gb = probed_grads(&prim, &probe);
    for (what, x) in [("q", &q), ("k", &k), ("v", &v)] {
        let e = grad_diff(&ga, &gb, x.as_tensor());
        assert!(e < 1e-4, "{what} gradient differs by {e}");
    }
    // Self-attention from one qkv projection equals attention on its three parts.
    let qkv = rn(124, &[b, m, 3 * dim]);
    let sa = hire_isr::fused::self_attention(qkv.as_tensor(), Some(&mask), heads).unwrap();
    let part = |i: usize| qkv.as_tensor().narrow(2, i * dim, dim).unwrap();
    let ca = hire_isr::fused::attention(&part(0), &part(1), &part(2), Some(&mask), heads).unwrap();
    assert!(max_abs_diff(&sa, &ca) < 1e-6);
    let probe = hire_isr::synthetic::randn(125, 0f32, 1.0, (b, m, dim), &d).unwrap();
    let ga = probed_grads(&sa, &probe);
    let gb = probed_grads(&ca, &probe);
    let e = grad_diff(&ga, &gb, qkv.as_tensor());
    assert!(e < 1e-5, "qkv gradient differs by {e}");
}

#[test]
fn fused_force_perceiver_tokens_equal_the_weights_path() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, candle_core::DType::F32, &Device::Cpu);
    let enc = ForcePerceiver::new(&ForcePerceiverParams::default(), vb, 32).unwrap();
    seeded_init(&vm, 3).unwrap();
    let d = Device::Cpu;
    let (b, t) = (2, 60);
    let mut mv = vec![1f32; b * t];
    mv[..25].iter_mut().for_each(|x| *x = 0.0);
    let h = HistoryTensors {
        wrench: hire_isr::synthetic::randn(130, 0f32, 3.0, (b, t, 6), &d).unwrap(),
        t_rel: (Tensor::arange(0f32, t as f32, &d).unwrap() * -0.04)
            .unwrap()
            .unsqueeze(0)
            .unwrap()
            .repeat((b, 1))
            .unwrap(),
        mask: Tensor::from_vec(mv, (b, t), &d).unwrap(),
    };
    let fused = enc.tokens(&h).unwrap();
    let (prim, _) = enc.forward_with_attention(&h).unwrap();
    let e = max_abs_diff(&fused, &prim);
    assert!(e < 1e-4, "tokens differ by {e}");
}

#[test]
fn fused_layer_norm_matches_primitive_ops_with_gradients() {
    use candle_core::{Var, D};
    let d = Device::Cpu;
    let rn = |seed, shape: &[usize], s: f32| {
        Var::from_tensor(&hire_isr::synthetic::randn(seed, 0f32, s, shape, &d).unwrap()).unwrap()
    };
    let (x, g, b) = (
        rn(140, &[3, 5, 16], 2.0),
        rn(141, &[16], 1.0),
        rn(142, &[16], 1.0),
    );
    let probe = hire_isr::synthetic::randn(143, 0f32, 1.0, (3, 5, 16), &d).unwrap();
    let fused =
        hire_isr::fused::layer_norm(x.as_tensor(), g.as_tensor(), b.as_tensor(), 1e-5).unwrap();
    let xt = x.as_tensor();
    let xc = xt
        .broadcast_sub(&xt.mean_keepdim(D::Minus1).unwrap())
        .unwrap();
    let sd = (xc.sqr().unwrap().mean_keepdim(D::Minus1).unwrap() + 1e-5)
        .unwrap()
        .sqrt()
        .unwrap();
    let prim = xc
        .broadcast_div(&sd)
        .unwrap()
        .broadcast_mul(g.as_tensor())
        .unwrap()
        .broadcast_add(b.as_tensor())
        .unwrap();
    assert!(max_abs_diff(&fused, &prim) < 1e-5);
    let ga = probed_grads(&fused, &probe);
    let gb = probed_grads(&prim, &probe);
    for (what, v) in [("x", &x), ("gamma", &g), ("beta", &b)] {
        let e = grad_diff(&ga, &gb, v.as_tensor());
        assert!(e < 1e-4, "{what} gradient differs by {e}");
    }
}
