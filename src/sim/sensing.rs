//! What the controller sees and when: the sampling clock of the outer loop (a zero-order hold
//! at `control_every_steps` or at `control_rate_hz`) and the sensors between the plant and the
//! controller (bias, band-limited noise, quantisation; `SensorsConfig`).
//!
//! The noise is a property of the scenario, not of the candidate: each scenario seeds its
//! own stream ([`Scenario::noise_seed`](super::Scenario)), and the draws never depend on the
//! state, so every candidate of a generation meets the same noise (common random numbers),
//! the scalar and the batched loops draw the same values, and results stay bit-identical at
//! any thread count, rank count or batch. The normal deviates come from a Box–Muller
//! transform over `libm`, so that the bits do not depend on the platform's `ln` or `sin`.

use crate::model::indices::upto;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use serde::{Deserialize, Serialize};

use super::SimulationConfig;

/// One sensor: the controller sees `quantise(x + bias + n)`, where `n` is a seeded,
/// band-limited Gaussian noise of RMS `noise_rms` (a first-order low-pass of white noise at
/// the control rate, with cut-off `bandwidth_hz`; white at the control rate without one).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoise {
    /// Constant offset, in the signal's unit.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub bias: f64,
    /// RMS of the noise, in the signal's unit (0 = none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub noise_rms: f64,
    /// Cut-off of the noise's first-order low-pass \[Hz\] (absent = white at the control rate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bandwidth_hz: Option<f64>,
    /// Resolution of the converter, in the signal's unit (0 = none): the signal is rounded to
    /// the nearest multiple.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub quantum: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl SensorNoise {
    /// True when the sensor passes the signal through unchanged.
    pub fn is_ideal(&self) -> bool {
        self.bias == 0.0 && self.noise_rms == 0.0 && self.quantum == 0.0
    }
}

/// The sensors of every measured signal.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsConfig {
    /// Seed of the noise streams. Each scenario draws its own stream from this seed and its
    /// excitation, the same for every candidate (common random numbers), so that results
    /// stay bit-identical at any thread count, rank count or batch.
    #[serde(default)]
    pub seed: u64,
    /// Mount acceleration z̈ [m/s²].
    #[serde(default, skip_serializing_if = "SensorNoise::is_default")]
    pub acceleration: SensorNoise,
    /// Mount velocity ż [m/s].
    #[serde(default, skip_serializing_if = "SensorNoise::is_default")]
    pub velocity: SensorNoise,
    /// Mount displacement z \[m\].
    #[serde(default, skip_serializing_if = "SensorNoise::is_default")]
    pub displacement: SensorNoise,
    /// Damper force, as the force-tracking loop sees it \[N\].
    #[serde(default, skip_serializing_if = "SensorNoise::is_default")]
    pub force: SensorNoise,
    /// Engine speed, as the ECU reports it \[Hz\].
    #[serde(default, skip_serializing_if = "SensorNoise::is_default")]
    pub speed: SensorNoise,
}

impl SensorNoise {
    fn is_default(&self) -> bool {
        *self == SensorNoise::default()
    }
}

impl SensorsConfig {
    /// True when every sensor is ideal (the thesis's assumption).
    pub fn is_ideal(&self) -> bool {
        self.channels().iter().all(|(_, s)| s.is_ideal())
    }

    /// True for the default table (nothing to write in a resolved config).
    pub fn is_default(&self) -> bool {
        *self == SensorsConfig::default()
    }

    /// The sensors by name, in the fixed order of the noise streams.
    pub fn channels(&self) -> [(&'static str, SensorNoise); 5] {
        [
            ("acceleration", self.acceleration),
            ("velocity", self.velocity),
            ("displacement", self.displacement),
            ("force", self.force),
            ("speed", self.speed),
        ]
    }
}

/// Channels of a mount's sensors, in stream order.
pub const ACC: usize = 0;
pub const VEL: usize = 1;
pub const DISP: usize = 2;
pub const FORCE: usize = 3;
/// The engine speed: one signal for the whole rig.
pub const SPEED: usize = 4;
const CHANNELS: usize = 5;

/// When the outer loop samples, and the period it assumes.
#[derive(Debug, Clone, Copy)]
pub struct ControlClock {
    every: usize,
    rate: Option<f64>,
    dt: f64,
    samples: u64,
    next: usize,
}

impl ControlClock {
    pub fn new(sim: &SimulationConfig) -> Self {
        ControlClock {
            every: sim.control_every_steps.max(1) as usize,
            rate: sim.control_rate_hz,
            dt: sim.dt_s,
            samples: 0,
            next: 0,
        }
    }

