//! Serde types for the rig description (`configs/rig.toml`) and damper files, with `validate()`.
//!
//! Every thesis-specific number is a default here and nowhere else in the code; the commented
//! `configs/rig.toml` is embedded and a test checks that it parses to exactly these defaults.
//! Parsing rejects unknown keys; [`RigConfig::validate`] rejects non-physical values and names
//! the offending key. This module never touches the filesystem.

use serde::{Deserialize, Serialize};
use thiserror::Error;

mod build;
mod controllers;
mod damper;
mod fuzzy;
mod plant;
mod sensors;
mod simulation;
pub use controllers::*;
pub use damper::*;
pub use fuzzy::*;
pub use plant::*;
pub use sensors::{ActuatorConfig, SensorNoise, SensorsConfig};
pub use simulation::*;

/// The commented default rig configuration, embedded in the binary.
pub const DEFAULT_RIG_TOML: &str = include_str!("../../configs/rig.toml");

/// A configuration problem, naming the key.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    /// TOML syntax error, unknown key or wrong type (the message carries line and key).
    #[error("{0}")]
    Parse(String),
    /// A value outside its physical or logical range.
    #[error("`{key}` = {value}: {constraint}")]
    OutOfRange {
        key: String,
        value: String,
        constraint: String,
    },
    /// A setting that is wrong for a reason other than its range (the message says why).
    #[error("`{key}`: {what}")]
    Invalid { key: String, what: String },
}

impl ConfigError {
    pub(crate) fn range(
        key: impl Into<String>,
        value: impl ToString,
        constraint: impl AsRef<str>,
    ) -> Self {
        ConfigError::OutOfRange {
            key: key.into(),
            value: value.to_string(),
            constraint: constraint.as_ref().to_string(),
        }
    }
}

/// Most mounts (and so dampers) a rig may have.
pub const MAX_MOUNTS: usize = crate::sim::MAX_DAMPERS;

/// Fewest integration steps per excitation period that a scenario may have.
pub const MIN_STEPS_PER_PERIOD: f64 = 10.0;

/// Refuses an excitation frequency that the step cannot resolve: at or above the Nyquist
/// limit the sampled excitation aliases (at exactly 1/(2 dt) it is zero at every step), and
/// below 10 steps per period RK4's error is large (spec §6.1).
pub fn check_sampling(key: &str, f_hz: f64, dt_s: f64) -> Result<(), ConfigError> {
    if f_hz * dt_s * MIN_STEPS_PER_PERIOD > 1.0 {
        return Err(ConfigError::range(
            key,
            f_hz,
            format!(
                "must be <= {} Hz at dt_s = {dt_s}: at least {MIN_STEPS_PER_PERIOD} steps per period (Nyquist: {} Hz)",
                1.0 / (MIN_STEPS_PER_PERIOD * dt_s),
                0.5 / dt_s
            ),
        ));
    }
    Ok(())
}

/// Parses TOML text into `T`, mapping errors to [`ConfigError::Parse`]. Crate-private on
/// purpose: every instantiation compiles the TOML deserializer for `T`'s whole tree, so the
/// library offers one concrete `from_toml` per file type and callers use those (measured in
/// docs/benchmarks.md, "CI and build times").
pub(crate) fn parse_toml<T: for<'de> Deserialize<'de>>(text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string().trim_end().to_string()))
}

/// Parses TOML text into a generic value (to look at its tables before choosing a type).
pub fn parse_toml_value(text: &str) -> Result<toml::Value, ConfigError> {
    parse_toml(text)
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::range(key, v, "must be finite and > 0"))
    }
}

pub(crate) fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::range(key, v, "must be finite and >= 0"))
    }
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::range(key, v, "must be finite"))
    }
}

/// Whole description of one rig: plant, damper, controllers and simulation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    pub plant: PlantConfig,
    pub damper: DamperConfig,
    #[serde(default)]
    pub placement: Placement,
    #[serde(default)]
    pub force_tracking: ForceTrackingConfig,
    pub controller: ControllerConfig,
    #[serde(default)]
    pub simulation: SimulationConfig,
    #[serde(default)]
    pub excitation: ExcitationConfig,
    /// What the sensors add to the signals the controllers see (default: ideal sensors).
    #[serde(default, skip_serializing_if = "SensorsConfig::is_default")]
    pub sensors: SensorsConfig,
}

impl Default for RigConfig {
    /// The embedded `configs/rig.toml` (spec defaults).
    fn default() -> Self {
        parse_toml(DEFAULT_RIG_TOML).expect("embedded configs/rig.toml parses")
    }
}

impl RigConfig {
    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: RigConfig = parse_toml(text)?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every physical and logical constraint; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.plant.validate()?;
        self.damper.validate("damper")?;
        self.force_tracking.validate()?;
        self.controller.check("controller", self.damper.i_max_a)?;
        self.simulation.validate()?;
        self.excitation.validate()?;
        self.sensors.validate("sensors")?;
        for (i, f) in self.excitation.frequencies().iter().enumerate() {
            check_sampling(
                &format!("excitation.frequencies_hz[{i}]"),
                *f,
                self.simulation.dt_s,
            )?;
        }
        let names: Vec<&str> = self.plant.mounts.iter().map(|m| m.name.as_str()).collect();
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(ConfigError::range(
                    format!("plant.mounts[{i}].name"),
                    n,
                    "is used by another mount; mount names must be unique (they name trace columns and reports)",
                ));
            }
        }
        if let Placement::Single { position_m, .. } = self.placement {
            finite("placement.position_m[0]", position_m[0])?;
            finite("placement.position_m[1]", position_m[1])?;
        }
        Ok(())
    }
}

/// Serde's `skip_serializing_if` for a zero default.
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_rig_toml_parses_validates_and_matches_library_defaults() {
        let c = RigConfig::default();
        c.validate().unwrap();
        assert_eq!(c.force_tracking, ForceTrackingConfig::default());
        assert_eq!(c.simulation, SimulationConfig::default());
        assert_eq!(c.excitation, ExcitationConfig::default());
        assert_eq!(c.controller, ControllerConfig::Pid(PidConfig::default()));
        assert_eq!(c.plant.mounts.len(), 4);
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let text = DEFAULT_RIG_TOML.replace("engine_mass_kg", "engine_mass_kgg");
        let e = RigConfig::from_toml(&text).unwrap_err().to_string();
        assert!(e.contains("engine_mass_kgg"), "{e}");
    }

    #[test]
    fn negative_mass_names_the_key() {
        let mut c = RigConfig::default();
        c.plant.engine_mass_kg = -1.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("plant.engine_mass_kg"), "{e}");
    }

    #[test]
    fn collinear_mounts_are_rejected() {
        let mut c = RigConfig::default();
        for m in &mut c.plant.mounts {
            m.position_m[1] = 0.0;
        }
        assert!(c.validate().is_err());
    }
}
