//! The 6-axis wrist F/T sensor: 100 Hz samples of the external wrench on the tool, in the TCP
//! frame, with noise, slow bias drift and injected faults, all seeded.
//!
//! The physics step gives the exact constraint (contact + friction) wrench on the end-effector
//! body each 1 ms ([`crate::Sim`] derives it from the body's momentum change minus the applied
//! controller wrench, which equals the sum of contact impulses / dt). The sensor averages the
//! 1 kHz values over its period (anti-aliasing), then adds bias and noise.
//!
//! Sign convention: the sensor reports the wrench **the environment exerts on the tool** (as the
//! Flexiv RDK's external TCP wrench does), about the TCP, in [`hire_core::Frame::Tcp`]. A tool
//! pressing down on a table with 3 N therefore reads `+3 N` along the world-up direction
//! expressed in the TCP frame.

use crate::config::SensorConfig;
use hire_core::{Frame, Instant, Wrench, WrenchSample};
use nalgebra::Vector6;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The simulated F/T sensor.
#[derive(Debug, Clone)]
pub struct FtSensor {
    cfg: SensorConfig,
    rng: ChaCha8Rng,
    acc: Vector6<f64>,
    n_acc: u32,
    bias: Vector6<f64>,
    last: Option<WrenchSample>,
    pending: Option<WrenchSample>,
    /// Counts of injected faults: `[dropouts, stale, spikes]`.
    pub fault_counts: [u64; 3],
}

impl FtSensor {
    /// A sensor with its own RNG stream.
    pub fn new(cfg: SensorConfig, rng: ChaCha8Rng) -> Self {
        FtSensor {
            cfg,
            rng,
            acc: Vector6::zeros(),
            n_acc: 0,
            bias: Vector6::zeros(),
            last: None,
            pending: None,
            fault_counts: [0; 3],
        }
    }

    /// Period in microseconds.
    pub fn period_us(&self) -> u64 {
        (1e6 / self.cfg.rate_hz).round().max(1.0) as u64
    }

    /// Feed the true wrench (TCP frame) of one physics step ending at `t`. Emits a sample when
    /// `t` is on the sensor's period.
    pub fn feed(&mut self, t: Instant, true_tcp: &Vector6<f64>) {
        self.acc += true_tcp;
        self.n_acc += 1;
        if !t.as_micros().is_multiple_of(self.period_us()) {
            return;
        }
        let mean = self.acc / self.n_acc.max(1) as f64;
        self.acc = Vector6::zeros();
        self.n_acc = 0;
        let period = self.period_us() as f64 * 1e-6;
        // Bias random walk.
        let sd = self.cfg.bias_drift * period.sqrt();
        for i in 0..6 {
            let s = if i < 3 { sd } else { sd / 20.0 };
            let z: f64 = StandardNormal.sample(&mut self.rng);
            self.bias[i] += s * z;
        }
        let mut w = mean + self.bias;
        for i in 0..6 {
            let s = if i < 3 {
                self.cfg.force_noise
            } else {
                self.cfg.moment_noise
            };
            let z: f64 = StandardNormal.sample(&mut self.rng);
            w[i] += s * z;
        }
        let f = &self.cfg.faults;
        // Draw every fault coin every sample so the RNG stream does not depend on outcomes.
        let (u_drop, u_stale, u_spike): (f64, f64, f64) =
            (self.rng.random(), self.rng.random(), self.rng.random());
        let axis = self.rng.random_range(0..3usize);
        let sign = if self.rng.random::<bool>() { 1.0 } else { -1.0 };
        if u_drop < f.dropout_prob {
            self.fault_counts[0] += 1;
            self.pending = None;
            return;
        }
        if u_stale < f.stale_prob {
            if let Some(l) = self.last {
                self.fault_counts[1] += 1;
                self.pending = Some(l);
                return;
            }
        }
        if u_spike < f.spike_prob {
            self.fault_counts[2] += 1;
            w[axis] += sign * f.spike_magnitude;
        }
        let s = WrenchSample {
            t,
            wrench: Wrench::from_vector(Frame::Tcp, w),
        };
        self.last = Some(s);
        self.pending = Some(s);
    }

    /// The sample produced at the last period boundary, once (then `None` until the next).
    pub fn poll(&mut self) -> Option<WrenchSample> {
        self.pending.take()
    }

    /// The latest delivered sample.
    pub fn latest(&self) -> Option<WrenchSample> {
        self.last
    }

    /// Current bias (N, N·m).
    pub fn bias(&self) -> Vector6<f64> {
        self.bias
    }
}

/// The measured TCP twist: the true one plus white noise of
/// [`SensorConfig::twist_noise`], drawn once per physics step from its own RNG stream (so the
/// F/T sensor's draws stay what they were).
#[derive(Debug, Clone)]
pub struct TwistNoise {
    sigma: [f64; 2],
    rng: ChaCha8Rng,
    sample: Vector6<f64>,
}

impl TwistNoise {
    /// Noise of σ `sigma` (linear m/s, angular rad/s) from `rng`.
    pub fn new(sigma: [f64; 2], rng: ChaCha8Rng) -> Self {
        TwistNoise {
            sigma,
            rng,
            sample: Vector6::zeros(),
        }
    }

    /// Draw the next step's noise (nothing is drawn while σ is 0).
    pub fn step(&mut self) {
        for i in 0..6 {
            let s = self.sigma[i / 3];
            self.sample[i] = if s > 0.0 {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                s * z
            } else {
                0.0
            };
        }
    }

    /// The measured twist (world frame) for the true linear `v` (m/s) and angular `w` (rad/s).
    pub fn measure(
        &self,
        v: nalgebra::Vector3<f64>,
        w: nalgebra::Vector3<f64>,
    ) -> hire_core::Twist {
        hire_core::Twist::new(
            Frame::World,
            v + self.sample.fixed_rows::<3>(0),
            w + self.sample.fixed_rows::<3>(3),
        )
    }
}