    /// The control period the laws integrate with \[s\].
    pub fn period(&self) -> f64 {
        match self.rate {
            Some(r) => 1.0 / r,
            None => self.dt * self.every as f64,
        }
    }

    /// True at the steps where the controller samples; call once per step, in order.
    #[inline(always)]
    pub fn tick(&mut self, k: usize) -> bool {
        if k != self.next {
            return false;
        }
        self.samples += 1;
        self.next = match self.rate {
            None => self.next + self.every,
            // the first step at or after sample j's time j/rate (a hair of slack for the
            // rounding of j/(rate·dt), so that an exact multiple lands on its step)
            Some(r) => {
                let at = (self.samples as f64 / (r * self.dt) - 1e-9).ceil();
                (at.max(0.0) as usize).max(k + 1)
            }
        };
        true
    }
}

/// One sensor at the control rate.
#[derive(Debug, Clone, Copy, Default)]
struct Channel {
    bias: f64,
    /// AR(1) coefficient of the band-limited noise (0 = white).
    a: f64,
    /// Innovation scale σ·√(1 − a²).
    b: f64,
    sigma: f64,
    quantum: f64,
    noisy: bool,
    ideal: bool,
}

impl Channel {
    fn new(s: &SensorNoise, period: f64) -> Self {
        let a = s.bandwidth_hz.map_or(0.0, |fc| {
            libm::exp(-2.0 * std::f64::consts::PI * fc * period)
        });
        Channel {
            bias: s.bias,
            a,
            b: s.noise_rms * libm::sqrt(1.0 - a * a),
            sigma: s.noise_rms,
            quantum: s.quantum,
            noisy: s.noise_rms > 0.0,
            ideal: s.is_ideal(),
        }
    }

    #[inline(always)]
    fn read(&self, x: f64, n: f64) -> f64 {
        let y = x + self.bias + n;
        if self.quantum > 0.0 {
            self.quantum * libm::round(y / self.quantum)
        } else {
            y
        }
    }
}

/// The sensors of a run: their settings and their noise states.
#[derive(Debug, Clone)]
pub struct Sensors {
    ch: [Channel; CHANNELS],
    /// Noise of each damper's sensors at the current sample (the speed's in damper 0).
    noise: [[f64; CHANNELS]; super::MAX_DAMPERS],
    rng: ChaCha8Rng,
    spare: Option<f64>,
    started: bool,
    pub ideal: bool,
}

impl Sensors {
    /// The sensors of one run from its scenario's seed.
    pub fn new(cfg: &SensorsConfig, period: f64, seed: u64) -> Self {
        let chans = cfg.channels();
        let ch: [Channel; CHANNELS] = std::array::from_fn(|c| Channel::new(&chans[c].1, period));
        Sensors {
            ideal: cfg.is_ideal(),
            ch,
            noise: [[0.0; CHANNELS]; super::MAX_DAMPERS],
            rng: ChaCha8Rng::seed_from_u64(seed),
            spare: None,
            started: false,
        }
    }

