//! Virtual damping-force test rig (after the thesis' crank-slider rig with load cell and wire
//! transducer): a crank of radius r and a rod of length l drive the damper at constant motor
//! speed, through a test matrix of currents and frequencies, with sensor noise.
//!
//! ```text
//! x(θ) = r cos θ + √(l² − r² sin² θ) − √(l² − r²)          θ = ω t
//! v = ω dx/dθ,   a = ω² d²x/dθ²
//! ```

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::data::Sample;
use crate::config::{BoucWenConfig, ConfigError, DamperConfig, DamperModelConfig};
use crate::model::{DamperModel, Held};

/// Configuration of the virtual rig (`mrtune characterize --config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigTestConfig {
    /// Crank radius r = displacement amplitude \[m\].
    pub crank_radius_m: f64,
    /// Connecting-rod length l \[m\].
    pub rod_length_m: f64,
    /// Motor (crank) frequencies \[Hz\], one test per frequency and current.
    pub frequencies_hz: Vec<f64>,
    /// Coil currents \[A\].
    pub currents_a: Vec<f64>,
    /// Cycles recorded per test (the first one is dropped as a transient).
    pub cycles: u32,
    /// Sample rate of the DAQ \[Hz\].
    pub sample_rate_hz: f64,
    /// Internal integration step for damper models with internal states \[s\].
    pub integration_dt_s: f64,
    /// Standard deviation of the load-cell noise \[N\].
    pub force_noise_n: f64,
    /// Standard deviation of the displacement-transducer noise \[m\].
    pub displacement_noise_m: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// The reference damper being characterised (default: scaled Spencer Bouc–Wen).
    pub damper: DamperConfig,
}

impl Default for RigTestConfig {
    /// Spec §3.1.4: 8 mm amplitude at 3 Hz (v_peak ≈ 0.15 m/s), 0…1.5 A in 0.25 A steps.
    fn default() -> Self {
        RigTestConfig {
            crank_radius_m: 0.008,
            rod_length_m: 0.25,
            frequencies_hz: vec![3.0],
            currents_a: (0..=6).map(|k| 0.25 * k as f64).collect(),
            cycles: 4,
            sample_rate_hz: 2000.0,
            integration_dt_s: 1e-5,
            force_noise_n: 0.5,
            displacement_noise_m: 0.0,
            seed: 1,
            damper: DamperConfig {
                i_max_a: 1.5,
                coil_lag_per_s: 0.0,
                slew_limit_a_per_s: None,
                test_machine: Default::default(),
                model: DamperModelConfig::BoucWen(BoucWenConfig::default()),
            },
        }
    }
}

impl RigTestConfig {
    /// Parses a test-rig config; concrete for the reason [`super::plan::FitPlan::from_toml`]
    /// gives.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        crate::config::parse_toml(text)
    }

    /// Checks ranges; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::range(k, v, "must be finite and > 0"))
            }
        };
        pos("crank_radius_m", self.crank_radius_m)?;
        pos("rod_length_m", self.rod_length_m)?;
        if self.rod_length_m <= self.crank_radius_m {
            return Err(ConfigError::range(
                "rod_length_m",
                self.rod_length_m,
                "must exceed crank_radius_m",
            ));
        }
        pos("sample_rate_hz", self.sample_rate_hz)?;
        pos("integration_dt_s", self.integration_dt_s)?;
        if self.frequencies_hz.is_empty() || self.currents_a.is_empty() {
            return Err(ConfigError::range(
                "frequencies_hz",
                "[]",
                "needs at least one frequency and one current",
            ));
        }
        for (i, f) in self.frequencies_hz.iter().enumerate() {
            pos(&format!("frequencies_hz[{i}]"), *f)?;
        }
        for (i, c) in self.currents_a.iter().enumerate() {
            if !(c.is_finite() && *c >= 0.0) {
                return Err(ConfigError::range(
                    format!("currents_a[{i}]"),
                    c,
                    "must be >= 0",
                ));
            }
        }
        if self.cycles < 2 {
            return Err(ConfigError::range("cycles", self.cycles, "must be >= 2"));
        }
        for (k, v) in [
            ("force_noise_n", self.force_noise_n),
            ("displacement_noise_m", self.displacement_noise_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError::range(k, v, "must be finite and >= 0"));
            }
        }
        self.damper.validate("damper")
    }
}

/// Crank-slider kinematics at crank angle θ and speed ω: (x, v, a).
pub fn crank_slider(r: f64, l: f64, theta: f64, omega: f64) -> (f64, f64, f64) {
    let (s, c) = libm::sincos(theta);
    let d = (l * l - r * r * s * s).sqrt();
    let x = r * c + d - (l * l - r * r).sqrt();
    let dx = -r * s - r * r * s * c / d;
    let ddx = -r * c - r * r * (c * c - s * s) / d - r.powi(4) * s * s * c * c / (d * d * d);
    (x, omega * dx, omega * omega * ddx)
}

