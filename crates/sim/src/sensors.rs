//! Sensor error models: a three-axis sensor with residual bias, residual sensitivity error, white
//! noise, quantisation and saturation, and the odometer's low-frequency multiplicative slip.

use locfuse_core::math::{round, sqrt};
use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::SensorSpec;

/// One three-axis sensor with its per-run errors drawn.
#[derive(Clone, Debug)]
pub struct Axis3 {
    spec: SensorSpec,
    /// Residual bias per axis (unit of the sensor).
    pub bias: Vector3<f64>,
    /// Residual sensitivity error per axis (-).
    pub sensitivity_error: Vector3<f64>,
    rng: ChaCha8Rng,
}

impl Axis3 {
    /// Draw the per-run errors from `rng`, which then supplies the white noise.
    pub fn new(spec: SensorSpec, mut rng: ChaCha8Rng) -> Self {
        let mut uniform = |m: f64| if m > 0.0 { rng.random_range(-m..=m) } else { 0.0 };
        let bias = Vector3::new(uniform(spec.bias_max), uniform(spec.bias_max), uniform(spec.bias_max));
        let s = spec.sensitivity_error_max;
        let sensitivity_error = Vector3::new(uniform(s), uniform(s), uniform(s));
        Self { spec, bias, sensitivity_error, rng }
    }

    /// The reading of the true value `x`:
    /// `saturate(quantise((1 + k)·x + bias + noise))`.
    pub fn read(&mut self, x: &Vector3<f64>) -> Vector3<f64> {
        let res = self.spec.resolution();
        let top = self.spec.range;
        Vector3::from_fn(|i, _| {
            let n: f64 = self.rng.sample(StandardNormal);
            let v = (1.0 + self.sensitivity_error[i]) * x[i] + self.bias[i] + self.spec.noise_rms * n;
            (round(v / res) * res).clamp(-top, top)
        })
    }
}

/// A stationary Ornstein–Uhlenbeck process with RMS `rms` and correlation time `tau_s`, sampled
/// exactly at a fixed step.
#[derive(Clone, Debug)]
pub struct OrnsteinUhlenbeck {
    value: f64,
    decay: f64,
    kick: f64,
    rng: ChaCha8Rng,
}

impl OrnsteinUhlenbeck {
    /// Start in the stationary distribution.
    pub fn new(rms: f64, tau_s: f64, dt_s: f64, mut rng: ChaCha8Rng) -> Self {
        let decay = if tau_s > 0.0 { libm::exp(-dt_s / tau_s) } else { 0.0 };
        let n: f64 = rng.sample(StandardNormal);
        Self { value: rms * n, decay, kick: rms * sqrt(1.0 - decay * decay), rng }
    }

    /// The current value.
    pub fn value(&self) -> f64 {
        self.value
    }

    /// Advance one step.
    pub fn step(&mut self) -> f64 {
        let n: f64 = self.rng.sample(StandardNormal);
        self.value = self.decay * self.value + self.kick * n;
        self.value
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_rms_bias_range_and_quantisation_follow_the_spec() {
        let spec = SensorSpec::adxl345();
        for seed in 0..20 {
            let mut s = Axis3::new(spec, ChaCha8Rng::seed_from_u64(seed));
            assert!(s.bias.iter().all(|b| b.abs() <= spec.bias_max));
            assert!(s.sensitivity_error.iter().all(|k| k.abs() <= spec.sensitivity_error_max));
            let x = Vector3::new(1.0, -2.0, -9.81);
            let n = 20_000;
            let (mut sum, mut sum2) = (Vector3::zeros(), Vector3::zeros());
            for _ in 0..n {
                let r = s.read(&x);
                for v in r.iter() {
                    let q = v / spec.resolution();
                    assert!((q - q.round()).abs() < 1e-9, "not on the quantisation grid");
                }
                sum += r;
                sum2 += r.component_mul(&r);
            }
            let mean = sum / f64::from(n);
            for i in 0..3 {
                let var = sum2[i] / f64::from(n) - mean[i] * mean[i];
                // Noise 0.11 plus quantisation (step 0.039: variance step²/12).
                let expect = (spec.noise_rms.powi(2) + spec.resolution().powi(2) / 12.0).sqrt();
                assert!((var.sqrt() / expect - 1.0).abs() < 0.03, "rms {} vs {expect}", var.sqrt());
                let expected_mean = (1.0 + s.sensitivity_error[i]) * x[i] + s.bias[i];
                assert!((mean[i] - expected_mean).abs() < 0.004, "{} vs {expected_mean}", mean[i]);
            }
        }
    }

    #[test]
    fn saturates_at_full_scale() {
        let mut s = Axis3::new(SensorSpec::itg3205(), ChaCha8Rng::seed_from_u64(1));
        let r = s.read(&Vector3::new(100.0, -100.0, 0.0));
        assert!(
            (r.x - SensorSpec::itg3205().range).abs() < 1e-12
                && (r.y + SensorSpec::itg3205().range).abs() < 1e-12
        );
    }

    #[test]
    fn ornstein_uhlenbeck_has_its_rms_and_correlation() {
        let (rms, tau, dt) = (0.027, 0.5, 1.0 / 600.0);
        let mut p = OrnsteinUhlenbeck::new(rms, tau, dt, ChaCha8Rng::seed_from_u64(4));
        let lag = 300; // τ/Δt = 0.5 s · 600 Hz
        let n = 600_000;
        let xs: Vec<f64> = (0..n).map(|_| p.step()).collect();
        let var = xs.iter().map(|x| x * x).sum::<f64>() / n as f64;
        assert!((var.sqrt() / rms - 1.0).abs() < 0.05, "{}", var.sqrt());
        let cov = xs.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (n - lag) as f64;
        // At a lag of one correlation time the autocorrelation is e⁻¹.
        assert!((cov / var - (-1f64).exp()).abs() < 0.08, "{}", cov / var);
    }
}
