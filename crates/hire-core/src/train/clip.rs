//! Global gradient-norm clipping.

use super::Result;
use candle_core::backprop::GradStore;
use candle_core::Var;

/// Global L2 norm of the gradients of `vars` (summed in the order of `vars`, in f64).
pub fn grad_norm(grads: &GradStore, vars: &[(String, Var)]) -> Result<f64> {
    let mut s = 0.0f64;
    for (_, v) in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            s += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    Ok(s.sqrt())
}

/// The factor that brings a gradient of norm `norm` down to `clip` (1 when it is within, or
/// when `clip` is 0 = off).
pub fn clip_scale(norm: f64, clip: f64) -> f64 {
    if clip > 0.0 && norm > clip {
        clip / norm
    } else {
        1.0
    }
}

/// The L1 norm of `var`'s gradient in `grads` (0 when it has none): what a test reads to see
/// that a parameter learns.
pub fn grad_l1(grads: &GradStore, var: &Var) -> Result<f32> {
    match grads.get(var.as_tensor()) {
        Some(g) => Ok(g.abs()?.sum_all()?.to_scalar::<f32>()?),
        None => Ok(0.0),
    }
}

/// The names of `vars` whose gradient in `grads` is missing or zero.
pub fn without_grad(grads: &GradStore, vars: &[(String, Var)]) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for (name, v) in vars {
        if grad_l1(grads, v)? == 0.0 {
            out.push(name.clone());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};

    #[test]
    fn norm_and_scale_match_a_recomputation() {
        let dev = Device::Cpu;
        let a = Var::from_vec(vec![1.0f32, -2.0], 2, &dev).unwrap();
        let b = Var::from_vec(vec![0.5f32, 3.0, -1.0], 3, &dev).unwrap();
        let c = Var::from_vec(vec![7.0f32], 1, &dev).unwrap();
        // loss = 3·Σa² + Σ(b·k): ∂a = 6a, ∂b = k; c gets no gradient.
        let k = Tensor::new(&[1.0f32, -4.0, 2.0], &dev).unwrap();
        let loss = ((a.as_tensor().sqr().unwrap().sum_all().unwrap() * 3.0).unwrap()
            + (b.as_tensor() * &k).unwrap().sum_all().unwrap())
        .unwrap();
        let grads = loss.backward().unwrap();
        let vars = vec![("a".into(), a), ("b".into(), b), ("c".into(), c)];
        let want = (36.0f64 + 144.0 + 1.0 + 16.0 + 4.0).sqrt();
        let n = grad_norm(&grads, &vars).unwrap();
        assert!((n - want).abs() < 1e-9, "{n} vs {want}");
        assert!((clip_scale(n, 1.0) * n - 1.0).abs() < 1e-12);
        assert_eq!(clip_scale(n, 100.0), 1.0);
        assert_eq!(clip_scale(n, 0.0), 1.0);
        assert!((grad_l1(&grads, &vars[1].1).unwrap() - 7.0).abs() < 1e-6);
        assert_eq!(without_grad(&grads, &vars).unwrap(), vec!["c".to_string()]);
    }
}
