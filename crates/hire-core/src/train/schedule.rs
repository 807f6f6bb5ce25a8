//! The learning-rate schedule: linear warm-up to the peak, then cosine decay to a floor.

/// How the cosine's floor enters the formula. Both evaluate the same curve; they round
/// differently in the last bit, and each trainer keeps the one its results were made with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CosineForm {
    /// `min + (peak − min) · c` with `min = peak · floor` (the ISR and the baselines).
    Offset,
    /// `peak · (floor + (1 − floor) · c)` (the IME).
    Scaled,
}

/// Linear warm-up over `warmup` steps to `peak`, then cosine decay to `peak · floor` at step
/// `total`; `c = ½ (1 + cos(π u))`, `u` the fraction of the decay done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WarmupCosine {
    /// Peak learning rate.
    pub peak: f64,
    /// Warm-up steps.
    pub warmup: usize,
    /// Total steps.
    pub total: usize,
    /// Final learning rate as a fraction of `peak`.
    pub floor: f64,
    /// How the floor enters.
    pub form: CosineForm,
}

impl WarmupCosine {
    /// The learning rate of step `s` (0-based).
    pub fn lr_at(&self, s: usize) -> f64 {
        if s < self.warmup {
            return self.peak * (s + 1) as f64 / self.warmup as f64;
        }
        let span = self.total.saturating_sub(self.warmup).max(1) as f64;
        let u = ((s - self.warmup) as f64 / span).min(1.0);
        // Halving is exact, so `x · c` rounds as `x · ½ · (1 + cos)` did.
        let c = 0.5 * (1.0 + (std::f64::consts::PI * u).cos());
        match self.form {
            CosineForm::Offset => {
                let min = self.peak * self.floor;
                min + (self.peak - min) * c
            }
            CosineForm::Scaled => self.peak * (self.floor + (1.0 - self.floor) * c),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sched(form: CosineForm) -> WarmupCosine {
        WarmupCosine {
            peak: 1e-3,
            warmup: 10,
            total: 110,
            floor: 0.1,
            form,
        }
    }

    #[test]
    fn warms_up_linearly_then_decays_to_the_floor() {
        for form in [CosineForm::Offset, CosineForm::Scaled] {
            let s = sched(form);
            assert!((s.lr_at(0) - 1e-4).abs() < 1e-15);
            assert!((s.lr_at(9) - 1e-3).abs() < 1e-15);
            assert!((s.lr_at(10) - 1e-3).abs() < 1e-15);
            assert!((s.lr_at(60) - 0.55e-3).abs() < 1e-12);
            assert!((s.lr_at(110) - 1e-4).abs() < 1e-15);
            assert!((s.lr_at(500) - 1e-4).abs() < 1e-15);
            let lrs: Vec<f64> = (10..=110).map(|k| s.lr_at(k)).collect();
            assert!(lrs.windows(2).all(|w| w[1] <= w[0]));
        }
    }

    #[test]
    fn the_two_forms_agree_to_rounding() {
        let (a, b) = (sched(CosineForm::Offset), sched(CosineForm::Scaled));
        for k in 0..120 {
            assert!((a.lr_at(k) - b.lr_at(k)).abs() <= 1e-18, "step {k}");
        }
    }
}
