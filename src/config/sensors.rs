//! The measurement chain as it is in a car: what each sensor adds to the signal it measures
//! (`[sensors]` in a rig file or an objective), and the current driver's slew limit
//! (`[actuator]` in an objective, `damper.slew_limit_a_per_s` in a rig).
//!
//! Every setting defaults to off, so a config without these tables simulates the ideal
//! sensors of the thesis and keeps its bits.

use serde::{Deserialize, Serialize};

use super::{finite, non_negative, positive, ConfigError};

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

    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        finite(&format!("{key}.bias"), self.bias)?;
        non_negative(&format!("{key}.noise_rms"), self.noise_rms)?;
        non_negative(&format!("{key}.quantum"), self.quantum)?;
        if let Some(b) = self.bandwidth_hz {
            positive(&format!("{key}.bandwidth_hz"), b)?;
        }
        Ok(())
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

    /// Checks every sensor under `key` (`sensors` in a rig or an objective).
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        for (name, s) in self.channels() {
            s.validate(&format!("{key}.{name}"))?;
        }
        Ok(())
    }
}

/// The `[actuator]` table of an objective: the current driver as it is.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    /// Fastest change of the driver's output current [A/s] (replaces the damper's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slew_limit_a_per_s: Option<f64>,
}

impl ActuatorConfig {
    /// Checks the table under `key`.
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        if let Some(s) = self.slew_limit_a_per_s {
            positive(&format!("{key}.slew_limit_a_per_s"), s)?;
        }
        Ok(())
    }
}
