//! The integrator's settings: the step, the controller's sampling, the run length, the metric
//! window and the divergence bounds (`[simulation]` in a rig file). The type carries its own
//! serde derive so that the physics needs nothing from `config`; its checks live there
//! (`SimulationConfig::validate` in `src/config/simulation.rs`).

use serde::{Deserialize, Serialize};

/// Integrator, run length, metric window and divergence bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationConfig {
    /// Fixed RK4 step \[s\].
    pub dt_s: f64,
    /// Controller period as a whole number of steps (zero-order hold in between).
    #[serde(default = "one")]
    pub control_every_steps: u32,
    /// Controller sample rate \[Hz\] with a zero-order hold in between, independent of the
    /// step (so a halved step keeps the controller): each sample is taken at the first step at
    /// or after k/rate. At most 1/dt; not together with `control_every_steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_rate_hz: Option<f64>,
    /// Simulated time from rest \[s\].
    pub duration_s: f64,
    /// Metric window (t0, t1]: samples with t0 < t ≤ t1 \[s\].
    pub window_s: [f64; 2],
    /// A run whose |bounce| exceeds this is infeasible \[m\].
    pub max_displacement_m: f64,
    /// A run whose |pitch| or |roll| exceeds this is infeasible \[rad\].
    pub max_angle_rad: f64,
}

fn one() -> u32 {
    1
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            dt_s: 1e-4,
            control_every_steps: 1,
            control_rate_hz: None,
            duration_s: 3.0,
            window_s: [1.0, 3.0],
            max_displacement_m: 0.05,
            max_angle_rad: 0.5,
        }
    }
}

impl SimulationConfig {
    /// Number of steps of a run.
    pub fn steps(&self) -> usize {
        (self.duration_s / self.dt_s).round() as usize
    }
}
