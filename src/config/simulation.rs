//! The integrator, run length, metric window and divergence bounds, and the excitation.

use super::*;
pub use crate::sim::SimulationConfig;

impl SimulationConfig {
    /// Validates with the key prefix `simulation`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("simulation.dt_s", self.dt_s)?;
        if self.dt_s > 1e-2 {
            return Err(ConfigError::range(
                "simulation.dt_s",
                self.dt_s,
                "must be <= 0.01 s (RK4 on this rig needs small steps, see spec §6)",
            ));
        }
        if self.control_every_steps == 0 {
            return Err(ConfigError::range(
                "simulation.control_every_steps",
                0,
                "must be >= 1",
            ));
        }
        if let Some(r) = self.control_rate_hz {
            positive("simulation.control_rate_hz", r)?;
            if r * self.dt_s > 1.0 + 1e-9 {
                return Err(ConfigError::range(
                    "simulation.control_rate_hz",
                    r,
                    format!(
                        "is above the simulation's step rate 1/dt = {} Hz: a controller cannot sample faster than the plant is integrated",
                        1.0 / self.dt_s
                    ),
                ));
            }
            if self.control_every_steps != 1 {
                return Err(ConfigError::range(
                    "simulation.control_rate_hz",
                    r,
                    "sets the controller period; remove simulation.control_every_steps",
                ));
            }
        }
        positive("simulation.duration_s", self.duration_s)?;
        let [t0, t1] = self.window_s;
        if !(t0.is_finite()
            && t1.is_finite()
            && t0 >= 0.0
            && t1 > t0
            && t1 <= self.duration_s + 1e-12)
        {
            return Err(ConfigError::range(
                "simulation.window_s",
                format!("[{t0}, {t1}]"),
                format!(
                    "window must satisfy 0 <= t0 < t1 <= duration_s ({})",
                    self.duration_s
                ),
            ));
        }
        if (t1 - t0) < self.dt_s {
            return Err(ConfigError::range(
                "simulation.window_s",
                format!("[{t0}, {t1}]"),
                "window must hold at least one step",
            ));
        }
        if self.duration_s / self.dt_s > 1e9 {
            return Err(ConfigError::range(
                "simulation.dt_s",
                self.dt_s,
                format!(
                    "gives more than 1e9 steps over duration_s = {} s",
                    self.duration_s
                ),
            ));
        }
        positive("simulation.max_displacement_m", self.max_displacement_m)?;
        positive("simulation.max_angle_rad", self.max_angle_rad)
    }
}

/// Excitation frequencies: a list, a sweep, and an optional run-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationConfig {
    /// Excitation frequencies \[Hz\], each a scenario.
    pub frequencies_hz: Vec<f64>,
    /// A stepped sweep appended to `frequencies_hz` (transmissibility curves).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepConfig>,
    /// Linear frequency ramp from `from_hz` to each scenario frequency over `ramp_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_up: Option<RunUpConfig>,
}

impl Default for ExcitationConfig {
    fn default() -> Self {
        ExcitationConfig {
            frequencies_hz: vec![5.0, 10.0],
            sweep: None,
            run_up: None,
        }
    }
}

/// Stepped frequency sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    pub start_hz: f64,
    pub stop_hz: f64,
    pub count: usize,
    /// `linear` (default) or `log` spacing.
    #[serde(default)]
    pub log: bool,
}

/// Linear run-up of the rotor speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunUpConfig {
    /// Start frequency \[Hz\].
    pub from_hz: f64,
    /// Ramp duration \[s\].
    pub ramp_s: f64,
}

impl RunUpConfig {
    /// A start frequency ≥ 0 and a ramp that takes time (> 0 s: a ramp of 0 s is a jump, and
    /// scored nothing); `key` is the table's path.
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        non_negative(&format!("{key}.from_hz"), self.from_hz)?;
        positive(&format!("{key}.ramp_s"), self.ramp_s)
    }
}

impl ExcitationConfig {
    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        for (i, f) in self.frequencies_hz.iter().enumerate() {
            positive(&format!("excitation.frequencies_hz[{i}]"), *f)?;
        }
        if let Some(s) = &self.sweep {
            positive("excitation.sweep.start_hz", s.start_hz)?;
            positive("excitation.sweep.stop_hz", s.stop_hz)?;
            if s.count == 0 {
                return Err(ConfigError::range(
                    "excitation.sweep.count",
                    0,
                    "must be >= 1",
                ));
            }
        }
        if self.frequencies().is_empty() {
            return Err(ConfigError::range(
                "excitation.frequencies_hz",
                "[]",
                "needs at least one frequency (or a sweep)",
            ));
        }
        if let Some(r) = &self.run_up {
            r.validate("excitation.run_up")?;
        }
        Ok(())
    }

    /// All scenario frequencies in order: the list, then the sweep.
    pub fn frequencies(&self) -> Vec<f64> {
        let mut f = self.frequencies_hz.clone();
        if let Some(s) = &self.sweep {
            for k in 0..s.count {
                let u = if s.count == 1 {
                    0.0
                } else {
                    k as f64 / (s.count - 1) as f64
                };
                f.push(if s.log {
                    s.start_hz * libm::pow(s.stop_hz / s.start_hz, u)
                } else {
                    s.start_hz + u * (s.stop_hz - s.start_hz)
                });
            }
        }
        f
    }
}