/// Force of `model` along a prescribed motion, at held current `i`, with the exact branch
/// (sign of the acceleration, as the thesis splits its loops) for static models and RK4
/// sub-steps for internal states.
pub struct Driven<'a> {
    pub model: &'a DamperModel,
    held: Held,
    internal: [f64; 2],
}

impl<'a> Driven<'a> {
    pub fn new(model: &'a DamperModel, current: f64) -> Self {
        let mut held = Held::default();
        model.hold(current, &mut held);
        Driven {
            model,
            held,
            internal: [0.0; 2],
        }
    }

    /// Advances internal states from (x0, v0) to (x1, v1) over `dt` with `sub` RK4 sub-steps,
    /// interpolating the motion linearly.
    pub fn advance(&mut self, x0: f64, v0: f64, x1: f64, v1: f64, dt: f64, sub: usize) {
        if self.model.internal_states() == 0 {
            return;
        }
        let h = dt / sub as f64;
        let at = |f: f64| (x0 + f * (x1 - x0), v0 + f * (v1 - v0));
        for k in 0..sub {
            let f0 = k as f64 / sub as f64;
            let fm = (k as f64 + 0.5) / sub as f64;
            let f1 = (k as f64 + 1.0) / sub as f64;
            let d = |f: f64, y: &[f64; 2]| {
                let (x, v) = at(f);
                let mut o = [0.0; 2];
                self.model.internal_derivatives(&self.held, x, v, y, &mut o);
                o
            };
            let y = self.internal;
            let k1 = d(f0, &y);
            let k2 = d(fm, &[y[0] + 0.5 * h * k1[0], y[1] + 0.5 * h * k1[1]]);
            let k3 = d(fm, &[y[0] + 0.5 * h * k2[0], y[1] + 0.5 * h * k2[1]]);
            let k4 = d(f1, &[y[0] + h * k3[0], y[1] + h * k3[1]]);
            for j in 0..2 {
                self.internal[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
            }
        }
    }

    /// Force at (x, v, a) with the current internal states.
    pub fn force(&self, x: f64, v: f64, a: f64) -> f64 {
        let w = if a > 0.0 {
            1.0
        } else if a < 0.0 {
            -1.0
        } else {
            0.0
        };
        self.model.force(&self.held, x, v, w, &self.internal)
    }

    /// True once the internal states have blown up.
    pub fn diverged(&self) -> bool {
        !self.internal.iter().all(|v| v.is_finite())
    }
}

/// Runs the test matrix and returns the samples (first cycle dropped).
pub fn characterize(cfg: &RigTestConfig) -> Vec<Sample> {
    let model = DamperModel::from(&cfg.damper.model);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let nf = Normal::new(0.0, cfg.force_noise_n.max(0.0)).expect("validated noise");
    let nx = Normal::new(0.0, cfg.displacement_noise_m.max(0.0)).expect("validated noise");
    let mut out = Vec::new();
    let mut test = 0u32;
    for &f in &cfg.frequencies_hz {
        for &i in &cfg.currents_a {
            let w = 2.0 * std::f64::consts::PI * f;
            let dt = 1.0 / cfg.sample_rate_hz;
            let n = (cfg.cycles as f64 / f / dt).round() as usize;
            let n_skip = (1.0 / f / dt).round() as usize;
            let sub = ((dt / cfg.integration_dt_s).ceil() as usize).max(1);
            let mut drv = Driven::new(&model, i);
            let (mut xp, mut vp, _) = crank_slider(cfg.crank_radius_m, cfg.rod_length_m, 0.0, w);
            // start from the crank's rest position at θ = 0 with internal states at rest
            for k in 0..=n {
                let t = k as f64 * dt;
                let (x, v, a) = crank_slider(cfg.crank_radius_m, cfg.rod_length_m, w * t, w);
                if k > 0 {
                    drv.advance(xp, vp, x, v, dt, sub);
                }
                xp = x;
                vp = v;
                if k >= n_skip {
                    let force = drv.force(x, v, a);
                    out.push(Sample {
                        test,
                        t,
                        x: x + nx.sample(&mut rng),
                        v,
                        a,
                        current: i,
                        force: force + nf.sample(&mut rng),
                    });
                }
            }
            test += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crank_slider_derivatives_match_finite_differences() {
        let (r, l, w) = (0.008, 0.25, 2.0 * std::f64::consts::PI * 3.0);
        for k in 0..20 {
            let th = k as f64 * 0.31;
            let h = 1e-6;
            let (x0, v0, a0) = crank_slider(r, l, th, w);
            let (x1, v1, _) = crank_slider(r, l, th + w * h, w);
            let (xm, vm, _) = crank_slider(r, l, th - w * h, w);
            assert!(((x1 - xm) / (2.0 * h) - v0).abs() < 1e-6, "v at {th}");
            assert!(((v1 - vm) / (2.0 * h) - a0).abs() < 1e-4, "a at {th}");
            assert!(x0.abs() <= 2.0 * r);
        }
    }
}
