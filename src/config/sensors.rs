//! The measurement chain as it is in a car: what each sensor adds to the signal it measures
//! (`[sensors]` in a rig file or an objective), and the current driver's slew limit
//! (`[actuator]` in an objective, `damper.slew_limit_a_per_s` in a rig).
//!
//! Every setting defaults to off, so a config without these tables simulates the ideal
//! sensors of the thesis and keeps its bits.

use serde::{Deserialize, Serialize};

use super::{finite, non_negative, positive, ConfigError};
pub use crate::sim::sensing::{SensorNoise, SensorsConfig};

impl SensorNoise {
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

impl SensorsConfig {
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
