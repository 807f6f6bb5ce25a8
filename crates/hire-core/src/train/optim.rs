//! AdamW (decoupled weight decay) whose moments can be saved and restored, so a resumed run
//! continues the optimizer exactly where it stopped.

use super::{Error, Result};
use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var};
use std::collections::HashMap;
use std::path::Path;

/// Which variables get weight decay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecayFilter {
    /// Every variable.
    All,
    /// Variables whose name ends with this suffix (`".w"`: the linear weights of `hire-isr`'s
    /// layers, not biases or norms).
    Suffix(&'static str),
}

impl DecayFilter {
    fn applies(&self, name: &str) -> bool {
        match self {
            DecayFilter::All => true,
            DecayFilter::Suffix(s) => name.ends_with(s),
        }
    }
}

/// AdamW over named variables (β = 0.9, 0.999; ε = 1e-8).
pub struct AdamW {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: usize,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
    decay: DecayFilter,
}

impl AdamW {
    /// Over `vars`, with `weight_decay` on those `decay` selects.
    pub fn new(vars: Vec<(String, Var)>, weight_decay: f64, decay: DecayFilter) -> Result<Self> {
        let zeros = |vars: &[(String, Var)]| -> candle_core::Result<Vec<Tensor>> {
            vars.iter().map(|(_, v)| v.zeros_like()).collect()
        };
        Ok(AdamW {
            m: zeros(&vars)?,
            v: zeros(&vars)?,
            vars,
            t: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
            decay,
        })
    }

    /// Updates taken.
    pub fn updates(&self) -> usize {
        self.t
    }

    /// One update with learning rate `lr`, the gradients multiplied by `grad_scale` (the
    /// clipping factor). A variable without a gradient is left as it is.
    pub fn step(&mut self, grads: &GradStore, lr: f64, grad_scale: f64) -> Result<()> {
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t as i32);
        let bc2 = 1.0 - self.beta2.powi(self.t as i32);
        for (i, (name, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            // Detach: gradients carry the op graph of the step's forward pass; moments built
            // from them would keep every step's graph alive.
            let g = (g.detach() * grad_scale)?;
            let m = ((&self.m[i] * self.beta1)? + (&g * (1.0 - self.beta1))?)?;
            let v = ((&self.v[i] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let upd = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + self.eps)?)?;
            let decay = if self.decay.applies(name) {
                1.0 - lr * self.weight_decay
            } else {
                1.0
            };
            let next = ((var.as_tensor() * decay)? - (upd * lr)?)?;
            var.set(&next.detach())?;
            self.m[i] = m.detach();
            self.v[i] = v.detach();
        }
        Ok(())
    }

    /// Moments as named tensors (`m.<name>`, `v.<name>`) plus the update count `t`.
    pub fn state(&self) -> Result<HashMap<String, Tensor>> {
        let mut out = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            out.insert(format!("m.{name}"), self.m[i].clone());
            out.insert(format!("v.{name}"), self.v[i].clone());
        }
        out.insert("t".into(), Tensor::new(&[self.t as u32], &Device::Cpu)?);
        Ok(out)
    }

    /// Restore moments saved by [`AdamW::state`]; `path` names the file in errors.
    pub fn load_state(&mut self, mut s: HashMap<String, Tensor>, path: &Path) -> Result<()> {
        let t = s
            .remove("t")
            .ok_or_else(|| Error::checkpoint(path, "optimizer state has no step count `t`"))?;
        self.t = t
            .flatten_all()?
            .to_vec1::<u32>()?
            .first()
            .copied()
            .unwrap_or(0) as usize;
        for (i, (name, var)) in self.vars.iter().enumerate() {
            for (which, slot) in [("m", &mut self.m[i]), ("v", &mut self.v[i])] {
                let key = format!("{which}.{name}");
                let x = s.remove(&key).ok_or_else(|| {
                    Error::checkpoint(path, format!("optimizer tensor `{key}` is missing"))
                })?;
                if x.dims() != var.dims() {
                    return Err(Error::checkpoint(
                        path,
                        format!(
                            "optimizer tensor `{key}` has shape {:?}, the parameter has {:?}",
                            x.dims(),
                            var.dims()
                        ),
                    ));
                }
                *slot = x.to_device(var.device())?;
            }
        }
        Ok(())
    }

    /// Save the moments to `path` (atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        super::save_tensors(path, &self.state()?)
    }

    /// Restore the moments from `path`.
    pub fn load(&mut self, path: &Path) -> Result<()> {
        let s = candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| Error::checkpoint(path, format!("cannot read optimizer state: {e}")))?;
        self.load_state(s, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::DType;

    #[test]
    fn state_round_trips_and_continues_identically() {
        let dev = Device::Cpu;
        let mk = || Var::from_vec(vec![0.5f32, -1.0, 2.0], 3, &dev).unwrap();
        let (a, b) = (mk(), mk());
        let loss = |v: &Var| {
            (v.as_tensor().sqr().unwrap() * 3.0)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let mut oa = AdamW::new(vec![("x.w".into(), a.clone())], 0.1, DecayFilter::All).unwrap();
        for _ in 0..3 {
            oa.step(&loss(&a).backward().unwrap(), 0.01, 1.0).unwrap();
        }
        b.set(a.as_tensor()).unwrap();
        let mut ob = AdamW::new(vec![("x.w".into(), b.clone())], 0.1, DecayFilter::All).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("opt.safetensors");
        oa.save(&p).unwrap();
        ob.load(&p).unwrap();
        assert_eq!(ob.updates(), 3);
        oa.step(&loss(&a).backward().unwrap(), 0.01, 0.5).unwrap();
        ob.step(&loss(&b).backward().unwrap(), 0.01, 0.5).unwrap();
        let va: Vec<f32> = a.as_tensor().to_vec1().unwrap();
        let vb: Vec<f32> = b.as_tensor().to_vec1().unwrap();
        assert_eq!(va, vb);
        let bad = Var::zeros(4, DType::F32, &dev).unwrap();
        let mut oc = AdamW::new(vec![("x.w".into(), bad)], 0.1, DecayFilter::All).unwrap();
        let err = oc.load(&p).unwrap_err().to_string();
        assert!(
            err.contains("shape") && err.contains("opt.safetensors"),
            "{err}"
        );
    }

    #[test]
    fn weight_decay_only_where_the_filter_says() {
        let dev = Device::Cpu;
        let w = Var::from_vec(vec![1.0f32], 1, &dev).unwrap();
        let b = Var::from_vec(vec![1.0f32], 1, &dev).unwrap();
        let vars = vec![
            ("l.w".to_string(), w.clone()),
            ("l.b".to_string(), b.clone()),
        ];
        let mut o = AdamW::new(vars, 0.5, DecayFilter::Suffix(".w")).unwrap();
        // Unit gradients: the first Adam update is −lr on both; the decay shrinks `l.w` only.
        let loss = (w.as_tensor() + b.as_tensor()).unwrap().sum_all().unwrap();
        o.step(&loss.backward().unwrap(), 0.1, 1.0).unwrap();
        let get = |v: &Var| v.as_tensor().to_vec1::<f32>().unwrap()[0];
        assert!((get(&w) - 0.85).abs() < 1e-5, "{}", get(&w));
        assert!((get(&b) - 0.9).abs() < 1e-5, "{}", get(&b));
    }
}
