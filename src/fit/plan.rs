//! A fit config (`mrtune fit --config FILE`): where the record is, how to read it, which part
//! is held out for validation, and which model to fit how. Paths are the caller's to resolve.

use serde::{Deserialize, Serialize};

use super::data::ReadOptions;
use super::spencer::BoucWenFit;
use crate::config::ConfigError;

/// The whole fit config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitPlan {
    pub data: DataSource,
    #[serde(default)]
    pub validation: Validation,
    pub model: ModelFit,
    /// Other models fitted on the same data and scored on the same validation, for the
    /// comparison in the fit's summary (`[[compare]]` tables, as `[model]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub compare: Vec<ModelFit>,
}

/// The record and how to read it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSource {
    /// The record (CSV in the test-data format; relative paths are relative to the config).
    pub file: String,
    /// Command voltage per coil current [V/A], for a `command_v` column.
    #[serde(default = "one")]
    pub volts_per_amp: f64,
    /// The driver's range \[A\]: the damper's I_max, and where currents are clamped (default:
    /// the largest current in the record).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub i_max_a: Option<f64>,
    /// Cut-off of the low-pass used when velocity or acceleration is derived \[Hz\].
    #[serde(default = "default_cutoff")]
    pub cutoff_hz: f64,
}

fn one() -> f64 {
    1.0
}
fn default_cutoff() -> f64 {
    50.0
}

impl DataSource {
    /// The reader's options.
    pub fn options(&self) -> ReadOptions {
        ReadOptions {
            cutoff_hz: self.cutoff_hz,
            volts_per_amp: self.volts_per_amp,
            i_max_a: self.i_max_a,
        }
    }
}

/// Data the fit never sees, scored after it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Validation {
    /// A separate record (read like the data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// Or the last fraction of the record's samples, in (0, 0.9].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout: Option<f64>,
}

/// Which model, fitted how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ModelFit {
    /// Spencer's modified Bouc–Wen with command filter and preload ([`super::spencer`]).
    BoucWen(BoucWenFit),
    /// The thesis polynomial by least squares, on the command filtered by `coil_lag_per_s`.
    Polynomial {
        #[serde(default = "default_lag")]
        coil_lag_per_s: f64,
    },
    /// A hard-point table by local least squares, on the filtered command.
    HardPoint {
        #[serde(default = "default_lag")]
        coil_lag_per_s: f64,
    },
}

fn default_lag() -> f64 {
    190.0
}

impl ModelFit {
    /// The model's name in reports.
    pub fn name(&self) -> &'static str {
        match self {
            ModelFit::BoucWen(_) => "bouc-wen",
            ModelFit::Polynomial { .. } => "polynomial",
            ModelFit::HardPoint { .. } => "hard-point",
        }
    }

    fn validate(&self, key: &str) -> Result<(), ConfigError> {
        match self {
            ModelFit::BoucWen(b) => {
                if let Some(e) = b.check() {
                    let k = e.split(' ').next().unwrap_or("").to_string();
                    return Err(ConfigError::range(format!("{key}.{k}"), "", &e));
                }
            }
            ModelFit::Polynomial { coil_lag_per_s } | ModelFit::HardPoint { coil_lag_per_s } => {
                range(
                    &format!("{key}.coil_lag_per_s"),
                    *coil_lag_per_s,
                    coil_lag_per_s.is_finite() && *coil_lag_per_s >= 0.0,
                    "must be finite and >= 0",
                )?;
            }
        }
        Ok(())
    }
}

fn range(key: &str, v: f64, ok: bool, what: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::range(key, v, what))
    }
}

impl FitPlan {
    /// Parses a fit config. Concrete, so that the TOML deserializer for this tree is compiled
    /// once, in the library, and not in every caller.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        crate::config::parse_toml(text)
    }

    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let d = &self.data;
        range(
            "data.volts_per_amp",
            d.volts_per_amp,
            d.volts_per_amp.is_finite() && d.volts_per_amp > 0.0,
            "must be finite and > 0",
        )?;
        if let Some(i) = d.i_max_a {
            range(
                "data.i_max_a",
                i,
                i.is_finite() && i > 0.0,
                "must be finite and > 0",
            )?;
        }
        range(
            "data.cutoff_hz",
            d.cutoff_hz,
            d.cutoff_hz.is_finite() && d.cutoff_hz > 0.0,
            "must be finite and > 0",
        )?;
        if let Some(h) = self.validation.holdout {
            range(
                "validation.holdout",
                h,
                h > 0.0 && h <= 0.9,
                "must be in (0, 0.9]",
            )?;
            if self.validation.file.is_some() {
                return Err(ConfigError::range(
                    "validation.holdout",
                    h,
                    "give validation.file or validation.holdout, not both",
                ));
            }
        }
        self.model.validate("model")?;
        if self.compare.len() > 8 {
            return Err(ConfigError::range(
                "compare",
                self.compare.len(),
                "at most 8 models to compare",
            ));
        }
        for (k, m) in self.compare.iter().enumerate() {
            m.validate(&format!("compare[{k}]"))?;
        }
        Ok(())
    }
}