    /// One standard normal deviate (Box–Muller, both values used).
    fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // u1 in (0, 1]: 53 random bits, offset by one ulp so that ln never sees 0
        let u1 = ((self.rng.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64);
        let u2 = (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let (s, c) = libm::sincos(2.0 * std::f64::consts::PI * u2);
        self.spare = Some(r * s);
        r * c
    }

    /// Advances every noise state by one control sample, for `nd` dampers. The draws come in
    /// a fixed order (damper by damper, channel by channel, then the speed), so that a run's
    /// noise depends on its seed and its shape only.
    pub fn sample(&mut self, nd: usize) {
        if self.ideal {
            return;
        }
        let first = !self.started;
        self.started = true;
        for d in upto(nd.min(super::MAX_DAMPERS)) {
            for c in upto(SPEED) {
                if self.ch[c].noisy {
                    let w = self.normal();
                    let ch = self.ch[c];
                    // a stationary start, then the AR(1) recursion
                    self.noise[d][c] = if first {
                        ch.sigma * w
                    } else {
                        ch.a * self.noise[d][c] + ch.b * w
                    };
                }
            }
        }
        if self.ch[SPEED].noisy {
            let w = self.normal();
            let ch = self.ch[SPEED];
            self.noise[0][SPEED] = if first {
                ch.sigma * w
            } else {
                ch.a * self.noise[0][SPEED] + ch.b * w
            };
        }
    }

    /// What damper `d`'s sensor of channel `c` reads for the true value `x` at this sample.
    #[inline(always)]
    pub fn read(&self, c: usize, d: usize, x: f64) -> f64 {
        let ch = &self.ch[c];
        if ch.ideal {
            return x;
        }
        let d = if c == SPEED { 0 } else { d };
        ch.read(x, self.noise[d][c])
    }
}

/// The seed of a scenario's noise stream from the sensors' seed and the scenario's
/// excitation (SplitMix64's finaliser over their bits), so that the same scenario gets the
/// same noise in `tune`, `verify`, `simulate` and `study`.
pub fn scenario_seed(seed: u64, parts: &[f64]) -> u64 {
    let mut h = seed ^ 0x9e37_79b9_7f4a_7c15;
    for p in parts {
        h ^= p.to_bits();
        h = h.wrapping_add(0x9e37_79b9_7f4a_7c15);
        h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        h ^= h >> 31;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_clock_samples_at_the_first_step_after_each_instant() {
        let sim = SimulationConfig {
            dt_s: 1e-4,
            control_rate_hz: Some(1000.0),
            ..Default::default()
        };
        let mut c = ControlClock::new(&sim);
        let ticks: Vec<usize> = (0..50).filter(|&k| c.tick(k)).collect();
        assert_eq!(ticks, vec![0, 10, 20, 30, 40]);
        assert_eq!(c.period(), 1e-3);
        // 3 kHz on a 1e-4 step: 3.33 steps per sample, held between
        let sim = SimulationConfig {
            control_rate_hz: Some(3000.0),
            ..sim
        };
        let mut c = ControlClock::new(&sim);
        let ticks: Vec<usize> = (0..12).filter(|&k| c.tick(k)).collect();
        assert_eq!(ticks, vec![0, 4, 7, 10]);
    }

    #[test]
    fn noise_has_its_rms_and_bias_and_repeats_with_its_seed() {
        let cfg = SensorsConfig {
            seed: 3,
            velocity: SensorNoise {
                bias: 1e-3,
                noise_rms: 2e-3,
                bandwidth_hz: Some(100.0),
                quantum: 0.0,
            },
            ..Default::default()
        };
        let run = |seed| {
            let mut s = Sensors::new(&cfg, 1e-4, seed);
            (0..200_000)
                .map(|_| {
                    s.sample(4);
                    s.read(VEL, 2, 0.0)
                })
                .collect::<Vec<f64>>()
        };
        let a = run(7);
        assert_eq!(a, run(7));
        assert_ne!(a, run(8));
        let n = a.len() as f64;
        let mean = a.iter().sum::<f64>() / n;
        let rms = (a.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
        assert!((mean - 1e-3).abs() < 2e-4, "{mean}");
        assert!((rms / 2e-3 - 1.0).abs() < 0.05, "{rms}");
    }

    #[test]
    fn quantisation_rounds_to_the_resolution() {
        let cfg = SensorsConfig {
            acceleration: SensorNoise {
                quantum: 0.01,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut s = Sensors::new(&cfg, 1e-4, 0);
        s.sample(1);
        assert_eq!(s.read(ACC, 0, 0.123_4), 0.01 * 12.0);
        assert_eq!(
            s.read(VEL, 0, 0.123_4),
            0.123_4,
            "an ideal channel passes through"
        );
    }
}
